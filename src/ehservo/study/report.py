"""``ehservo reproduce``: run a scenario file and write the report of the study.

Pipeline (each step a function usable from Python)::

    load_scenarios(FILE)  ->  resolve_controllers(...)  ->  run_study(...)   (simulate every case)
        -> case metrics (paper's vocabulary, scenarios.METRICS)  ->  check_claims(study)
        -> paper-layout tables, effort table, figures  ->  write_report(study, DIR)

The report folder (default ``./ehservo-report``)::

    report.md, report.html     the report (the HTML embeds every figure as base64 PNG)
    report.json                every number of the report: cases, metrics, tables, claims
    figures/<case>.png         per case: responses, steady-state zoom, error, control, s / p
    figures/overview-<study>.png  the responses of a study side by side (the paper's Fig. 8 / 10)
    runs/<case>/<controller>/  timeseries.csv (SimulationResult.to_csv), metrics.json, run.json
    scenarios.toml, tuned.toml the scenario file and the gains used (with their provenance)
    .ehservo-report            marker: this folder is an ehservo report (see write_report)

Claims are computed: :func:`check_claims` compares metrics of the runs (and,
separately, the paper's own published numbers) and returns structured
verdicts with the numbers behind them; nothing in the report's verdicts is
typed by hand.

Metric conventions (spec section 7, ``docs/reproduce.md``): step times are
durations from the step instant t0, and the ``*_abs_s`` keys add t0 back as
the paper's Table 4 and section 5 print them; the sine fit uses the whole
periods after the first one (or the whole record when it holds only one
period, as the paper's 0.2 pi rad/s sine in 10 s does).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.analysis import metrics as _m
from ehservo.control import Controller, make_controller
from ehservo.study.scenarios import METRICS, Case, ScenarioSet, TunedEntry, load_tuned

__all__ = [
    "RunRecord",
    "Study",
    "Comparison",
    "Verdict",
    "Claim",
    "MARKER",
    "resolve_controllers",
    "run_study",
    "run_metrics",
    "paper_metrics",
    "check_claims",
    "paper_tables",
    "effort_table",
    "plot_case",
    "plot_overview",
    "write_report",
    "check_output_dir",
    "reproduce",
]

#: name of the marker file that identifies a report folder
MARKER = ".ehservo-report"

_INTERNAL = ("s", "p")  # the sliding variable (SMC family) and the DSVSC selection parameter


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class RunRecord:
    """One simulated (case, controller) pair.

    Attributes
    ----------
    case : Case
    label : str
        Controller label.
    controller : Controller
        The controller simulated (gains resolved).
    gains_source : str
        Where the gains came from (tuned file, overrides).
    result : SimulationResult
        The full record (NaN after a failure).
    failed : bool
        True if the state became non-finite.
    fail_time : float or None
    metrics : dict
        JSON metric key (``scenarios.METRICS``) -> value, ``None`` where undefined.
    """

    case: Case
    label: str
    controller: Controller
    gains_source: str
    result: Any
    failed: bool
    fail_time: float | None
    metrics: Mapping[str, float | None]


@dataclass(frozen=True)
class Study:
    """All runs of a scenario file plus what is needed to write the report."""

    scenarios: ScenarioSet
    runs: tuple[RunRecord, ...]
    tuned: Mapping[str, TunedEntry]
    tuned_source: str
    elapsed_s: float
    command: str = "ehservo reproduce"

    def run(self, case_id: str, label: str) -> RunRecord | None:
        """The run of a case and controller label, if it exists."""
        for r in self.runs:
            if r.case.id == case_id and r.label == label:
                return r
        return None


# --------------------------------------------------------------------------- controllers
def resolve_controllers(scenarios: ScenarioSet, tuned: Mapping[str, TunedEntry]
                        ) -> dict[tuple[str, str], tuple[Controller, str]]:
    """Build every (case, controller label) controller: tuned gains, then overrides.

    Gains are merged in this order (later wins): the gains of the controller's
    kind in ``tuned`` (pass ``{}`` for the controllers' defaults, as a scenario
    file with ``tuned = "none"`` asks), the ``[controllers.LABEL] gains`` of the
    file, the ``[case.gains.LABEL]`` of the case. Returns
    ``{(case id, label): (controller, description of the source)}``.

    Raises
    ------
    ValueError
        ``FILE: KEY: PROBLEM`` when a gain is unknown or invalid.
    """
    out: dict[tuple[str, str], tuple[Controller, str]] = {}
    for case in scenarios.cases:
        for label in case.controllers:
            spec = scenarios.controllers[label]
            merged: dict[str, Any] = {}
            parts = []
            entry = tuned.get(spec.kind)
            if entry is not None:
                merged.update(entry.gains)
                parts.append(f"tuned ({Path(entry.source).name})")
            else:
                parts.append("defaults")
            if spec.gains:
                merged.update(spec.gains)
                parts.append(f"controllers.{label}.gains")
            if label in case.gains:
                merged.update(case.gains[label])
                parts.append(f"case.{case.id}.gains.{label}")
            key = (f"case.{case.id}.gains.{label}" if label in case.gains
                   else f"controllers.{label}.gains" if spec.gains else f"controllers.{label}")
            try:
                ctrl = make_controller(spec.kind, merged)
            except (TypeError, ValueError) as exc:
                base = f" (base gains from {entry.source})" if entry is not None else ""
                raise ValueError(f"{scenarios.source}: {key}: {' '.join(str(exc).split())}{base}") from None
            out[(case.id, label)] = (ctrl, " + ".join(parts))
    return out


# --------------------------------------------------------------------------- metrics
def _sine_window(duration: float, omega: float) -> float | None:
    """Start of the sine fit (``metrics.sine_fit_start`` on a run from 0 s)."""
    return _m.sine_fit_start(0.0, duration, omega)


def run_metrics(result, case: Case) -> dict[str, float | None]:
    """The report's metrics (``scenarios.METRICS`` keys) of one run, in JSON units.

    Parameters
    ----------
    result : SimulationResult
    case : Case
        Supplies the reference, the settling band and the run length.
    """
    out: dict[str, float | None] = dict.fromkeys(METRICS)
    t, y, u, e = result.t, result.y, result.u, result.e
    ref = case.reference
    if case.kind == "sine":
        start = _sine_window(case.duration, ref.omega)
        if start is not None:
            sm = _m.sine_metrics(t, y, amplitude=ref.amplitude, omega=ref.omega, phase=ref.phase,
                                 t_start=start)
            out["amplitude_attenuation_pct"] = sm.amplitude_attenuation_pct
            out["amplitude_error_pct"] = abs(sm.amplitude_attenuation_pct)
            out["phase_lag_deg"] = sm.phase_lag_deg
    else:
        st = _m.step_metrics(t, y, final_value=ref.final_value, t0=ref.at, initial_value=ref.initial,
                             band=case.band)
        d = st.to_dict()
        out.update({k: d[k] for k in ("rise_time_s", "peak_time_s", "overshoot_pct", "settling_time_s",
                                      "steady_state_value_m", "steady_state_error_m")})
        sse = d["steady_state_error_m"]
        out["steady_state_abs_error_m"] = None if sse is None else abs(sse)
        for k in ("rise_time", "peak_time", "settling_time"):
            v = d[f"{k}_s"]
            out[f"{k}_abs_s"] = None if v is None else ref.at + v  # absolute, as the paper prints
    out.update({k: v for k, v in _m.tracking_metrics(t, e).to_dict().items() if k in out})
    out.update(_m.effort_metrics(t, u).to_dict())
    tail = t >= t[0] + 0.8 * (t[-1] - t[0])
    out["steady_total_variation_v"] = float(_m.total_variation(u[tail]))
    if case.kind == "step":
        out["output_steady_variation_m"] = float(_m.total_variation(y[tail]))
    clamped = result.signals.get("clamped")
    out["clamp_share_pct"] = None if clamped is None else 100.0 * float(np.mean(clamped))
    return {k: (None if v is None or not math.isfinite(float(v)) else float(v)) for k, v in out.items()}


def _complete(values: Mapping[str, float | None], case: Case) -> dict[str, float | None]:
    """Fill derived keys both ways (durations <-> absolute times, |error| from values)."""
    out = dict(values)
    ref = case.reference
    if case.kind == "step":
        for k in ("rise_time", "peak_time", "settling_time"):
            dur, ab = f"{k}_s", f"{k}_abs_s"
            if out.get(dur) is None and out.get(ab) is not None:
                out[dur] = out[ab] - ref.at
            if out.get(ab) is None and out.get(dur) is not None:
                out[ab] = out[dur] + ref.at
        if out.get("steady_state_error_m") is None and out.get("steady_state_value_m") is not None:
            out["steady_state_error_m"] = ref.final_value - out["steady_state_value_m"]
        sse = out.get("steady_state_error_m")
        if out.get("steady_state_abs_error_m") is None:
            out["steady_state_abs_error_m"] = None if sse is None else abs(sse)
    elif out.get("amplitude_error_pct") is None and out.get("amplitude_attenuation_pct") is not None:
        out["amplitude_error_pct"] = abs(out["amplitude_attenuation_pct"])
    return out


def paper_metrics(case: Case, label: str) -> dict[str, float | None]:
    """The paper's published values of a case and controller, with the derived keys."""
    return _complete(case.paper.get(label, {}), case)


def _ours(study: Study, case: Case, label: str) -> dict[str, float | None]:
    run = study.run(case.id, label)
    if run is None or run.failed:
        return {}
    return _complete(run.metrics, case)


# --------------------------------------------------------------------------- running
def scenario_tuned_gains(scenarios) -> tuple[dict, str]:
    """The base gains a scenario file asks for (its ``tuned`` setting) and their source."""
    if scenarios.tuned == "none":
        return {}, "none (controller defaults)"
    if scenarios.tuned == "package":
        return load_tuned(None), "packaged ehservo/study/data/tuned.toml"
    return load_tuned(scenarios.tuned), scenarios.tuned


def run_study(scenarios: ScenarioSet, tuned: Mapping[str, TunedEntry] | None = None, *,
              tuned_source: str = "", progress: Callable[[int, int, str], None] | None = None,
              command: str = "ehservo reproduce") -> Study:
    """Simulate every case of a scenario set with every compared controller.

    Parameters
    ----------
    scenarios : ScenarioSet
    tuned : Mapping, optional
        kind -> :class:`~ehservo.study.scenarios.TunedEntry`; default: the file named by
        ``scenarios.tuned`` (the packaged ``tuned.toml`` for ``"package"``).
    tuned_source : str
        Description of where ``tuned`` came from (for the report).
    progress : callable, optional
        ``progress(done, total, what)`` after each run.
    command : str
        The command line to print in the report.

    Returns
    -------
    Study
    """
    from ehservo.sim.simulation import simulate_batch

    if tuned is None:
        tuned, tuned_source = scenario_tuned_gains(scenarios)
    controllers = resolve_controllers(scenarios, tuned)
    total = len(controllers)
    start = time.perf_counter()
    runs: list[RunRecord] = []
    for case in scenarios.cases:
        estimator = case.estimator or default_estimator(case.plant)
        daq = case.daq or default_daq(case.plant)
        for label in case.controllers:
            ctrl, source = controllers[(case.id, label)]
            batch = simulate_batch(case.plant, ctrl, case.reference, duration=case.duration, ts=case.ts,
                                   estimator=estimator, daq=daq, rng=case.seed, log=True)
            result = batch[0]
            failed = bool(batch.failed[0])
            metrics = dict.fromkeys(METRICS) if failed else run_metrics(result, case)
            runs.append(RunRecord(case, label, ctrl, source, result, failed,
                                  float(batch.fail_time[0]) if failed else None, metrics))
            if progress is not None:
                progress(len(runs), total, f"{case.id}/{label}")
    return Study(scenarios, tuple(runs), dict(tuned), tuned_source, time.perf_counter() - start,
                 command)


# --------------------------------------------------------------------------- claims
@dataclass(frozen=True)
class Comparison:
    """One checked inequality (or tolerance) behind a verdict.

    Attributes
    ----------
    text : str
        Human-readable statement with the numbers.
    holds : bool
        Whether it supports the claim.
    values : dict
        The numbers compared (JSON units).
    """

    text: str
    holds: bool
    values: Mapping[str, Any]


@dataclass(frozen=True)
class Verdict:
    """Verdict of a claim on one data source (our runs, or the paper's numbers).

    ``verdict`` is ``"supported"`` (every comparison holds), ``"partly"`` (some
    do), ``"not supported"`` (none does) or ``"not checked"`` (no comparison
    possible: cases or numbers missing).
    """

    verdict: str
    comparisons: tuple[Comparison, ...]

    @property
    def score(self) -> str:
        """``"k/n"``: comparisons that hold out of those made."""
        return f"{sum(c.holds for c in self.comparisons)}/{len(self.comparisons)}"

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "score": self.score,
                "comparisons": [{"text": c.text, "holds": c.holds, "values": dict(c.values)}
                                for c in self.comparisons]}


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and whether the runs (and the paper's own numbers) support it."""

    id: str
    statement: str
    source: str
    method: str
    ours: Verdict
    paper: Verdict

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "statement": self.statement, "source": self.source, "method": self.method,
                "ours": self.ours.to_dict(), "paper": self.paper.to_dict()}


def _verdict(comparisons: list[Comparison]) -> Verdict:
    if not comparisons:
        return Verdict("not checked", ())
    n = sum(c.holds for c in comparisons)
    word = "supported" if n == len(comparisons) else "not supported" if n == 0 else "partly"
    return Verdict(word, tuple(comparisons))


#: below these differences two numbers count as equal in the claims (JSON units, by key suffix):
#: 1 um (the bench's ADC step is 49 um), 0.001 %, 0.0001 deg, 0.1 ms, 1 mV
_RESOLUTION = {"_m": 1e-6, "_pct": 1e-3, "_deg": 1e-4, "_s": 1e-4, "_v": 1e-3}


def _resolution(key: str) -> float:
    for suffix, res in _RESOLUTION.items():
        if key.endswith(suffix):
            return res
    return 1e-4 if key == "chattering_index" else 1e-9  # chattering index; IAE/ITAE [m s, m s^2]


def _less(a: float, b: float, key: str) -> tuple[bool, str]:
    """``a < b`` by more than the resolution of ``key``; the note says when they are equal."""
    res = _resolution(key)
    if abs(b - a) <= res:
        return False, f" (equal within {_fmt(res, key, 2)})"
    return a < b, ""


def _fmt(value: float | None, key: str, digits: int = 4) -> str:
    if value is None:
        return "n/a"
    m = METRICS.get(key)
    unit = m.unit if m else ""
    scale = m.scale if m else 1.0
    return f"{value * scale:.{digits}g} {unit}".rstrip()


def _short(case: Case) -> str:
    return case.figure or case.id


def _sines(cases: Sequence[Case]) -> list[Case]:
    return [c for c in cases if c.kind == "sine"]


def _steps(cases: Sequence[Case]) -> list[Case]:
    return [c for c in cases if c.kind == "step"]


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def _pairs(cases: Sequence[Case], vary: str) -> list[tuple[Case, Case]]:
    """Pairs of cases of one study that differ only in ``vary`` (ordered: low, high)."""
    out = []
    for i, a in enumerate(cases):
        for b in cases[i + 1:]:
            if a.study != b.study or a.kind != b.kind:
                continue
            ra, rb = a.reference, b.reference
            if a.kind == "sine":
                props = {"amplitude": (ra.amplitude, rb.amplitude), "omega": (ra.omega, rb.omega)}
            else:
                props = {"final": (ra.final_value, rb.final_value), "at": (ra.at, rb.at),
                         "initial": (ra.initial, rb.initial)}
            if vary not in props or _close(*props[vary]):
                continue
            if all(_close(*v) for k, v in props.items() if k != vary):
                lo, hi = (a, b) if props[vary][0] < props[vary][1] else (b, a)
                out.append((lo, hi))
    return out


_Getter = Callable[[Case, str], Mapping[str, float | None]]


def check_claims(study: Study) -> list[Claim]:
    """Check the paper's claims on our runs and on the paper's own numbers.

    Every claim is a set of comparisons between cases or controllers; a
    comparison is made only where both numbers exist. Cases are matched by
    their references (same study, same kind, the property in question
    varied, the others equal), not by their ids, so a user's scenario file is
    checked the same way. The roles of the paper's SMC and DSVSC are the
    controller labels ``[claims] smc`` / ``dsvsc`` of the scenario file.

    Returns
    -------
    list of Claim
        In the order of the paper's sections 5 and 6.
    """
    sc = study.scenarios
    cfg = sc.claims
    cases = list(sc.cases)
    smc, dsvsc = cfg.smc, cfg.dsvsc
    labels = (dsvsc, smc)

    def ours(case: Case, label: str):
        return _ours(study, case, label)

    def paper(case: Case, label: str):
        return paper_metrics(case, label)

    claims: list[Claim] = []

    def add(cid: str, statement: str, source: str, method: str,
            build: Callable[[_Getter], list[Comparison]]) -> None:
        claims.append(Claim(cid, statement, source, method, _verdict(build(ours)), _verdict(build(paper))))

    # 1. overshoot ------------------------------------------------------------------
    def overshoot(get: _Getter) -> list[Comparison]:
        out = []
        for c in _steps(cases):
            if not {smc, dsvsc} <= set(c.controllers):
                continue
            a, b = get(c, dsvsc).get("overshoot_pct"), get(c, smc).get("overshoot_pct")
            if a is None or b is None:
                continue
            holds, note = _less(a, b, "overshoot_pct")
            out.append(Comparison(f"{_short(c)} ({c.study}): {dsvsc} {a:.4g} % vs {smc} {b:.4g} %{note}",
                                  holds, {"case": c.id, dsvsc: a, smc: b}))
        return out

    add("overshoot", f"{dsvsc.upper()} has a smaller overshoot than {smc.upper()} (simulation and bench).",
        "sections 5, 6.2 and 7", "overshoot % of every step case, compared per case", overshoot)

    # 2. chattering on the bench ------------------------------------------------------
    def chatter(get: _Getter) -> list[Comparison]:
        out = []
        for c in cases:
            if c.study != "bench" or not {smc, dsvsc} <= set(c.controllers):
                continue
            a, b = get(c, smc), get(c, dsvsc)
            ci_s, ci_d = a.get("chattering_index"), b.get("chattering_index")
            tv_s, tv_d = a.get("control_total_variation_v"), b.get("control_total_variation_v")
            if None in (ci_s, ci_d, tv_s, tv_d):
                continue
            out.append(Comparison(f"{_short(c)}: {smc} chattering index {ci_s:.3g} >= {cfg.chatter_index:g}",
                                  ci_s >= cfg.chatter_index, {"case": c.id, "index": ci_s}))
            out.append(Comparison(f"{_short(c)}: {dsvsc} chattering index {ci_d:.3g} < {cfg.chatter_index:g}",
                                  ci_d < cfg.chatter_index, {"case": c.id, "index": ci_d}))
            ratio = tv_s / tv_d if tv_d > 0 else math.inf
            out.append(Comparison(
                f"{_short(c)}: control total variation {smc} {tv_s:.4g} V vs {dsvsc} {tv_d:.4g} V "
                f"(ratio {ratio:.3g} >= {cfg.chatter_ratio:g})",
                ratio >= cfg.chatter_ratio, {"case": c.id, smc: tv_s, dsvsc: tv_d}))
        return out

    add("chattering", f"On the bench {smc.upper()} chatters and {dsvsc.upper()} does not.",
        "sections 6.2 and 7",
        f"per bench case: chattering index (share of the power of u above 50 Hz) of {smc} >= "
        f"{cfg.chatter_index:g} and of {dsvsc} below it, and the control total variation of {smc} "
        f"at least {cfg.chatter_ratio:g} times that of {dsvsc}", chatter)

    # 3. smoother after steady state ----------------------------------------------------
    def smooth(get: _Getter) -> list[Comparison]:
        out = []
        for c in _steps(cases):
            if c.study != "bench" or not {smc, dsvsc} <= set(c.controllers):
                continue
            a = get(c, dsvsc).get("output_steady_variation_m")
            b = get(c, smc).get("output_steady_variation_m")
            if a is None or b is None:
                continue
            holds, note = _less(a, b, "output_steady_variation_m")
            out.append(Comparison(f"{_short(c)}: output variation over the last 20 % {dsvsc} "
                                  f"{a * 1e3:.4g} mm vs {smc} {b * 1e3:.4g} mm{note}", holds,
                                  {"case": c.id, dsvsc: a, smc: b}))
        return out

    add("smooth", f"{dsvsc.upper()} gives a smoother response curve after reaching steady state (bench).",
        "section 6.2", "total variation of the position over the last 20 % of each bench step run", smooth)

    # 4./5. sine amplitude error vs amplitude and frequency --------------------------------
    def grows(vary: str, increasing: bool, key: str, study_filter: str | None):
        def build(get: _Getter) -> list[Comparison]:
            out = []
            for lo, hi in _pairs(_sines(cases) if key in ("amplitude_error_pct", "phase_lag_deg")
                                 else _steps(cases), vary):
                if study_filter and lo.study != study_filter:
                    continue
                for label in labels:
                    if label not in lo.controllers or label not in hi.controllers:
                        continue
                    a, b = get(lo, label).get(key), get(hi, label).get(key)
                    if a is None or b is None:
                        continue
                    first, second = (lo, hi) if increasing else (hi, lo)
                    va, vb = (a, b) if increasing else (b, a)
                    holds, note = _less(va, vb, key)
                    out.append(Comparison(
                        f"{lo.study}, {label}: {_fmt(va, key)} ({_short(first)}) -> {_fmt(vb, key)} "
                        f"({_short(second)}){note}", holds,
                        {"cases": [first.id, second.id], "label": label, "values": [va, vb]}))
            return out
        return build

    add("sine_amplitude", "The sine amplitude error grows with the sine amplitude.", "sections 5 and 6.2",
        "amplitude error |attenuation| % of sine cases that differ only in amplitude (same study, "
        "same frequency), smaller amplitude -> larger", grows("amplitude", True, "amplitude_error_pct", None))
    add("sine_frequency", "The sine amplitude error grows as the sine frequency decreases.",
        "sections 5 and 6.2", "amplitude error |attenuation| % of sine cases that differ only in "
        "frequency, higher frequency -> lower", grows("omega", False, "amplitude_error_pct", None))

    # 6. phase lag unchanged in simulation ---------------------------------------------
    def phase_unchanged(get: _Getter) -> list[Comparison]:
        out = []
        sims = [c for c in _sines(cases) if c.study == "simulation"]
        for label in labels:
            vals = [(c, get(c, label).get("phase_lag_deg")) for c in sims if label in c.controllers]
            vals = [(c, v) for c, v in vals if v is not None]
            if len(vals) < 2:
                continue
            spread = max(v for _, v in vals) - min(v for _, v in vals)
            listing = ", ".join(f"{_short(c)} {v:.3g} deg" for c, v in vals)
            out.append(Comparison(f"{label}: spread {spread:.3g} deg <= {cfg.phase_unchanged_deg:g} deg "
                                  f"({listing})", spread <= cfg.phase_unchanged_deg,
                                  {"label": label, "spread_deg": spread}))
        return out

    add("phase_unchanged_sim", "In simulation the phase lag remains basically unchanged across the sines.",
        "section 5", f"spread (max - min) of the phase lag over the simulation sine cases, per "
        f"controller, at most {cfg.phase_unchanged_deg:g} deg", phase_unchanged)

    # 7. bench: phase lag grows with amplitude and frequency -------------------------------
    def phase_grows(get: _Getter) -> list[Comparison]:
        out = grows("amplitude", True, "phase_lag_deg", "bench")(get)
        out += grows("omega", True, "phase_lag_deg", "bench")(get)
        return out

    add("phase_grows_bench", "On the bench the phase lag grows when the sine amplitude or frequency grows.",
        "section 6.2", "phase lag of bench sine cases that differ only in amplitude, or only in "
        "frequency", phase_grows)

    # 8. step: steady-state error and overshoot grow with the final value -------------------
    def step_grows(get: _Getter) -> list[Comparison]:
        return grows("final", True, "steady_state_abs_error_m", None)(get) + \
            grows("final", True, "overshoot_pct", None)(get)

    add("step_amplitude", "The step steady-state error and the overshoot grow with the step's final value.",
        "sections 5 and 6.2", "|steady-state error| and overshoot % of step cases that differ only in "
        "the final value (same study, same step time)", step_grows)

    # 9./10. unchanged step metrics ------------------------------------------------------
    def unchanged(vary: str, keys: Sequence[str], study_filter: str | None):
        def build(get: _Getter) -> list[Comparison]:
            out = []
            for lo, hi in _pairs(_steps(cases), vary):
                if study_filter and lo.study != study_filter:
                    continue
                for label in labels:
                    if label not in lo.controllers or label not in hi.controllers:
                        continue
                    for key in keys:
                        a, b = get(lo, label).get(key), get(hi, label).get(key)
                        if a is None or b is None:
                            continue
                        diff = abs(b - a)
                        if key.endswith("_s"):
                            tol, tol_text = cfg.time_unchanged_s, f"{cfg.time_unchanged_s * 1e3:g} ms"
                        elif key.endswith("_pct"):
                            tol = max(cfg.relative_unchanged * max(abs(a), abs(b)), 0.05)
                            tol_text = f"{tol:.3g} %"
                        else:
                            tol = max(cfg.relative_unchanged * max(abs(a), abs(b)), 1e-5)
                            tol_text = f"{tol * 1e3:.3g} mm"
                        m = METRICS.get(key)
                        name = (m.label if m else key).split(" (")[0]
                        out.append(Comparison(
                            f"{lo.study}, {label}, {name}: {_fmt(a, key)} ({_short(lo)}) vs {_fmt(b, key)} "
                            f"({_short(hi)}), |diff| <= {tol_text}", diff <= tol,
                            {"cases": [lo.id, hi.id], "label": label, "key": key, "values": [a, b]}))
            return out
        return build

    add("step_time", "The step time does not affect the step metrics.", "section 5 (Fig. 8 b vs f)",
        "rise time, overshoot, settling time (from t0) and |steady-state error| of step cases that "
        "differ only in the step time", unchanged(
            "at", ("rise_time_s", "overshoot_pct", "settling_time_s", "steady_state_abs_error_m"), None))
    add("step_times_unchanged", "Rise time and settling time remain basically unchanged as the step's "
        "final value grows.", "sections 5 and 6.2", "rise time and settling time (from t0) of step cases "
        "that differ only in the final value", unchanged("final", ("rise_time_s", "settling_time_s"), None))

    # 11. simulation vs bench -----------------------------------------------------------
    def sim_vs_bench(get: _Getter) -> list[Comparison]:
        out = []
        sims = [c for c in cases if c.study == "simulation"]
        for b in (c for c in cases if c.study == "bench"):
            rb = b.reference
            match = []
            for s in sims:
                rs = s.reference
                if s.kind != b.kind:
                    continue
                if b.kind == "sine" and _close(rs.amplitude, rb.amplitude) and _close(rs.omega, rb.omega):
                    match.append((0.0, s))
                elif b.kind == "step" and _close(rs.final_value, rb.final_value) and _close(rs.initial, rb.initial):
                    match.append((abs(rs.at - rb.at), s))
            key = "amplitude_error_pct" if b.kind == "sine" else "steady_state_abs_error_m"
            for _, s in sorted(match, key=lambda m: m[0]):
                for label in labels:
                    if label not in s.controllers or label not in b.controllers:
                        continue
                    for k in (key, "rmse_m"):
                        vs, vb = get(s, label).get(k), get(b, label).get(k)
                        if vs is None or vb is None:
                            continue
                        holds, note = _less(vs, vb, k)
                        out.append(Comparison(f"{label}, {METRICS[k].label.split(' (')[0]}: "
                                              f"simulation {_fmt(vs, k)} ({_short(s)}) < bench {_fmt(vb, k)} "
                                              f"({_short(b)}){note}", holds,
                                              {"cases": [s.id, b.id], "label": label, "key": k,
                                               "values": [vs, vb]}))
        return out

    add("sim_vs_bench", "The control errors of the experiment (bench) are greater than those of the "
        "simulation.", "section 6.2", "each bench case against every simulation case with the same reference "
        "(for steps: the same final value, any step time): amplitude error % (sine) or "
        "|steady-state error| (step), and RMS error",
        sim_vs_bench)

    # 12. better tracking ---------------------------------------------------------------
    def tracking(get: _Getter) -> list[Comparison]:
        out = []
        for c in cases:
            if not {smc, dsvsc} <= set(c.controllers):
                continue
            keys = ["iae", "amplitude_error_pct" if c.kind == "sine" else "steady_state_abs_error_m"]
            for k in keys:
                a, b = get(c, dsvsc).get(k), get(c, smc).get(k)
                if a is None or b is None:
                    continue
                name = "IAE" if k == "iae" else ("amplitude error" if c.kind == "sine" else "|steady-state error|")
                holds, note = _less(a, b, k)
                out.append(Comparison(f"{_short(c)} ({c.study}), {name}: {dsvsc} {_fmt(a, k)} vs {smc} "
                                      f"{_fmt(b, k)}{note}", holds, {"case": c.id, "key": k, dsvsc: a, smc: b}))
        return out

    add("tracking", f"{dsvsc.upper()} tracks better than {smc.upper()}.", "sections 5, 6.2 and 7",
        "IAE of every case, and the amplitude error (sine) or |steady-state error| (step), "
        f"{dsvsc} smaller than {smc}", tracking)
    return claims


# --------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class TableData:
    """A rendered table: title, header, rows of strings, note."""

    id: str
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "title": self.title, "header": list(self.header),
                "rows": [list(r) for r in self.rows], "note": self.note}


def _cell(value: float | None, key: str, digits: int) -> str:
    if value is None:
        return "-"
    m = METRICS[key]
    return f"{value * m.scale:.{digits}g}"


def paper_tables(study: Study) -> list[TableData]:
    """The tables of the scenario file, in the paper's layout, paper's values beside ours.

    Rows: metric x case (the case's ``label``); columns: for each controller
    of the tables' cases, the paper's value and ours. A metric that does not
    apply to a case's reference (a step metric for a sine) gives no row.
    """
    out = []
    sc = study.scenarios
    for spec in sc.tables:
        cases = [sc.case(i) for i in spec.cases]
        labels: list[str] = []
        for c in cases:
            for label in c.controllers:
                if label not in labels:
                    labels.append(label)
        # the paper's DSVSC column comes first, as in Tables 3 and 4
        roles = [sc.claims.dsvsc, sc.claims.smc]
        labels.sort(key=lambda x: roles.index(x) if x in roles else len(roles))
        header = ("Evaluating indicator", "Case") + tuple(
            f"{label.upper()} {src}" for label in labels for src in ("paper", "ours"))
        rows = []
        for key in spec.metrics:
            m = METRICS[key]
            for c in cases:
                if m.applies not in ("any", c.kind):
                    continue
                row = [m.label, c.label]
                for label in labels:
                    p = paper_metrics(c, label).get(key) if label in c.controllers else None
                    o = _ours(study, c, label).get(key) if label in c.controllers else None
                    row += [_cell(p, key, 6), _cell(o, key, 4)]
                rows.append(tuple(row))
        out.append(TableData(spec.id, spec.title, header, tuple(rows), spec.note))
    return out


def effort_table(study: Study) -> TableData:
    """Chattering and effort of every run: total variation, chattering index, clamp share."""
    keys = ("control_total_variation_v", "steady_total_variation_v", "chattering_index", "clamp_share_pct")
    header = ("Case", "Study", "Controller", "TV of u (V)", "TV of u, last 20 % (V)",
              "Chattering index", "Clamp share (%)")
    rows = []
    for r in study.runs:
        cells = [_cell(r.metrics.get(k), k, 4) for k in keys]
        rows.append((_short(r.case), r.case.study, r.label + (" (failed)" if r.failed else ""), *cells))
    return TableData("effort", "Chattering and control effort", header, tuple(rows),
                     "TV: total variation sum |u[k+1] - u[k]|; chattering index: share of the power of u "
                     "above 50 Hz (metrics.chattering_index); clamp share: samples with |u| at the "
                     "actuator limit u0.")


def metrics_table(study: Study) -> TableData:
    """Our main metrics of every run."""
    keys = ("amplitude_attenuation_pct", "phase_lag_deg", "rise_time_s", "overshoot_pct",
            "settling_time_s", "steady_state_error_m", "rmse_m", "max_abs_error_m", "iae")
    header = ("Case", "Controller") + tuple(METRICS[k].label for k in keys)
    rows = []
    for r in study.runs:
        rows.append((_short(r.case), r.label + (" (failed)" if r.failed else ""),
                     *(_cell(r.metrics.get(k), k, 4) for k in keys)))
    return TableData("metrics", "All metrics of our runs", header, tuple(rows),
                     "Step times are measured from the step instant t0; '-' = not applicable or undefined.")


def gains_table(study: Study) -> TableData:
    """The controllers simulated: label, kind, gains and their source."""
    rows = []
    seen: dict[tuple[str, str], list[str]] = {}
    for r in study.runs:
        gains = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in r.controller.gains().items())
        seen.setdefault((r.label, r.controller.name, gains, r.gains_source), []).append(r.case.id)
    for (label, kind, gains, source), ids in seen.items():
        rows.append((label, kind, gains, source, ", ".join(ids)))
    return TableData("controllers", "Controllers and gains", ("Label", "Kind", "Gains", "Source", "Cases"),
                     tuple(rows))


# --------------------------------------------------------------------------- figures
def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _envelope(t: np.ndarray, y: np.ndarray, buckets: int = 1200) -> tuple[np.ndarray, np.ndarray]:
    """Min/max per bucket, interleaved ("peak detect"): what a long line looks like at figure size.

    A chattering command switching every sample draws as a band either way; drawing the
    envelope instead of 10^4 segments makes the figures several times faster.
    """
    n = t.size
    if n <= 2 * buckets:
        return t, y
    k = n // buckets
    m = k * buckets
    yb = y[:m].reshape(buckets, k)
    tb = t[:m].reshape(buckets, k)
    lo_i, hi_i = np.argmin(yb, axis=1), np.argmax(yb, axis=1)
    first = np.minimum(lo_i, hi_i)
    second = np.maximum(lo_i, hi_i)
    rows = np.arange(buckets)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def _line(ax, t, y, *args, **kwargs):
    ax.plot(*_envelope(t, y), *args, **kwargs)


_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def _crest(case: Case, t: np.ndarray, r: np.ndarray) -> float:
    """Time of the highest reference sample in the last period of a sine."""
    period = 2.0 * math.pi / case.reference.omega
    last = np.flatnonzero(t >= t[-1] - period)
    return float(t[last[np.argmax(r[last])]]) if last.size else float(t[-1])


def _zoom_window(case: Case, runs: Sequence[RunRecord]) -> slice:
    """Samples shown in the zoom panel: after the step, or around a crest of the last period."""
    t = runs[0].result.t
    if case.kind == "step":
        return slice(int(np.searchsorted(t, case.reference.at)), None)
    tc = _crest(case, t, runs[0].result.r)
    win = 2.0 * math.pi / case.reference.omega / 40.0
    return slice(int(np.searchsorted(t, tc - win)), int(np.searchsorted(t, tc + win, side="right")))


def _zoom(ax, case: Case, runs: Sequence[RunRecord]) -> None:
    t = runs[0].result.t
    r = runs[0].result.r
    ref = case.reference
    if case.kind == "step":
        final = ref.final_value
        span = abs(final - ref.initial)
        lo, hi = final - 0.03 * span, final + 0.03 * span
        for run in runs:
            ss = run.metrics.get("steady_state_value_m")
            if ss is not None:
                lo, hi = min(lo, ss - 0.01 * span), max(hi, ss + 0.01 * span)
        ax.set_xlim(ref.at, t[-1])
        ax.set_ylim(lo * 1e3, hi * 1e3)
        ax.set_title("zoom: steady state", fontsize=9)
    else:
        sel = _zoom_window(case, runs)
        tc = _crest(case, t, r)
        win = 2.0 * math.pi / ref.omega / 40.0
        crest, amp = float(r[sel].max()), ref.amplitude
        lo, hi = crest - 0.02 * amp, crest + 0.01 * amp
        for run in runs:  # widen to show the outputs, but not beyond +/-10 % of the amplitude
            if not run.failed:
                lo = max(min(lo, float(np.nanmin(run.result.y[sel]))), crest - 0.1 * amp)
                hi = min(max(hi, float(np.nanmax(run.result.y[sel]))), crest + 0.1 * amp)
        ax.set_xlim(tc - win, tc + win)
        ax.set_ylim(lo * 1e3, hi * 1e3)
        ax.set_title("zoom: a crest of the last period", fontsize=9)


def plot_case(case: Case, runs: Sequence[RunRecord], path: str | Path, *, dpi: int = 90) -> Path:
    """The paper's layout for one case: responses, zoom, error, control, s and p.

    Panels: reference and every controller's position [mm]; the same zoomed
    on the steady state (step) or a crest (sine); the error r - y [mm]; the
    control u [V]; then one panel per controller that logs ``s`` (SMC family)
    or ``p`` (DSVSC).
    """
    plt = _pyplot()
    internal = []  # one internal signal per controller: s (SMC family) or p (DSVSC)
    for run in runs:
        name = next((n for n in _INTERNAL if n in run.result.signals), None)
        if name is not None:
            internal.append((run, name))
    nrows = 2 + (len(internal) + 1) // 2
    fig, axes = plt.subplots(nrows, 2, figsize=(11, 2.6 * nrows + 0.6))
    fig.subplots_adjust(left=0.085, right=0.985, top=1 - 0.75 / (2.6 * nrows + 0.6), bottom=0.06,
                        hspace=0.5, wspace=0.25)
    axes = np.atleast_2d(axes)
    t = runs[0].result.t
    zoom = _zoom_window(case, runs)
    for ax, sel in ((axes[0, 0], slice(None)), (axes[0, 1], zoom)):
        # the full view draws envelopes, the zoom the samples of its window
        draw = _line if sel == slice(None) else (lambda a, x, y, *p, **k: a.plot(x, y, *p, **k))
        draw(ax, t[sel], runs[0].result.r[sel] * 1e3, "k--", lw=1.0, label="reference")
        for i, run in enumerate(runs):
            draw(ax, t[sel], run.result.y[sel] * 1e3, color=_COLORS[i % len(_COLORS)], lw=1.1,
                 label=run.label.upper() + (" (failed)" if run.failed else ""))
        ax.set_ylabel("position [mm]")
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[0, 0].set_title("response", fontsize=9)
    _zoom(axes[0, 1], case, runs)
    for i, run in enumerate(runs):
        color = _COLORS[i % len(_COLORS)]
        _line(axes[1, 0], t, run.result.e * 1e3, color=color, lw=0.8, label=run.label.upper())
        _line(axes[1, 1], t, run.result.u, color=color, lw=0.6, label=run.label.upper())
    axes[1, 0].set_ylabel("error r - y [mm]")
    axes[1, 0].set_title("error", fontsize=9)
    axes[1, 1].set_ylabel("control u [V]")
    axes[1, 1].set_title("control signal", fontsize=9)
    axes[1, 1].legend(loc="best", fontsize=8)
    if case.kind == "step":
        # the error of a step is dominated by the step itself: show the tracking phase
        ref = case.reference
        span = abs(ref.final_value - ref.initial) * 1e3
        axes[1, 0].set_ylim(-0.1 * span, 0.1 * span)
    slots = [axes[2 + k // 2, k % 2] for k in range(2 * (nrows - 2))]
    for ax, (run, name) in zip(slots, internal):
        color = _COLORS[list(runs).index(run) % len(_COLORS)]
        _line(ax, t, run.result.signals[name], color=color, lw=0.7)
        ax.set_title(f"{name} ({run.label.upper()})", fontsize=9)
        ax.set_ylabel(name)
    for ax in slots[len(internal):]:
        ax.set_visible(False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle(f"{case.figure + ': ' if case.figure else ''}{case.title}", fontsize=10, y=0.995)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_overview(cases: Sequence[Case], study: Study, path: str | Path, title: str, *, dpi: int = 80) -> Path:
    """The responses of several cases side by side (the paper's Fig. 8 / Fig. 10 grid)."""
    plt = _pyplot()
    n = len(cases)
    ncols = 2 if n > 1 else 1
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.5 * ncols, 2.8 * nrows + 0.5), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.98, top=1 - 0.7 / (2.8 * nrows + 0.5), bottom=0.07,
                        hspace=0.55, wspace=0.2)
    for ax, case in zip(axes.flat, cases):
        runs = [study.run(case.id, label) for label in case.controllers]
        runs = [r for r in runs if r is not None]
        t = runs[0].result.t
        _line(ax, t, runs[0].result.r * 1e3, "k--", lw=1.0, label="reference")
        for i, run in enumerate(runs):
            _line(ax, t, run.result.y * 1e3, color=_COLORS[i % len(_COLORS)], lw=1.0, label=run.label.upper())
        ax.set_title(f"{case.figure or case.id}: {case.reference_text}", fontsize=9)
        ax.set_xlabel("time [s]", fontsize=8)
        ax.set_ylabel("position [mm]", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes.flat[0].legend(loc="best", fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10, y=0.995)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- documents
def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_table(t: TableData) -> str:
    lines = ["| " + " | ".join(_md_escape(h) for h in t.header) + " |",
             "|" + "|".join("---" for _ in t.header) + "|"]
    lines += ["| " + " | ".join(_md_escape(c) for c in row) + " |" for row in t.rows]
    return "\n".join(lines)


def _html_table(t: TableData) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in t.rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


class _Doc:
    """A tiny document model rendered both to Markdown and to self-contained HTML."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.md: list[str] = []
        self.html: list[str] = []

    def heading(self, level: int, text: str, anchor: str = "") -> None:
        self.md.append(f"{'#' * level} {text}")
        aid = f' id="{html.escape(anchor)}"' if anchor else ""
        self.html.append(f"<h{level}{aid}>{html.escape(text)}</h{level}>")

    def para(self, text: str) -> None:
        self.md.append(text)
        self.html.append(f"<p>{html.escape(text)}</p>")

    def code(self, text: str) -> None:
        self.md.append(f"```\n{text}\n```")
        self.html.append(f"<pre>{html.escape(text)}</pre>")

    def bullets(self, items: Sequence[str]) -> None:
        if not items:
            return
        self.md.append("\n".join(f"* {i}" for i in items))
        self.html.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in items) + "</ul>")

    def table(self, t: TableData, level: int = 3) -> None:
        self.heading(level, t.title, t.id)
        self.md.append(_md_table(t))
        self.html.append(_html_table(t))
        if t.note:
            self.md.append(f"*{t.note}*")
            self.html.append(f'<p class="note">{html.escape(t.note)}</p>')

    def image(self, rel: str, caption: str) -> None:
        self.md.append(f"![{caption}]({rel})")
        data = base64.b64encode((self.root / rel).read_bytes()).decode("ascii")
        self.html.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                         f"<figcaption>{html.escape(caption)}</figcaption></figure>")

    def render_md(self) -> str:
        return "\n\n".join(self.md) + "\n"

    def render_html(self, title: str) -> str:
        style = ("body{font-family:sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}"
                 "table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}"
                 "th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}"
                 "th{background:#eee}td:first-child,td:nth-child(2){text-align:left}"
                 "img{max-width:100%}figure{margin:1em 0}figcaption{font-size:0.85em;color:#555}"
                 "pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}.note{font-size:0.85em;color:#555}")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{style}</style></head><body>\n"
                + "\n".join(self.html) + "\n</body></html>\n")


def _claims_table(claims: Sequence[Claim]) -> TableData:
    rows = tuple((c.statement, f"{c.ours.verdict} ({c.ours.score})", f"{c.paper.verdict} ({c.paper.score})")
                 for c in claims)
    return TableData("claims-summary", "Claims of the paper: verdicts",
                     ("Claim", "Our runs", "The paper's own numbers"), rows,
                     "supported: every comparison holds; partly: some do; not supported: none does; "
                     "not checked: no comparison possible (k/n: comparisons that hold / made).")


def _notes(study: Study) -> list[str]:
    notes = []
    for case in study.scenarios.cases:
        if case.kind == "sine":
            start = _sine_window(case.duration, case.reference.omega)
            period = 2.0 * math.pi / case.reference.omega
            if start == 0.0:
                notes.append(f"{_short(case)}: the run holds only one period ({period:.4g} s), so the sine "
                             f"fit covers the whole record, start-up transient included.")
            elif start is None:
                notes.append(f"{_short(case)}: the run is shorter than one period ({period:.4g} s): "
                             f"no amplitude attenuation or phase lag.")
        else:
            p = case.plant.params
            vmax = p.Kv * p.u0 / p.Kf  # no-load speed at the actuator limit [m/s]
            span = abs(case.reference.final_value - case.reference.initial)
            bound = 0.8 * span / vmax
            below = [f"{label.upper()} {v['rise_time_s']:.4g} s" for label in case.controllers
                     if (v := paper_metrics(case, label)).get("rise_time_s") is not None
                     and v["rise_time_s"] < bound]
            paper = (f" The paper's rise time{'s' if len(below) > 1 else ''} ({', '.join(below)}) "
                     f"{'are' if len(below) > 1 else 'is'} below this bound.") if below else ""
            notes.append(f"{_short(case)}: at |u| <= u0 = {p.u0:g} V the linear model moves at most "
                         f"Kv u0 / Kf = {vmax * 1e3:.4g} mm/s, so a 10-90 % rise over {span * 1e3:.4g} mm takes "
                         f"at least {bound:.4g} s (t0 + {bound:.4g} s = {case.reference.at + bound:.4g} s)."
                         + paper)
    return notes


def check_output_dir(out: str | Path) -> Path:
    """Check that ``out`` may be (re)written: absent, empty, or a previous ehservo report.

    Raises
    ------
    ValueError
        One line, if ``out`` is a file or a non-empty folder without the
        ``.ehservo-report`` marker (a user's folder is never replaced).
    """
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ValueError(f"--out: {out} exists and is not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise ValueError(f"--out: {out} exists and is not an ehservo report (no {MARKER} marker); "
                         f"choose another --out or remove it")
    return out


def _json_safe(obj: Any) -> Any:
    """Non-finite floats -> None (``null``), recursively, so every JSON file is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def _dump(obj: Any) -> str:
    return json.dumps(_json_safe(obj), indent=2, allow_nan=False) + "\n"


def _write_runs(study: Study, root: Path) -> dict[tuple[str, str], dict[str, str]]:
    files = {}
    for r in study.runs:
        d = root / "runs" / r.case.id / r.label
        d.mkdir(parents=True, exist_ok=True)
        r.result.to_csv(d / "timeseries.csv")
        (d / "metrics.json").write_text(_dump(dict(r.metrics)), encoding="utf-8")
        config = dict(r.result.config)
        config["case"] = r.case.id
        config["label"] = r.label
        config["failed"] = r.failed
        config["fail_time_s"] = r.fail_time
        (d / "run.json").write_text(_dump(config), encoding="utf-8")
        rel = d.relative_to(root).as_posix()
        files[(r.case.id, r.label)] = {"timeseries": f"{rel}/timeseries.csv", "metrics": f"{rel}/metrics.json",
                                       "run": f"{rel}/run.json"}
    return files


def _build(study: Study, root: Path, extra: Mapping[str, Path] | None,
           progress: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Write every file of the report into ``root`` (a fresh folder)."""
    from ehservo import __version__
    from ehservo.study.scenarios import write_tuned
    from ehservo.sim.simulation import versions

    sc = study.scenarios
    (root / "figures").mkdir()
    files = _write_runs(study, root)
    figures: dict[str, str] = {}
    for i, case in enumerate(sc.cases):
        runs = [study.run(case.id, label) for label in case.controllers]
        figures[case.id] = plot_case(case, [r for r in runs if r is not None],
                                     root / "figures" / f"{case.id}.png").relative_to(root).as_posix()
        if progress is not None:
            progress(i + 1, len(sc.cases), f"figure {case.id}")
    overviews: dict[str, str] = {}
    for stud in ("simulation", "bench"):
        cases = [c for c in sc.cases if c.study == stud]
        if cases:
            figs = sorted({c.figure.split("(")[0].strip() for c in cases if c.figure})
            plants = ", ".join(sorted({c.plant.name for c in cases}))
            title = f"{', '.join(figs) + ': ' if figs else ''}{stud} study, plant {plants}"
            overviews[stud] = plot_overview(cases, study, root / "figures" / f"overview-{stud}.png",
                                            title).relative_to(root).as_posix()
    claims = check_claims(study)
    tables = paper_tables(study)
    effort = effort_table(study)
    allm = metrics_table(study)
    gains = gains_table(study)
    notes = _notes(study)

    (root / "scenarios.toml").write_text(sc.text or "", encoding="utf-8")
    used = {r.controller.name: TunedEntry(r.controller.name, r.controller.gains(),
                                          study.tuned[r.controller.name].tuning
                                          if r.controller.name in study.tuned else {},
                                          study.tuned_source)
            for r in study.runs}
    write_tuned(used, root / "tuned.toml", header=(
        f"Gains used by this report (before per-case overrides), from: {study.tuned_source}.\n"
        "The [KIND.tuning] tables record the `ehservo tune` run that produced them."))
    for rel, src in (extra or {}).items():
        dest = root / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        if Path(src).is_dir():
            shutil.copytree(src, dest)
        else:
            shutil.copy2(src, dest)

    created = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    doc = _Doc(root)
    doc.heading(1, sc.title)
    if sc.description:
        doc.para(sc.description)
    doc.para(f"Generated by ehservo {__version__} on {created} from {sc.source}; gains: "
             f"{study.tuned_source}. {len(study.runs)} runs simulated in {study.elapsed_s:.1f} s (including the "
             f"one-time compilation of the simulation loop, if any).")
    doc.code(study.command)
    doc.table(_claims_table(claims), 2)
    doc.heading(2, "Tables in the paper's layout: the paper's values beside ours", "tables")
    for t in tables:
        doc.table(t)
    doc.heading(2, "Claims in detail", "claims")
    for c in claims:
        doc.heading(3, c.statement, f"claim-{c.id}")
        doc.para(f"Paper: {c.source}. Checked: {c.method}. Our runs: {c.ours.verdict} ({c.ours.score}); "
                 f"the paper's own numbers: {c.paper.verdict} ({c.paper.score}).")
        doc.bullets([f"ours: {'holds' if x.holds else 'fails'}: {x.text}" for x in c.ours.comparisons]
                    + [f"paper: {'holds' if x.holds else 'fails'}: {x.text}" for x in c.paper.comparisons])
    doc.heading(2, "Control effort and chattering", "effort")
    doc.table(effort)
    doc.heading(2, "Setup", "setup")
    doc.table(gains)
    doc.table(allm)
    doc.heading(2, "Figures", "figures")
    for stud, rel in overviews.items():
        doc.image(rel, f"Responses of the {stud} cases")
    for case in sc.cases:
        doc.image(figures[case.id], f"{case.figure + ': ' if case.figure else ''}{case.title} "
                                    f"({case.plant.name}, {case.duration:g} s at {case.ts * 1e3:g} ms)")
    doc.heading(2, "Notes", "notes")
    doc.bullets(notes + [
        "Step metrics follow spec section 7: 10-90 % rise time, peak time and settling time "
        "(band Delta of the step) measured from the step instant t0; the 'abs' rows add t0 back, "
        "as the paper's section 5 and Table 4 print absolute times. Table 4's row 'Amplitude "
        "attenuation (%)' holds the steady-state value in mm and its row 'Phase lag' the rise "
        "time; they are shown under those names.",
        "Sine metrics: least-squares fit of a sin + b cos + c over whole periods after the first "
        "period; attenuation = (A_out - A)/A * 100 (negative: smaller output), phase lag positive "
        "when the output lags.",
        "Every run's time series (SI units), metrics and configuration are under runs/<case>/<controller>/.",
    ])
    doc.heading(2, "Files", "files")
    doc.bullets([f"{cid}/{label}: {v['timeseries']}, {v['metrics']}, {v['run']}" for (cid, label), v in files.items()])

    (root / "report.md").write_text(doc.render_md(), encoding="utf-8")
    (root / "report.html").write_text(doc.render_html(sc.title), encoding="utf-8")
    report = {
        "title": sc.title,
        "created": created,
        "ehservo": __version__,
        "versions": versions(),
        "command": study.command,
        "scenarios": sc.source,
        "tuned": study.tuned_source,
        "elapsed_s": study.elapsed_s,
        "cases": [
            {"id": c.id, "title": c.title, "label": c.label, "figure": c.figure, "study": c.study,
             "plant": c.plant.name, "reference": c.reference.to_dict(), "reference_text": c.reference_text,
             "duration_s": c.duration, "ts_s": c.ts, "band": c.band, "figure_file": figures[c.id],
             "runs": {r.label: {"kind": r.controller.name, "gains": r.controller.gains(),
                                "gains_source": r.gains_source, "failed": r.failed,
                                "fail_time_s": r.fail_time, "metrics": dict(r.metrics),
                                "paper": dict(c.paper.get(r.label, {})), "files": files[(c.id, r.label)]}
                      for r in study.runs if r.case.id == c.id}}
            for c in sc.cases],
        "tables": [t.to_dict() for t in (*tables, effort, allm, gains)],
        "claims": [c.to_dict() for c in claims],
        "notes": notes,
    }
    (root / "report.json").write_text(_dump(report), encoding="utf-8")
    (root / MARKER).write_text(json.dumps({"generator": "ehservo reproduce", "ehservo": __version__,
                                           "created": created}) + "\n", encoding="utf-8")
    return report


def write_report(study: Study, out: str | Path, *, extra: Mapping[str, Path] | None = None,
                 progress: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Write the report folder atomically; return the ``report.json`` content.

    The report is built in a temporary folder next to ``out`` and moved into
    place only when complete. A previous report in ``out`` (a folder holding
    the ``.ehservo-report`` marker) is replaced; an empty folder is used; any
    other existing path is refused (``ValueError``) and left untouched. On any
    error the temporary folder is removed and ``out`` is unchanged.

    Parameters
    ----------
    study : Study
    out : str or Path
    extra : Mapping, optional
        Relative path in the report -> file or folder to copy there (tuning outputs).
    progress : callable, optional
        ``progress(done, total, what)`` after each case figure.
    """
    out = check_output_dir(Path(out).absolute())
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes it private; a report folder is an ordinary folder
    try:
        report = _build(study, tmp, extra, progress)
        check_output_dir(out)  # still safe to replace (nothing appeared meanwhile)?
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.rmdir(old)
            os.replace(out, old)
        try:
            os.replace(tmp, out)
        except BaseException:
            if old is not None:  # put the previous report back
                os.replace(old, out)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report


def reproduce(scenarios: ScenarioSet, out: str | Path, *, tuned: Mapping[str, TunedEntry] | None = None,
              tuned_source: str = "", progress: Callable[[int, int, str], None] | None = None,
              command: str = "ehservo reproduce", extra: Mapping[str, Path] | None = None
              ) -> tuple[Study, dict[str, Any]]:
    """Run a scenario set and write its report into ``out`` (see :func:`write_report`).

    The output folder is checked before anything is simulated, so a refused
    ``out`` costs nothing. Returns the study and the ``report.json`` content.

    Examples
    --------
    >>> from ehservo.study.scenarios import load_scenarios
    >>> s = load_scenarios().select(["fig8b"])   # doctest: +SKIP
    >>> study, rep = reproduce(s, "/tmp/report")  # doctest: +SKIP
    """
    check_output_dir(out)
    n_runs = sum(len(c.controllers) for c in scenarios.cases)
    total = n_runs + len(scenarios.cases)  # one step per run, then one per case figure
    sim = None if progress is None else (lambda done, _n, what: progress(done, total, what))
    fig = None if progress is None else (lambda done, _n, what: progress(n_runs + done, total, what))
    study = run_study(scenarios, tuned, tuned_source=tuned_source, progress=sim, command=command)
    return study, write_report(study, out, extra=extra, progress=fig)
