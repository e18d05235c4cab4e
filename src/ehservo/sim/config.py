"""Run configurations: what a run is made of, as data (TOML in, JSON out).

A ``RunSpec`` names the plant (kind and Table 1 parameters), the controller
(kind and gains), the state source, the data-acquisition path, the reference,
the timing and the noise seed. ``run.json`` written by ``ehservo simulate`` is
``RunSpec.to_dict()`` plus the package versions, and ``RunSpec.from_dict``
reads it back, so every run can be repeated from its folder.

Parameter files (``--params FILE.toml``) hold any of these tables (and
``[bench]``, the ``ehservo.model.bench.BenchParameters`` of the bench plant)::

    [plant]                 # Table 1 parameters (SI); missing ones keep defaults
    mt = 30.0
    [controller]            # optional: controller kind and gains
    kind = "smc"
    gains = { c1 = 2.5e3, c2 = 100.0, eps = 5.0, k = 50.0 }
    [estimator]             # optional
    kind = "full"
    [daq]                   # optional: ehservo.sim.daq.Daq fields; the ones not
    delay_samples = 1       # given keep the plant's own DAQ (daq_for)
    [simulation]            # optional: integrator sub-steps per controller period
    substeps = 20           # (nonlinear plants; default the plant's own; identify writes it
                            # for a stiff identified plant)
    [actuator]              # optional: the actuator-path stage (ehservo.sim.actuator),
    deadband = 0.1          # dead-band inverse [V], its band [V], integral gain ki [1/s]
    ki = 5.0                # and clamp integral_limit [V]; off when absent
    [uncertainty]           # optional: read by `ehservo robustness` and `ehservo tune`

``[tuning]`` (written by ``ehservo tune``) is not read back except its
``plant``, the plant the gains were tuned on (``read_params_file(...)["plant"]``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.control import CONTROLLERS, Controller, make_controller
from ehservo.core.toml import read_toml
from ehservo.sim.actuator import Actuator
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import ESTIMATORS, Estimator, make_estimator
from ehservo.model.parameters import SystemParameters
from ehservo.model.base import Plant
from ehservo.model.registry import PLANTS, plant_from_dict
from ehservo.sim.signals import Reference, reference_from_dict

__all__ = ["RunSpec", "read_params_file", "read_run_json", "daq_for", "build_plant", "implausible_parameters"]

# [tuning]: written by `ehservo tune`, ignored here; [bench]: BenchParameters of the bench plant;
# [uncertainty]: read by `ehservo robustness` and `ehservo tune --vary`, passed on raw;
# [simulation]: the integrator sub-steps; [actuator]: ehservo.sim.actuator.Actuator;
# [envelope]: what the identification data exercised (ehservo.sim.envelope), written by identify
_PARAM_TABLES = {"plant", "controller", "estimator", "daq", "tuning", "bench", "uncertainty", "simulation",
                 "actuator", "envelope"}
_RUN_KEYS = {
    "plant", "controller", "model", "estimator", "reference", "duration_s", "ts_s", "substeps",
    "integrator", "tol",
    "u0_v", "daq", "load_n", "seed", "versions", "actuator",
}
#: keys a report adds to each run's run.json (``ehservo reproduce``): accepted, not needed to replay
_REPORT_KEYS = {"case", "label", "failed", "fail_time_s"}


@dataclass(frozen=True)
class RunSpec:
    """Everything needed to repeat one closed-loop run."""

    plant: Plant
    controller: Controller
    reference: Reference
    duration: float = 10.0
    ts: float = 1e-3
    substeps: int | None = None  # RK4 sub-steps (alone: integrator "rk4")
    integrator: str | None = None  # None: "dp54", or "rk4" if substeps is given
    tol: float | None = None  # the tolerance of "dp54" (None: its default)
    estimator: Estimator | None = None  # None: the plant's default
    daq: Daq | None = None  # None: the plant's default
    model: SystemParameters | None = None
    seed: int | None = 0
    load: Reference | float | None = None  # F_L(t) [N], for the bench
    actuator: Actuator | None = None  # None: no actuator-path stage (ehservo.sim.actuator)

    def run(self):
        """Simulate; returns a ``SimulationResult``."""
        from ehservo.sim.simulation import simulate

        return simulate(
            self.plant, self.controller, self.reference, duration=self.duration, ts=self.ts,
            substeps=self.substeps, integrator=self.integrator, tol=self.tol, estimator=self.estimator,
            daq=self.daq, model=self.model, rng=self.seed, load=self.load, actuator=self.actuator,
        )

    def replace(self, **changes: Any) -> "RunSpec":
        """A copy with some fields changed."""
        return replace(self, **changes)


def read_params_file(path: str | Path) -> dict[str, Any]:
    """Read a parameter file into ``{"params", "controller", "estimator", "daq", "bench", "plant",
    "uncertainty", "substeps", "actuator", "envelope"}``.

    Absent tables give ``None`` entries. ``daq`` is the mapping of the
    ``[daq]`` fields given (validated; :func:`daq_for` completes it from the
    plant's own DAQ); ``plant`` is ``[tuning] plant``, the plant a
    ``tuned.toml`` was tuned on; ``uncertainty`` the raw ``[uncertainty]``
    table (read by ``ehservo robustness`` and ``ehservo tune``); ``substeps`` is
    ``[simulation] substeps``, the integrator sub-steps per period; ``actuator``
    the ``Actuator`` of an ``[actuator]`` table; ``envelope`` the ``Envelope`` of an
    ``[envelope]`` table (``ehservo.sim.envelope``). Raises ``ValueError`` naming the file and the
    key on unknown tables, keys or invalid values.
    """
    path = Path(path)
    data = read_toml(path)
    unknown = sorted(set(data) - _PARAM_TABLES)
    if unknown:
        raise ValueError(
            f"{path}: unknown table(s) {', '.join(unknown)}; known: {', '.join(sorted(_PARAM_TABLES))}"
        )
    out: dict[str, Any] = {"params": None, "controller": None, "estimator": None, "daq": None,
                           "bench": None, "plant": None, "uncertainty": data.get("uncertainty"),
                           "substeps": None, "actuator": None, "envelope": None}
    for table in _PARAM_TABLES:
        if table in data and not isinstance(data[table], dict):
            raise ValueError(f"{path}: [{table}] must be a table")
    if "plant" in data:
        out["params"] = SystemParameters.from_dict(data["plant"], source=f"{path} [plant]")
    if "controller" in data:
        out["controller"] = _controller(data["controller"], f"{path} [controller]")
    if "estimator" in data:
        out["estimator"] = _estimator(data["estimator"], f"{path} [estimator]")
    if "daq" in data:
        Daq.from_dict(data["daq"], source=f"{path} [daq]")  # names and values checked here
        out["daq"] = dict(data["daq"])
    if "simulation" in data:
        out["substeps"] = _simulation_substeps(data["simulation"], f"{path} [simulation]")
    tuned_on = data.get("tuning", {}).get("plant")
    if tuned_on is not None:
        if tuned_on not in PLANTS:
            raise ValueError(f"{path} [tuning]: plant must be one of {', '.join(sorted(PLANTS))} "
                             f"(got {tuned_on!r})")
        out["plant"] = tuned_on
    if "bench" in data:
        from ehservo.model.bench import BenchParameters

        out["bench"] = BenchParameters.from_dict(data["bench"], source=f"{path} [bench]")
    if "actuator" in data:
        out["actuator"] = Actuator.from_dict(data["actuator"], source=f"{path} [actuator]")
    if "envelope" in data:
        from ehservo.sim.envelope import Envelope

        out["envelope"] = Envelope.from_dict(data["envelope"], source=f"{path} [envelope]")
    return out


def _simulation_substeps(table: Mapping[str, Any], source: str) -> int | None:
    """``[simulation] substeps``: an integer >= 1 (the only key of the table)."""
    unknown = sorted(set(table) - {"substeps"})
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {', '.join(unknown)}; known: substeps")
    value = table.get("substeps")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{source}: substeps: must be an integer >= 1 (got {value!r})")
    return int(value)


#: a Table 1 parameter this many times larger or smaller than the paper's value is
#: almost surely a unit slip (Ap = 1000 meant mm^2, not m^2)
IMPLAUSIBLE_RATIO = 1e3


def implausible_parameters(params: SystemParameters, *, source: str = "plant") -> list[str]:
    """Messages for parameters ``IMPLAUSIBLE_RATIO`` times or more off Table 1's value.

    Examples
    --------
    >>> implausible_parameters(SystemParameters(Ap=1000.0))
    ['plant: Ap = 1000 m^2 is 1e+06 times Table 1 (0.001 m^2): check its unit']
    >>> implausible_parameters(SystemParameters())
    []
    """
    from ehservo.model.parameters import PARAMETER_DOC

    table1 = SystemParameters()
    out = []
    for name, (unit, _meaning, _rule) in PARAMETER_DOC.items():
        value, ref = getattr(params, name), getattr(table1, name)
        if value == 0 or ref == 0:
            continue
        ratio = abs(value / ref)
        edge = 1.0 - 1e-9  # "1000 times off" includes exactly 1000 (mm typed as m: stroke = 100)
        if ratio >= IMPLAUSIBLE_RATIO * edge or ratio <= 1.0 / (IMPLAUSIBLE_RATIO * edge):
            out.append(f"{source}: {name} = {value:g} {unit} is {ratio:.3g} times Table 1 ({ref:g} {unit}): "
                       f"check its unit")
    return out


def daq_for(plant: Plant, fields: Mapping[str, Any] | None, *, source: str = "[daq]") -> Daq | None:
    """The plant's own DAQ with the ``fields`` given in a ``[daq]`` table replaced.

    ``None`` when no table was given (the plant's default applies).

    Examples
    --------
    >>> from ehservo.model.bench import BenchPlant
    >>> d = daq_for(BenchPlant(), {"noise_rms": 0.0})
    >>> (d.noise_rms, d.adc_bits) == (0.0, default_daq(BenchPlant()).adc_bits)
    True
    """
    if fields is None:
        return None
    return Daq.from_dict({**default_daq(plant).to_dict(), **fields}, source=source)


def build_plant(name: str, params: SystemParameters | None, bench=None, *, source: str = "--params") -> Plant:
    """The plant ``name`` with Table 1 ``params`` and, for the bench, its ``[bench]`` options."""
    from ehservo.model.bench import BenchPlant
    from ehservo.model.registry import make_plant

    plant = make_plant(name, params)
    if bench is not None:
        if not isinstance(plant, BenchPlant):
            raise ValueError(f"{source}: a [bench] table applies to the bench plant only, not {name!r}")
        plant = BenchPlant(plant.params, bench=bench)
    return plant


def _from_kind_table(table: Mapping[str, Any], source: str, registry: Mapping[str, Any], make,
                     settings: str):
    """Build ``make(kind, table[settings])`` from a ``{kind, <settings>}`` table, errors naming ``source``."""
    if not isinstance(table, Mapping):
        raise ValueError(f"{source}: must be a table with kind and {settings} (got {table!r})")
    unknown = sorted(set(table) - {"kind", settings})
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {', '.join(unknown)}; known: kind, {settings}")
    kind = table.get("kind")
    if kind not in registry:
        raise ValueError(f"{source}: kind must be one of {', '.join(sorted(registry))} (got {kind!r})")
    values = table.get(settings, {})
    if not isinstance(values, Mapping):
        raise ValueError(f"{source}: {settings} must be a table")
    try:
        return make(kind, values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: {exc}") from None


def _controller(table: Mapping[str, Any], source: str) -> Controller:
    return _from_kind_table(table, source, CONTROLLERS, make_controller, "gains")


def _estimator(table: Mapping[str, Any], source: str) -> Estimator:
    return _from_kind_table(table, source, ESTIMATORS, make_estimator, "options")


def spec_to_dict(spec: RunSpec) -> dict[str, Any]:
    """The JSON form of a run (without versions); inverse of ``read_run_json``."""
    from ehservo.model.integrator import Integrator
    from ehservo.sim.simulation import _config  # the loop writes the same form

    return _config(spec.plant, spec.controller, spec.reference,
                   spec.estimator or default_estimator(spec.plant), spec.daq or default_daq(spec.plant),
                   spec.model or spec.plant.params, spec.duration, spec.ts,
                   Integrator.resolve(spec.integrator, spec.substeps, spec.tol), spec.seed, spec.load,
                   spec.actuator)


def _number(path: Path, data: Mapping[str, Any], key: str, default: float) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path}: {key}: must be a finite number of seconds (got {value!r})")
    return float(value)


def _optional_int(path: Path, data: Mapping[str, Any], key: str, minimum: int) -> int | None:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{path}: {key}: must be null or an integer >= {minimum} (got {value!r})")
    return value


def read_run_json(path: str | Path) -> RunSpec:
    """Rebuild the ``RunSpec`` of a ``run.json`` written by ``ehservo simulate`` or a report.

    The keys a report adds to its runs (``case``, ``label``, ``failed``,
    ``fail_time_s``) are accepted and not needed; ``versions`` is informative.
    ``u0_v``, when it differs from the model's ``u0``, sets the actuator limit
    of the model the controller is designed on (it is what the run used).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must hold a JSON object")
    unknown = sorted(set(data) - _RUN_KEYS - _REPORT_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_RUN_KEYS))}")
    for key in ("plant", "controller", "reference"):
        if key not in data:
            raise ValueError(f"{path}: missing key {key!r}")
    try:
        plant = plant_from_dict(data["plant"], source=f"{path} plant")
        controller = _controller(data["controller"], f"{path} controller")
        try:
            reference = reference_from_dict(data["reference"])
        except ValueError as exc:
            raise ValueError(f"{path} reference: {exc}") from None
        estimator = _estimator(data.get("estimator", {"kind": "full"}), f"{path} estimator")
        daq = Daq.from_dict(data.get("daq", {}), source=f"{path} daq")
        model = (SystemParameters.from_dict(data["model"], source=f"{path} model")
                 if data.get("model") else None)
    except (TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"{path}: malformed run description ({exc})") from None
    u0 = data.get("u0_v")
    if u0 is not None:
        if isinstance(u0, bool) or not isinstance(u0, (int, float)) or not (math.isfinite(u0) and u0 > 0):
            raise ValueError(f"{path}: u0_v: must be a number > 0 [V] (got {u0!r})")
        nominal = model or plant.params
        if float(u0) != nominal.u0:
            model = nominal.replace(u0=float(u0))
    load = data.get("load_n")
    if isinstance(load, dict):
        try:
            load = reference_from_dict(load)
        except ValueError as exc:
            raise ValueError(f"{path}: load_n: {exc}") from None
    elif isinstance(load, str):
        raise ValueError(f"{path}: load_n: {load} cannot be rebuilt from a file")
    elif load is not None and (isinstance(load, bool) or not isinstance(load, (int, float))
                               or not math.isfinite(load)):
        raise ValueError(f"{path}: load_n: must be null, a finite number [N] or a reference table")
    integrator = data.get("integrator")
    if integrator is not None and not isinstance(integrator, str):
        raise ValueError(f"{path}: integrator: must be null or a name (got {integrator!r})")
    tol = data.get("tol")
    if tol is not None and (isinstance(tol, bool) or not isinstance(tol, (int, float))):
        raise ValueError(f"{path}: tol: must be null or a number (got {tol!r})")
    substeps = _optional_int(path, data, "substeps", 1)
    try:
        from ehservo.model.integrator import Integrator

        Integrator.resolve(integrator, substeps, tol)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    seed = data.get("seed", 0)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ValueError(f"{path}: seed: must be null or an integer >= 0 (got {seed!r})")
    actuator = data.get("actuator")
    if actuator is not None:
        if not isinstance(actuator, dict):
            raise ValueError(f"{path}: actuator: must be an object")
        actuator = Actuator.from_dict(actuator, source=f"{path} actuator")
    return RunSpec(
        plant=plant, controller=controller, reference=reference,
        duration=_number(path, data, "duration_s", 10.0), ts=_number(path, data, "ts_s", 1e-3),
        substeps=substeps, integrator=integrator, tol=tol, estimator=estimator, daq=daq, model=model,
        seed=seed, load=load, actuator=actuator,
    )


def plant_names() -> list[str]:
    """Known plant names."""
    return sorted(PLANTS)
