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
    [daq]                   # optional: ehservo.sim.daq.Daq fields
    delay_samples = 1
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.control import CONTROLLERS, Controller, make_controller
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import ESTIMATORS, Estimator, make_estimator
from ehservo.model.parameters import SystemParameters
from ehservo.model.base import Plant
from ehservo.model.registry import PLANTS, plant_from_dict
from ehservo.sim.signals import Reference, reference_from_dict

__all__ = ["RunSpec", "read_params_file", "read_run_json"]

# [tuning]: written by `ehservo tune`, ignored here; [bench]: BenchParameters of the bench plant;
# [uncertainty]: read by `ehservo robustness` (ehservo.robust.uncertainty), ignored here
_PARAM_TABLES = {"plant", "controller", "estimator", "daq", "tuning", "bench", "uncertainty"}
_RUN_KEYS = {
    "plant", "controller", "model", "estimator", "reference", "duration_s", "ts_s", "substeps",
    "u0_v", "daq", "load_n", "seed", "versions",
}


@dataclass(frozen=True)
class RunSpec:
    """Everything needed to repeat one closed-loop run."""

    plant: Plant
    controller: Controller
    reference: Reference
    duration: float = 10.0
    ts: float = 1e-3
    substeps: int | None = None
    estimator: Estimator | None = None  # None: the plant's default
    daq: Daq | None = None  # None: the plant's default
    model: SystemParameters | None = None
    seed: int | None = 0
    load: Reference | float | None = None  # F_L(t) [N], for the bench

    def run(self):
        """Simulate; returns a ``SimulationResult``."""
        from ehservo.sim.simulation import simulate

        return simulate(
            self.plant, self.controller, self.reference, duration=self.duration, ts=self.ts,
            substeps=self.substeps, estimator=self.estimator, daq=self.daq, model=self.model,
            rng=self.seed, load=self.load,
        )

    def replace(self, **changes: Any) -> "RunSpec":
        """A copy with some fields changed."""
        return replace(self, **changes)


def _toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def read_params_file(path: str | Path) -> dict[str, Any]:
    """Read a parameter file into ``{"params", "controller", "estimator", "daq", "bench", "uncertainty"}``.

    Absent tables give ``None`` entries; ``uncertainty`` is the raw table
    (read by ``ehservo robustness``). Raises ``ValueError`` naming the file
    and the key on unknown tables, keys or invalid values.
    """
    path = Path(path)
    data = _toml(path)
    unknown = sorted(set(data) - _PARAM_TABLES)
    if unknown:
        raise ValueError(
            f"{path}: unknown table(s) {', '.join(unknown)}; known: {', '.join(sorted(_PARAM_TABLES))}"
        )
    out: dict[str, Any] = {"params": None, "controller": None, "estimator": None, "daq": None,
                           "bench": None, "uncertainty": data.get("uncertainty")}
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
        out["daq"] = Daq.from_dict(data["daq"], source=f"{path} [daq]")
    if "bench" in data:
        from ehservo.model.bench import BenchParameters

        out["bench"] = BenchParameters.from_dict(data["bench"], source=f"{path} [bench]")
    return out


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
    from ehservo.sim.simulation import _config  # the loop writes the same form

    return _config(spec.plant, spec.controller, spec.reference,
                   spec.estimator or default_estimator(spec.plant), spec.daq or default_daq(spec.plant),
                   spec.model or spec.plant.params, spec.duration, spec.ts, spec.substeps,
                   spec.seed, spec.load)


def read_run_json(path: str | Path) -> RunSpec:
    """Rebuild the ``RunSpec`` of a ``run.json`` written by ``ehservo simulate``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must hold a JSON object")
    unknown = sorted(set(data) - _RUN_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(unknown)}")
    for key in ("plant", "controller", "reference"):
        if key not in data:
            raise ValueError(f"{path}: missing key {key!r}")
    try:
        plant = plant_from_dict(data["plant"], source=f"{path} plant")
        controller = _controller(data["controller"], f"{path} controller")
        reference = reference_from_dict(data["reference"])
        estimator = _estimator(data.get("estimator", {"kind": "full"}), f"{path} estimator")
        daq = Daq.from_dict(data.get("daq", {}), source=f"{path} daq")
        model = (SystemParameters.from_dict(data["model"], source=f"{path} model")
                 if data.get("model") else None)
    except (TypeError, KeyError) as exc:
        raise ValueError(f"{path}: malformed run description ({exc})") from None
    load = data.get("load_n")
    if isinstance(load, dict):
        try:
            load = reference_from_dict(load)
        except ValueError as exc:
            raise ValueError(f"{path}: load_n: {exc}") from None
    elif isinstance(load, str):
        raise ValueError(f"{path}: load_n: {load} cannot be rebuilt from a file")
    elif load is not None and (isinstance(load, bool) or not isinstance(load, (int, float))):
        raise ValueError(f"{path}: load_n: must be null, a number [N] or a reference table")
    return RunSpec(
        plant=plant, controller=controller, reference=reference,
        duration=float(data.get("duration_s", 10.0)), ts=float(data.get("ts_s", 1e-3)),
        substeps=data.get("substeps"), estimator=estimator, daq=daq, model=model,
        seed=data.get("seed", 0), load=load,
    )


def plant_names() -> list[str]:
    """Known plant names."""
    return sorted(PLANTS)
