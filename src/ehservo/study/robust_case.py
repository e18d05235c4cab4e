"""The robust-tuning case of a study: nominal- vs robust-tuned gains on held-out plants (issue 12).

A ``[[case]]`` with ``kind = "robust"`` (docs/reproduce.md, "The robust-tuning
case") names an uncertainty set (``vary`` or a ``[case.uncertainty]`` table, the
grammar of ``ehservo robustness --vary``), a held-out sample size and a design
seed. Its runner draws the held-out plants (seeded Sobol' or LHS design,
:func:`ehservo.robust.design.sample_design`), and simulates each compared
controller kind with two gain sets, the nominally tuned one (``tuned[KIND]``)
and the robust-tuned one (``tuned["KIND_robust"]``), on the nominal plant and on
every held-out plant: one ``simulate_batch`` per gain set and scenario, the
plants as the batch members, the controller designed on the nominal model
(``model = nominal``), common sensor noise (``noise_seed``). It runs in the
calling process (no Dask cluster: the batch uses every core through the compiled
loop's parallel range).

The per-plant tracking cost is the tuning cost without its penalty: the IAE summed
over the case's scenarios (default the tuning's held-out scenarios, a 25 mm step
and a 25 mm / 0.5 pi rad/s sine), plus max |e| over the sine and the clamp
fraction. The claim
of the case (``ehservo.study.claims.robust_claims``; its table is
``ehservo.study.tables.robust_tables``, both beside the others of their kind) compares the ``stat`` (p95 or max) of the
per-plant IAE of the robust-tuned gains with that of the nominally tuned ones; it
is computed from the run.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ehservo.model.base import Plant
from ehservo.robust.uncertainty import UncertaintySpace

__all__ = ["ROBUST_KIND", "ROBUST_KEYS", "RobustCase", "GainSetResult", "RobustOutcome", "parse_robust_case",
           "held_out_design", "run_robust_case", "robust_entries", "write_robust_files",
           "STATS"]

#: the ``kind`` of a ``[[case]]`` that is a robust-tuning case
ROBUST_KIND = "robust"
#: the keys such a case may have
ROBUST_KEYS = ("id", "kind", "title", "label", "plant", "vary", "uncertainty", "held_out", "seed", "design",
               "scenarios", "duration", "ts", "noise_seed", "controllers", "stat", "integrator")
#: the statistics a claim may compare
STATS = ("p95", "max")
#: the variant of tuned.toml holding the robust-tuned gains (``[KIND_robust]``)
VARIANT = "robust"


@dataclass(frozen=True)
class RobustCase:
    """A robust-tuning case, checked (``[[case]]`` with ``kind = "robust"``).

    Attributes
    ----------
    id, title, label : str
    plant : Plant
        The nominal plant (the held-out plants vary around it; the controllers are
        designed on its parameters).
    space : UncertaintySpace
        The uncertain parameters (``vary`` merged over ``[case.uncertainty]``).
    held_out : int
        Number of held-out design samples (invalid draws are left out).
    seed : int
        Seed of the held-out design (must differ from the tuning sample's seed).
    design : str
        ``"sobol"`` or ``"lhs"``.
    scenarios : tuple of Scenario
        The runs whose IAE is summed per plant.
    scenario_set : str
        Name of the scenario set (``"holdout"``, ``"paper"``).
    ts : float
    noise_seed : int
        Sensor-noise seed of every run (common noise).
    controllers : tuple of str
        Controller kinds compared (each needs ``KIND`` and ``KIND_robust`` gains).
    stat : str
        The statistic of the claim: ``"p95"`` or ``"max"``.
    integrator : {"dp54", "rk4"} or None
        The bench's integrator (``None``: the library's default).
    """

    id: str
    title: str
    label: str
    plant: Plant
    space: UncertaintySpace
    held_out: int
    seed: int
    design: str
    scenarios: tuple
    scenario_set: str
    ts: float
    noise_seed: int
    controllers: tuple[str, ...]
    stat: str
    integrator: str | None = None

    @property
    def vary(self) -> str:
        return self.space.spec()


def parse_robust_case(ctx, raw: Mapping[str, Any], cid: str, where: str, defaults: Mapping[str, Any]) -> RobustCase:
    """Check one ``[[case]]`` with ``kind = "robust"``; ``ValueError`` ``FILE: case.ID.KEY: PROBLEM``."""
    from ehservo.control import CONTROLLERS
    from ehservo.optimize.tuning.problem import SCENARIO_SETS
    from ehservo.robust.design import DESIGNS
    from ehservo.robust.uncertainty import parse_vary, uncertainty_table
    from ehservo.study._parse import _integrator, _labels, _number, _plant, _string, _table, _time, _unknown

    _unknown(ctx, where, raw, ROBUST_KEYS)
    plant = _plant(ctx, f"{where}.plant", raw.get("plant", defaults.get("plant") or "bench"))
    bench = getattr(plant, "bench", None)
    table = _table(ctx, f"{where}.uncertainty", raw["uncertainty"]) if "uncertainty" in raw else None
    try:
        space = uncertainty_table(table, plant.params, bench, source=f"{where}.uncertainty")
        if "vary" in raw:
            space = space.merged(parse_vary(_string(ctx, f"{where}.vary", raw["vary"]), plant.params, bench,
                                            source=f"{where}.vary"))
    except ValueError as exc:  # the message starts with the key (source=...)
        raise ValueError(f"{ctx.source}: {' '.join(str(exc).split())}") from None
    if space.dim == 0:
        raise ctx.error(f"{where}.vary", "missing; give vary = 'beta_e=±30%,...' or a [case.uncertainty] table")
    if "held_out" not in raw:
        raise ctx.error(f"{where}.held_out", "missing; the number of held-out plants, e.g. 32")
    held_out = int(_number(ctx, f"{where}.held_out", raw["held_out"], integer=True, low=1))  # >= 2
    if "seed" not in raw:
        raise ctx.error(f"{where}.seed", "missing; the seed of the held-out design (not the tuning sample's)")
    seed = int(_number(ctx, f"{where}.seed", raw["seed"], integer=True))
    if seed < 0:
        raise ctx.error(f"{where}.seed", f"must be >= 0 (got {seed})")
    design = _string(ctx, f"{where}.design", raw.get("design", "sobol"))
    if design not in DESIGNS:
        raise ctx.error(f"{where}.design", f"must be one of {', '.join(DESIGNS)} (got {design!r})")
    scen_name = _string(ctx, f"{where}.scenarios", raw.get("scenarios", "holdout"))
    if scen_name not in SCENARIO_SETS:
        raise ctx.error(f"{where}.scenarios", f"must be one of {', '.join(SCENARIO_SETS)} (got {scen_name!r})")
    scenarios = tuple(SCENARIO_SETS[scen_name]())
    ts = _time(ctx, f"{where}.ts", raw["ts"]) if "ts" in raw else defaults.get("ts", 1e-3)
    if "duration" in raw:
        duration = _time(ctx, f"{where}.duration", raw["duration"])
        scenarios = tuple(dataclasses.replace(s, duration=duration) for s in scenarios)
    for s in scenarios:
        steps = s.duration / ts
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 2:
            raise ctx.error(f"{where}.duration", f"{ts!r} s does not divide the run of {s.duration!r} s")
        at = getattr(s.reference, "at", None)
        if getattr(s.reference, "kind", "") != "sine" and at is not None and not at < s.duration:
            raise ctx.error(f"{where}.duration", f"{s.duration:g} s ends before the step of {s.name!r} at {at:g} s")
    noise_seed = int(_number(ctx, f"{where}.noise_seed", raw.get("noise_seed", 0), integer=True))
    if noise_seed < 0:
        raise ctx.error(f"{where}.noise_seed", f"must be >= 0 (got {noise_seed})")
    controllers = (_labels(ctx, f"{where}.controllers", raw["controllers"]) if "controllers" in raw
                   else ("smc", "dsvsc"))
    for name in controllers:
        if name not in CONTROLLERS or CONTROLLERS[name].search_space is None:
            raise ctx.error(f"{where}.controllers", f"{name!r} is not a tunable controller kind")
    stat = _string(ctx, f"{where}.stat", raw.get("stat", "p95"))
    if stat not in STATS:
        raise ctx.error(f"{where}.stat", f"must be one of {', '.join(STATS)} (got {stat!r})")
    integrator = (_integrator(ctx, f"{where}.integrator", raw["integrator"]) if "integrator" in raw
                  else defaults.get("integrator"))
    return RobustCase(
        id=cid, title=_string(ctx, f"{where}.title", raw.get("title", f"{cid}: nominal vs robust tuning")),
        label=_string(ctx, f"{where}.label", raw.get("label", cid)),
        plant=plant, space=space, held_out=held_out, seed=seed, design=design, scenarios=scenarios,
        scenario_set=scen_name, ts=float(ts), noise_seed=noise_seed, controllers=controllers, stat=stat,
        integrator=integrator)


# --------------------------------------------------------------------------- running
@dataclass(frozen=True)
class GainSetResult:
    """One gain set on the nominal plant and on every held-out plant.

    ``iae``, ``max_e``, ``clamp`` have one entry per held-out plant (``inf`` IAE
    and max |e| where the run failed, so a failure counts as the worst case);
    ``max_e`` is the largest |e| of the sine scenarios (a step's error starts at
    the step's height), of every scenario when there is no sine.
    """

    kind: str
    variant: str              # "nominal" or "robust"
    gains: Mapping[str, Any]
    tuning: Mapping[str, Any]
    source: str
    nominal_iae: float
    nominal_max_e: float
    iae: np.ndarray
    max_e: np.ndarray
    clamp: np.ndarray
    failed: np.ndarray
    #: the largest |u| [V] over the scenarios, per held-out plant (``inf`` where the run failed), and on the nominal
    peak_u: np.ndarray | None = None
    nominal_peak_u: float | None = None

    @property
    def name(self) -> str:
        return f"{self.kind} {self.variant}-tuned"

    def stat(self, which: str) -> float:
        """``mean``, ``p95`` (numpy's linear quantile) or ``max`` of the per-plant IAE [m s]."""
        if which == "mean":
            return float(np.mean(self.iae))
        if which == "p95":
            return float(np.quantile(self.iae, 0.95))
        if which == "max":
            return float(np.max(self.iae))
        raise ValueError(f"stat: must be mean, p95 or max (got {which!r})")

    def summary(self) -> dict[str, Any]:
        return {"kind": self.kind, "variant": self.variant, "gains": dict(self.gains),
                "tuning_command": self.tuning.get("command"), "nominal_iae_m_s": self.nominal_iae,
                "nominal_max_abs_e_m": self.nominal_max_e, "mean_iae_m_s": self.stat("mean"),
                "p95_iae_m_s": self.stat("p95"), "max_iae_m_s": self.stat("max"),
                "max_abs_e_m": float(np.max(self.max_e)), "max_clamp_fraction": float(np.max(self.clamp)),
                "nominal_peak_command_v": self.nominal_peak_u,
                "max_peak_command_v": None if self.peak_u is None else float(np.max(self.peak_u)),
                "failed": int(np.sum(self.failed))}


@dataclass(frozen=True)
class RobustOutcome:
    """The run of a :class:`RobustCase`: the held-out plants and every gain set on them."""

    case: RobustCase
    values: np.ndarray          # (P, d) SI values of the varied parameters, valid plants only
    sample_index: np.ndarray    # (P,) their index in the design
    invalid: int                # design samples left out (invalid parameters)
    sets: tuple[GainSetResult, ...]
    tuning_seeds: Mapping[str, Any]
    elapsed_s: float

    def get(self, kind: str, variant: str) -> GainSetResult:
        for s in self.sets:
            if s.kind == kind and s.variant == variant:
                return s
        raise KeyError((kind, variant))

    def to_dict(self) -> dict[str, Any]:
        c = self.case
        return {"id": c.id, "title": c.title, "kind": ROBUST_KIND, "plant": c.plant.name, "vary": c.vary,
                "uncertainty": c.space.to_dict(), "held_out": c.held_out, "valid_plants": int(len(self.values)),
                "invalid": self.invalid, "seed": c.seed, "design": c.design, "scenarios": c.scenario_set,
                "durations_s": [s.duration for s in c.scenarios], "ts_s": c.ts, "noise_seed": c.noise_seed,
                "stat": c.stat, "tuning_seeds": dict(self.tuning_seeds), "elapsed_s": self.elapsed_s,
                "sets": [s.summary() for s in self.sets]}


def held_out_design(case: RobustCase):
    """The held-out design of a case (``sample_design`` with its seed and method)."""
    from ehservo.robust.design import sample_design

    return sample_design(case.space, case.held_out, seed=case.seed, method=case.design)


def _entry(tuned: Mapping[str, Any], key: str, case: RobustCase):
    entry = tuned.get(key)
    if entry is None:  # a --tuned file without robust gains: the packaged ones
        from ehservo.study.tuned import load_tuned

        entry = load_tuned(None).get(key)
    if entry is None:
        raise ValueError(f"case {case.id}: no tuned gains [{key}] (neither in the study's tuned gains nor in the "
                         f"packaged tuned.toml)")
    return entry


def _tuning_seed(entry) -> tuple[int | None, str]:
    """The robust tuning sample's seed and design of an entry (from its recorded command)."""
    import shlex

    words = shlex.split(str(entry.tuning.get("command", "")))
    seed = entry.tuning.get("robust_seed")
    if seed is None and "--robust-seed" in words:
        seed = int(words[words.index("--robust-seed") + 1])
    if seed is None and "--vary" in words:
        seed = 1  # ehservo tune's default --robust-seed
    return (None if seed is None else int(seed)), str(entry.tuning.get("robust_design", "sobol"))


def run_robust_case(case: RobustCase, tuned: Mapping[str, Any]) -> RobustOutcome:
    """Simulate every gain set of the case on the nominal and the held-out plants (module docstring).

    Raises
    ------
    ValueError
        A gain set is missing, or the held-out seed is the robust tuning sample's
        (the held-out plants would be the tuning plants).
    """
    from ehservo.analysis import metrics as _metrics
    from ehservo.analysis.select import reference_kind
    from ehservo.control import make_controller
    from ehservo.optimize.tuning.constraints import clamp_fraction
    from ehservo.robust.tuning import valid_plants
    from ehservo.sim.simulation import default_daq, default_estimator, simulate_batch

    start = time.perf_counter()
    entries = []
    seeds: dict[str, Any] = {}
    for kind in case.controllers:
        nominal, robust = _entry(tuned, kind, case), _entry(tuned, f"{kind}_{VARIANT}", case)
        seed, method = _tuning_seed(robust)
        seeds[kind] = seed
        if seed is not None and seed == case.seed and method == case.design:
            raise ValueError(f"case {case.id}: seed: {case.seed} is the seed of the robust tuning sample of "
                             f"[{kind}_{VARIANT}]: the held-out plants would be the tuning plants")
        entries += [("nominal", nominal), ("robust", robust)]
    design = held_out_design(case)
    nominal_plant = case.plant
    valid = valid_plants(nominal_plant, case.space, design.values, ts=case.ts)
    index = [i for i, _ in valid]
    plants = [p for _, p in valid]
    if len(plants) < 2:
        raise ValueError(f"case {case.id}: only {len(plants)} of the {case.held_out} held-out plants are valid")
    members = [nominal_plant, *plants]
    estimator = default_estimator(nominal_plant)
    daq = default_daq(nominal_plant)
    dac_step = 2.0 * daq.dac_range / 2 ** daq.dac_bits if daq.dac_bits else 0.0
    u0 = nominal_plant.params.u0
    sets = []
    for variant, entry in entries:
        ctrl = make_controller(entry.kind, dict(entry.gains))
        n = len(members)
        iae, max_e, clamp, peak = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        failed = np.zeros(n, dtype=bool)
        sines = [s for s in case.scenarios if reference_kind(s.reference) == "sine"] or list(case.scenarios)
        for scen in case.scenarios:
            batch = simulate_batch(members, ctrl, scen.reference, duration=scen.duration, ts=case.ts,
                                   estimator=estimator, daq=daq, model=nominal_plant.params,
                                   rng=case.noise_seed, log=False, integrator=case.integrator)
            bad = np.asarray(batch.failed, dtype=bool)
            e = np.where(bad[:, None], 0.0, batch.e)
            with np.errstate(invalid="ignore"):
                i_v = np.asarray(_metrics.iae(batch.t, e), dtype=float)
                m_v = np.max(np.abs(e), axis=-1)
                c_v = clamp_fraction(np.where(bad[:, None], 0.0, batch.u), u0, dac_step)
                p_v = np.max(np.abs(np.where(bad[:, None], 0.0, batch.u)), axis=-1)
            bad |= ~np.isfinite(i_v)
            failed |= bad
            iae += scen.weight * i_v
            if scen in sines:  # a step's error starts at its full height: max |e| of the sines only
                max_e = np.fmax(max_e, m_v)
            clamp = np.fmax(clamp, c_v)
            peak = np.fmax(peak, p_v)
        iae[failed] = math.inf
        max_e[failed] = math.inf
        peak[failed] = math.inf
        sets.append(GainSetResult(entry.kind, variant, dict(entry.gains), dict(entry.tuning), entry.source,
                                  float(iae[0]),
                                  float(max_e[0]), iae[1:], max_e[1:], clamp[1:], failed[1:], peak[1:],
                                  float(peak[0])))
    return RobustOutcome(case, np.asarray(design.values)[index], np.asarray(index), case.held_out - len(plants),
                         tuple(sets), seeds, time.perf_counter() - start)


# --------------------------------------------------------------------------- claims, tables, files
def robust_entries(outcomes: Sequence[RobustOutcome]) -> dict[str, Any]:
    """The robust-tuned gains the cases used, as tuned.toml entries (``KIND_robust``), for the report's tuned.toml."""
    from ehservo.study.tuned import TunedEntry

    return {f"{s.kind}_{VARIANT}": TunedEntry(s.kind, dict(s.gains), dict(s.tuning), s.source, VARIANT)
            for oc in outcomes for s in oc.sets if s.variant == VARIANT}


def _finite(obj: Any) -> Any:
    """Non-finite floats -> None (strict JSON), recursively; numpy scalars -> Python."""
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_robust_files(outcomes: Sequence[RobustOutcome], root: Path) -> dict[str, dict[str, str]]:
    """``robust/<case>/held_out.csv`` (one row per gain set and plant) and ``summary.json``; their paths."""
    import json

    files = {}
    for oc in outcomes:
        c = oc.case
        d = root / "robust" / c.id
        d.mkdir(parents=True, exist_ok=True)
        names = list(c.space.names)
        with open(d / "held_out.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "gains", "sample", *[f"{n} [SI]" for n in names], "iae [m s]",
                        "max_abs_e [m]", "clamp_fraction", "failed", "peak_abs_u [V]"])
            for s in oc.sets:
                w.writerow([s.kind, s.variant, "nominal", *["" for _ in names], repr(s.nominal_iae),
                            repr(s.nominal_max_e), "", "", repr(s.nominal_peak_u)])
                for j in range(len(oc.values)):
                    w.writerow([s.kind, s.variant, int(oc.sample_index[j]), *[repr(float(v)) for v in oc.values[j]],
                                repr(float(s.iae[j])), repr(float(s.max_e[j])), repr(float(s.clamp[j])),
                                int(s.failed[j]), "" if s.peak_u is None else repr(float(s.peak_u[j]))])
        text = json.dumps(_finite(oc.to_dict()), indent=2, allow_nan=False)
        (d / "summary.json").write_text(text + "\n", encoding="utf-8")
        rel = d.relative_to(root).as_posix()
        files[c.id] = {"csv": f"{rel}/held_out.csv", "summary": f"{rel}/summary.json"}
    return files
