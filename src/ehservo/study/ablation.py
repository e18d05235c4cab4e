"""Ablations: each departure from the paper changed alone, rerun, and the numbers beside the paper's.

``ehservo reproduce`` explains every gap between its runs and the paper's numbers by
changing **one departure at a time** on the cases that carry published numbers and
rerunning the simulation (:func:`run_ablations`):

* ``ablation-fig8`` (Fig. 8 (a) and (b), linear3, no limit): the paper's own designs
  (published DSVSC gains, SMC surface by pole placement), the DSVSC without its
  feedforward (the paper's Eq. 26 as printed), the +/-10 V limit, the bench's Kalman
  observer instead of the true state;
* ``ablation-table3`` / ``ablation-table4`` (every bench sine / step with published
  numbers, Groups 1-3): the paper's designs (runs of the study, every group), and, rerun on
  the first group only (the cost of a warm reproduce), the DSVSC without feedforward, the true
  state instead of the observer, no friction, an ideal data-acquisition path (no noise,
  quantisation or delay).

And the **surface-damping sweep** (:func:`surface_sweep`): Fig. 8(b)'s SMC step with the
sliding surface's roots ``omega_n (-zeta +/- j sqrt(1 - zeta^2))`` for a range of ``zeta``
at the paper-fit ``omega_n`` (``smc_paper``) and at the GWO-tuned one: the overshoot
follows the surface's damping.

Bench runs of one controller kind and one state source / data path are batched
(``simulate_batch``, both cores; :func:`ehservo.study.run.simulate_group`). Every table shows the peak command ``max |u|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

from ehservo.analysis.vocabulary import METRICS, complete_metrics
from ehservo.study.run import Study, paper_metrics, run_metrics, short_name
from ehservo.study.verdicts import _resolution

__all__ = ["AblationRow", "Ablation", "SweepPoint", "Ablations", "run_ablations", "surface_sweep",
           "surface_roots", "ablation_tables", "sweep_table", "gap_explanations", "gaps_table"]

_SINE_KEYS = ("amplitude_attenuation_pct", "phase_lag_deg", "peak_command_v")
_STEP_KEYS = ("steady_state_value_m", "rise_time_abs_s", "peak_time_abs_s", "overshoot_pct", "settling_time_abs_s",
              "peak_command_v")


@dataclass(frozen=True)
class AblationRow:
    """One (departure changed, controller) row: the metrics of each case of the table."""

    change: str
    label: str
    metrics: Mapping[str, Mapping[str, float | None]]   # case id -> metrics (JSON keys)


@dataclass(frozen=True)
class Ablation:
    """One ablation table: its cases and rows (the first rows: the paper's numbers and ours as run)."""

    id: str
    title: str
    cases: tuple[str, ...]
    keys: Mapping[str, tuple[str, ...]]      # case id -> metric keys shown
    rows: tuple[AblationRow, ...]

    def row(self, change: str, label: str) -> AblationRow | None:
        for r in self.rows:
            if r.change == change and r.label == label:
                return r
        return None

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "title": self.title, "cases": list(self.cases),
                "rows": [{"change": r.change, "controller": r.label,
                          "metrics": {c: dict(m) for c, m in r.metrics.items()}} for r in self.rows]}


@dataclass(frozen=True)
class SweepPoint:
    """One surface of the damping sweep and its Fig. 8(b) step metrics."""

    family: str
    omega_n: float
    zeta: float
    c1: float
    c2: float
    metrics: Mapping[str, float | None]


@dataclass(frozen=True)
class Ablations:
    """Everything :func:`run_ablations` computed."""

    tables: tuple[Ablation, ...]
    sweep: tuple[SweepPoint, ...]
    sweep_case: str = ""

    def table(self, tid: str) -> Ablation | None:
        for t in self.tables:
            if t.id == tid:
                return t
        return None

    def to_dict(self) -> dict[str, Any]:
        return {"tables": [t.to_dict() for t in self.tables], "sweep_case": self.sweep_case,
                "sweep": [{"family": p.family, "omega_n": p.omega_n, "zeta": p.zeta, "c1": p.c1, "c2": p.c2,
                           "metrics": dict(p.metrics)} for p in self.sweep]}


#: a variant whose run is the study's own run (nothing changes for it): its metrics are reused, not rerun
REUSE = object()


# --------------------------------------------------------------------------- helpers
def surface_roots(c1: float, c2: float) -> tuple[float, float]:
    """``(omega_n, zeta)`` of ``p^2 + c2 p + c1`` (the SMC surface's roots on ``s = 0``)."""
    wn = math.sqrt(c1)
    return wn, c2 / (2.0 * wn)


def _pick(cases, study: str, kind: str):
    """The first case of a study and reference kind with published numbers (and no limit, for simulation)."""
    for c in cases:
        if c.study != study or c.kind != kind or not c.paper:
            continue
        if study == "simulation" and not (c.u_limit is not None and math.isinf(c.u_limit)):
            continue
        return c
    return None


def _simulate(jobs: Sequence[tuple[Any, Any, Any, Any, Any]]) -> list[dict[str, float | None]]:
    """Run ``(case, plant, controller, estimator, daq)`` jobs, batched by kind, estimator, daq and case."""
    from ehservo.sim.simulation import default_daq, default_estimator
    from ehservo.study.run import simulate_group

    groups: dict[tuple, list[int]] = {}
    for i, (case, plant, ctrl, est, daq) in enumerate(jobs):
        est = est or case.estimator or default_estimator(case.plant)
        daq = daq or case.daq or default_daq(case.plant)
        jobs[i] = (case, plant, ctrl, est, daq)
        groups.setdefault((case.id, case.u_limit, ctrl.name, id(est), id(daq), type(plant).__name__), []).append(i)
    out: list[dict[str, float | None]] = [{}] * len(jobs)
    for idx in groups.values():
        case, _, _, est, daq = jobs[idx[0]]
        plants = [jobs[i][1] for i in idx]
        ctrls = [jobs[i][2] for i in idx]
        results = simulate_group(plants, ctrls, case.reference, duration=case.duration, ts=case.ts,
                                 estimator=est, daq=daq, u_limit=case.u_limit, rng=case.seed, log=True,
                                 integrator=case.integrator)
        for i, (res, failed, _) in zip(idx, results):
            m = dict.fromkeys(METRICS) if failed else run_metrics(res, case)
            out[i] = complete_metrics(m, case.reference)
    return out


def _ours(study: Study, case, label: str) -> dict[str, float | None] | None:
    run = study.run(case.id, label)
    if run is None or run.failed:
        return None
    return complete_metrics(run.metrics, case.reference)


# --------------------------------------------------------------------------- the ablations
def _variants(study: Study, cases: Sequence[Any], bench: bool) -> list[tuple[str, str, Any, Any, Any, Any, Any]]:
    """``(change, label, case, plant, controller, estimator, daq)`` of every rerun of one table."""
    from ehservo.sim.daq import Daq
    from ehservo.sim.estimators import make_estimator

    sc = study.scenarios
    roles = (sc.claims.smc, sc.claims.dsvsc)
    out = []
    for case in cases:
        base = {label: study.run(case.id, label) for label in roles}
        if any(r is None for r in base.values()):
            continue
        # an ideal step's derivatives are 0, so is the feedforward z / b: the run without it is the run
        # with it (tests/test_ablation_reuse.py), reused instead of rerun (REUSE)
        same = getattr(case.reference, "kind", "") == "step"
        dsvsc = base[sc.claims.dsvsc].controller
        if dsvsc.name == "dsvsc":
            out.append(("DSVSC feedforward off (Eq. 26 as printed)", sc.claims.dsvsc, case, case.plant,
                        REUSE if same else replace(dsvsc, feedforward=False), None, None))
        paper_d = study.run(case.id, "dsvsc_paper")
        if paper_d is not None and paper_d.controller.name == "dsvsc":
            out.append(("paper's designs and DSVSC feedforward off", "dsvsc_paper", case, case.plant,
                        REUSE if same else replace(paper_d.controller, feedforward=False), None, None))
        for label in roles:
            ctrl = base[label].controller
            if bench:
                out.append(("true state instead of the observer", label, case, case.plant, ctrl,
                            make_estimator("full"), None))
                if case.plant.name == "bench":
                    out.append(("no friction", label, case, case.plant.replace(friction=False), ctrl, None, None))
                out.append(("ideal data acquisition (no noise, quantisation or delay)", label, case, case.plant,
                            ctrl, None, Daq()))
            else:
                limited = replace(case, u_limit=None)
                out.append((f"+/-{case.plant.params.u0:g} V actuator limit", label, limited, case.plant, ctrl,
                            None, None))
                out.append(("Kalman observer instead of the true state", label, case, case.plant, ctrl,
                            make_estimator("observer"), None))
    return out


def _table(study: Study, tid: str, title: str, cases: Sequence[Any], bench: bool,
           rerun: Sequence[Any] | None = None) -> Ablation:
    """One ablation table over ``cases``; the departures are rerun on ``rerun`` (default: every case).

    The rows of the paper's numbers, ours as run and the paper's designs cost no simulation (they are
    the study's runs), so they cover every case; the reruns only the cases of ``rerun``.
    """
    sc = study.scenarios
    roles = (sc.claims.dsvsc, sc.claims.smc)
    keys = {c.id: (_SINE_KEYS if c.kind == "sine" else _STEP_KEYS) for c in cases}
    rows: list[AblationRow] = []
    for label in roles:
        rows.append(AblationRow("paper (published)", label,
                                {c.id: paper_metrics(c, label) for c in cases}))
    for label in roles:
        rows.append(AblationRow("none: as run (GWO-tuned gains)", label,
                                {c.id: _ours(study, c, label) or {} for c in cases}))
    for label in ("dsvsc_paper", "smc_paper"):
        if all(study.run(c.id, label) is not None for c in cases):
            rows.append(AblationRow("the paper's designs (published DSVSC gains, SMC surface by pole placement)",
                                    label, {c.id: _ours(study, c, label) or {} for c in cases}))
    variants = _variants(study, cases if rerun is None else rerun, bench)
    jobs = [(case, plant, ctrl, est, daq) for _, _, case, plant, ctrl, est, daq in variants if ctrl is not REUSE]
    simulated = iter(_simulate(jobs))
    results = [(_ours(study, case, label) or {}) if ctrl is REUSE else next(simulated)
               for _, label, case, _, ctrl, _, _ in variants]
    merged: dict[tuple[str, str], dict[str, Any]] = {}
    for (change, label, case, *_), m in zip(variants, results):
        merged.setdefault((change, label), {})[case.id] = m
    for (change, label), per_case in merged.items():
        rows.append(AblationRow(change, label, {c.id: per_case.get(c.id, {}) for c in cases}))
    return Ablation(tid, title, tuple(c.id for c in cases), keys, tuple(rows))


def surface_sweep(study: Study, zetas: Sequence[float] = (0.011, 0.05, 0.1, 0.2, 0.31, 0.45, 0.6, 0.8, 1.0),
                  duration: float = 1.6) -> tuple[tuple[SweepPoint, ...], str]:
    """Fig. 8(b)'s SMC step with the surface damping swept at the paper-fit and the GWO-tuned omega_n.

    The reaching law of each family is its own (``smc_paper``'s eps, k; the tuned SMC's);
    the runs last ``duration`` (the step at 1 s, so 0.6 s after it), each run alone on the linear model (no batch kernel to compile).
    """
    from ehservo.study.run import simulate_group

    sc = study.scenarios
    case = _pick(sc.cases, "simulation", "step")
    if case is None:
        return (), ""
    short = replace(case, duration=min(case.duration, max(duration, case.reference.at + 0.5)))
    points = []
    for family, label in (("paper-fit omega_n (smc_paper)", "smc_paper"), ("GWO-tuned omega_n (smc)", sc.claims.smc)):
        run = study.run(case.id, label)
        if run is None or not hasattr(run.controller, "c1") or not hasattr(run.controller, "c2"):
            continue
        ctrl = run.controller
        wn, _ = surface_roots(ctrl.c1, ctrl.c2)
        ctrls = [replace(ctrl, c1=wn * wn, c2=2.0 * z * wn) for z in zetas]
        results = simulate_group(case.plant, ctrls, case.reference, duration=short.duration, ts=case.ts,
                                 estimator=case.estimator, daq=case.daq, u_limit=case.u_limit, rng=case.seed,
                                 log=True, integrator=case.integrator)
        for (res, failed, _), c, z in zip(results, ctrls, zetas):
            m = dict.fromkeys(METRICS) if failed else run_metrics(res, short)
            points.append(SweepPoint(family, wn, float(z), c.c1, c.c2, m))
    return tuple(points), case.id


def run_ablations(study: Study) -> Ablations:
    """The ablation tables and the surface sweep of a study (empty where its cases lack the needed ones)."""
    sc = study.scenarios
    tables = []
    sim = [c for c in (_pick(sc.cases, "simulation", "sine"), _pick(sc.cases, "simulation", "step")) if c]
    if sim:
        tables.append(_table(study, "ablation-fig8", "Ablation, Fig. 8 (a) and (b): one departure changed at a time",
                             sim, bench=False))
    for kind, tid, name in (("sine", "ablation-table3", "Table 3"), ("step", "ablation-table4", "Table 4")):
        case = _pick(sc.cases, "bench", kind)
        if case is not None:  # every group's paper designs; the departures rerun on the first group (cost)
            groups = [c for c in sc.cases if c.study == "bench" and c.kind == kind and c.paper]
            tables.append(_table(study, tid, f"Ablation, {name}: one departure changed at a time (the departures "
                                             f"rerun on {short_name(case)}, {case.label})", groups, bench=True,
                                 rerun=[case]))
    sweep, sweep_case = surface_sweep(study)
    return Ablations(tuple(tables), sweep, sweep_case)


# --------------------------------------------------------------------------- which departure explains which gap
_AS_RUN = "none: as run (GWO-tuned gains)"
_PAPER_ROW = "paper (published)"


def gap_explanations(ab: Ablations, study: Study) -> list[dict[str, Any]]:
    """Per published number of an ablation table: the gap of our run and the departures that close it.

    A departure *explains* a gap when changing it alone at least halves the distance to the paper's
    number (``|variant - paper| <= |as run - paper| / 2``); the paper's designs count as a departure
    of the gains (rows of ``smc_paper`` / ``dsvsc_paper`` against the role they stand for). Gaps no
    departure halves are listed with ``explained_by = []``.
    """
    sc = study.scenarios
    stands_for = {"smc_paper": sc.claims.smc, "dsvsc_paper": sc.claims.dsvsc}
    out = []
    for t in ab.tables:
        for cid in t.cases:
            for label in (sc.claims.dsvsc, sc.claims.smc):
                paper = t.row(_PAPER_ROW, label)
                ours = t.row(_AS_RUN, label)
                if paper is None or ours is None:
                    continue
                for key in t.keys[cid]:
                    p, o = paper.metrics[cid].get(key), ours.metrics[cid].get(key)
                    if p is None or o is None:
                        continue
                    gap = abs(o - p)
                    if gap <= _resolution(key):  # equal within the claims' resolution: no gap
                        continue
                    closes = []
                    for r in t.rows:
                        if r.change in (_PAPER_ROW, _AS_RUN) or stands_for.get(r.label, r.label) != label:
                            continue
                        v = r.metrics[cid].get(key)
                        if v is not None and abs(v - p) <= 0.5 * gap:
                            closes.append({"change": r.change, "controller": r.label, "value": v})
                    out.append({"table": t.id, "case": cid, "controller": label, "metric": key, "paper": p,
                                "ours": o, "explained_by": closes})
    return out


def gaps_table(gaps: Sequence[Mapping[str, Any]], study: Study):
    """The gaps as a report table: which departure, changed alone, halves the distance to the paper."""
    from ehservo.study.tables import TableData

    sc = study.scenarios
    rows = []
    for g in gaps:
        key = g["metric"]
        by = "; ".join(f"{c['change']} ({c['controller']}: {_cell(c['value'], key)})" for c in g["explained_by"])
        run = study.run(g["case"], g["controller"])
        peak = None if run is None or run.failed else run.metrics.get("peak_command_v")
        rows.append((short_name(sc.case(g["case"])), g["controller"].upper(), METRICS[key].label,
                     _cell(g["paper"], key), _cell(g["ours"], key), by or "none: no single departure explains it",
                     _cell(peak, "peak_command_v")))
    return TableData("ablation-gaps", "Which departure explains which gap to the paper",
                     ("Case", "Controller", "Metric", "Paper", "Ours (as run)", "Departures that halve the gap",
                      METRICS["peak_command_v"].label),
                     tuple(rows), "A departure explains a gap when changing it alone (ablation tables above) at "
                                  "least halves the distance between our number and the paper's; the last column "
                                  "is the peak command of our run as run.")


# --------------------------------------------------------------------------- rendering
def _cell(value: float | None, key: str) -> str:
    if value is None:
        return "-"
    m = METRICS[key]
    return f"{value * m.scale:.4g}"


def ablation_tables(ab: Ablations, study: Study) -> list:
    """The ablation tables as report tables (rows: departure changed x controller)."""
    from ehservo.study.tables import TableData

    out = []
    sc = study.scenarios
    for t in ab.tables:
        cases = [sc.case(c) for c in t.cases]
        header = ("Departure changed (one at a time)", "Controller") + tuple(
            f"{short_name(c)}: {METRICS[k].label}" for c in cases for k in t.keys[c.id])
        rows = tuple((r.change, r.label.upper()) + tuple(_cell(r.metrics[c.id].get(k), k) for c in cases
                                                         for k in t.keys[c.id]) for r in t.rows)
        out.append(TableData(t.id, t.title, header, rows,
                             "Each row changes one departure of ours from the paper (docs/reproduce.md, "
                             "'Ablations') and reruns the case with the same noise seed; 'paper's designs and "
                             "DSVSC feedforward off' changes two (the closest we come to the paper's DSVSC). "
                             "'-' = not published, not applicable, or not rerun on that case."))
    return out


def sweep_table(ab: Ablations):
    """The surface-damping sweep as a report table."""
    from ehservo.study.tables import TableData

    rows = tuple((p.family, f"{p.omega_n:.4g}", f"{p.zeta:.3g}", f"{p.c1:.4g}", f"{p.c2:.4g}",
                  _cell(p.metrics.get("overshoot_pct"), "overshoot_pct"),
                  _cell(p.metrics.get("rise_time_s"), "rise_time_s"),
                  _cell(p.metrics.get("settling_time_s"), "settling_time_s"),
                  _cell(p.metrics.get("peak_command_v"), "peak_command_v")) for p in ab.sweep)
    return TableData("surface-sweep", "Fig. 8(b): the SMC's overshoot follows the damping of its sliding surface",
                     ("Surface", "omega_n (rad/s)", "zeta", "c1", "c2", "Overshoot (%)", "Rise from t0 (s)",
                      "Settling from t0 (s)", "Peak |u| (V)"), rows,
                     f"Case {ab.sweep_case}: the SMC with the surface roots omega_n (-zeta +/- j sqrt(1 - zeta^2)) "
                     "(c1 = omega_n^2, c2 = 2 zeta omega_n) and the reaching law of its family; no actuator limit, "
                     "true state. The paper's Fig. 8(b) SMC: 40 % overshoot, 15 ms rise, 100 ms settling.")


def sweep_points(ab: Ablations) -> list[tuple[str, float, float | None]]:
    """The data of :func:`ehservo.study.figures.draw_sweep` (picklable, for the figure workers)."""
    return [(p.family, p.zeta, p.metrics.get("overshoot_pct")) for p in ab.sweep]

