"""The paper's claims, checked on our runs and on the paper's own numbers.

Every claim is a small function ``compare(ctx, get) -> [Comparison]`` plus
its wording (:class:`ClaimSpec`); :data:`CLAIMS` lists them in the order of
the paper's sections 5 and 6, and :func:`check_claims` runs each on two data
sources (``get`` = our metrics, or the paper's published values) and returns
structured verdicts with the numbers behind them; nothing in the report's
verdicts is typed by hand. A new claim is one function and one
:class:`ClaimSpec` entry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from ehservo.study.run import Study, our_metrics, paper_metrics, short_name as _short
from ehservo.analysis.vocabulary import METRICS, complete_metrics
from ehservo.study.scenarios import Case, ClaimSettings

__all__ = ["Comparison", "Verdict", "Claim", "ClaimContext", "ClaimSpec", "CLAIMS", "check_claims",
           "merge_seeds", "seed_spread", "by_construction", "robust_claims"]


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
            if a.study != b.study or a.kind != b.kind or a.u_limit != b.u_limit \
                    or a.plant.name != b.plant.name:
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


@dataclass(frozen=True)
class ClaimContext:
    """What every claim looks at: the cases, the roles of the paper's controllers, the tolerances.

    ``spread(case, label, key)`` is our seed-to-seed spread (max - min over the
    case's noise seeds) of a metric; 0 for the paper's numbers and for cases run
    with one seed.
    """

    cases: tuple[Case, ...]
    smc: str
    dsvsc: str
    cfg: ClaimSettings
    spread: Callable[[Case, str, str], float] = lambda case, label, key: 0.0
    switching_v: float | None = None

    @property
    def labels(self) -> tuple[str, str]:
        """The two compared labels, the paper's DSVSC first."""
        return (self.dsvsc, self.smc)

    def both(self, case: Case) -> bool:
        """The case runs both the SMC and the DSVSC."""
        return {self.smc, self.dsvsc} <= set(case.controllers)


# --------------------------------------------------------------------------- shared comparisons
def _grows(ctx: ClaimContext, get: _Getter, vary: str, increasing: bool, key: str,
           study_filter: str | None) -> list[Comparison]:
    """``key`` grows (or falls) along pairs of cases that differ only in ``vary``."""
    out = []
    pool = _sines(ctx.cases) if key in ("amplitude_error_pct", "phase_lag_deg") else _steps(ctx.cases)
    for lo, hi in _pairs(pool, vary):
        if study_filter and lo.study != study_filter:
            continue
        for label in ctx.labels:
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


def _tolerance(ctx: ClaimContext, key: str, a: float, b: float, spread: float) -> tuple[float, str]:
    """The tolerance of "unchanged" for ``key`` and its text.

    The stated tolerance (the paper's printed precision, ``[claims]`` of the
    scenario file) or twice our seed-to-seed spread, whichever is larger; the
    text names both.
    """
    cfg = ctx.cfg
    if key.endswith("_s"):
        base, unit, scale = cfg.time_unchanged_s, "ms", 1e3
    elif key.endswith("_pct"):
        base, unit, scale = max(cfg.relative_unchanged * max(abs(a), abs(b)), 0.05), "%", 1.0
    else:
        base, unit, scale = max(cfg.relative_unchanged * max(abs(a), abs(b)), 1e-5), "mm", 1e3
    tol = max(base, 2.0 * spread)
    return tol, f"{tol * scale:.3g} {unit} (stated {base * scale:.3g}, seed spread {spread * scale:.3g})"


def by_construction(case: Case) -> bool:
    """A noise-free run of a linear time-invariant plant: shifting its step in time cannot change it."""
    daq = case.daq
    noise = 0.0 if daq is None else float(getattr(daq, "noise_rms", 0.0))
    return case.plant.name in ("linear3", "linear5") and noise == 0.0


def _unchanged(ctx: ClaimContext, get: _Getter, vary: str, keys: Sequence[str]) -> list[Comparison]:
    """Each of ``keys`` stays within its tolerance along step pairs that differ only in ``vary``.

    Pairs identical by construction (:func:`by_construction`, when ``vary`` is the
    step time) are not comparisons: they could not fail.
    """
    out = []
    for lo, hi in _pairs(_steps(ctx.cases), vary):
        if vary == "at" and by_construction(lo) and by_construction(hi):
            continue
        for label in ctx.labels:
            if label not in lo.controllers or label not in hi.controllers:
                continue
            for key in keys:
                a, b = get(lo, label).get(key), get(hi, label).get(key)
                if a is None or b is None:
                    continue
                spread = max(ctx.spread(lo, label, key), ctx.spread(hi, label, key))
                tol, tol_text = _tolerance(ctx, key, a, b, spread)
                m = METRICS.get(key)
                name = (m.label if m else key).split(" (")[0]
                out.append(Comparison(
                    f"{lo.study}, {label}, {name}: {_fmt(a, key)} ({_short(lo)}) vs {_fmt(b, key)} "
                    f"({_short(hi)}), |diff| <= {tol_text}", abs(b - a) <= tol,
                    {"cases": [lo.id, hi.id], "label": label, "key": key, "values": [a, b]}))
    return out


# --------------------------------------------------------------------------- the claims
def overshoot(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """DSVSC overshoot below SMC overshoot, per step case."""
    smc, dsvsc = ctx.smc, ctx.dsvsc
    out = []
    for c in _steps(ctx.cases):
        if not ctx.both(c):
            continue
        a, b = get(c, dsvsc).get("overshoot_pct"), get(c, smc).get("overshoot_pct")
        if a is None or b is None:
            continue
        holds, note = _less(a, b, "overshoot_pct")
        out.append(Comparison(f"{_short(c)} ({c.study}): {dsvsc} {a:.4g} % vs {smc} {b:.4g} %{note}",
                              holds, {"case": c.id, dsvsc: a, smc: b}))
    return out


def _steady_step_v(case: Case, m: Mapping[str, float | None]) -> float | None:
    """Mean |u[k+1] - u[k]| over the last 20 % of a run [V] (the steady window of the metrics)."""
    tv = m.get("steady_total_variation_v")
    if tv is None:
        return None
    n = int(round(case.duration / case.ts)) + 1
    return tv / max(n - int(0.8 * n) - 1, 1)


def chattering(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Per bench case: the SMC's command switches, the DSVSC's does not, and the TV ratio.

    "Switches": the mean change of the command per sample over the steady window
    (last 20 % of the run) is at least ``ctx.switching_v``, the matched-disturbance
    bound of the bench (``docs/smc.md``): the smallest switching amplitude that
    rejects the bench's friction. The chattering index (share of the power of u
    above 50 Hz over the whole run) is shown beside it.
    """
    smc, dsvsc, cfg, thr = ctx.smc, ctx.dsvsc, ctx.cfg, ctx.switching_v
    out = []
    for c in ctx.cases:
        if c.study != "bench" or not ctx.both(c) or thr is None:
            continue
        a, b = get(c, smc), get(c, dsvsc)
        sw_s, sw_d = _steady_step_v(c, a), _steady_step_v(c, b)
        ci_s, ci_d = a.get("chattering_index"), b.get("chattering_index")
        tv_s, tv_d = a.get("control_total_variation_v"), b.get("control_total_variation_v")
        if None in (sw_s, sw_d, tv_s, tv_d, ci_s, ci_d):
            continue
        out.append(Comparison(f"{_short(c)}: {smc} steady |du| per sample {sw_s:.3g} V >= {thr:.3g} V "
                              f"(chattering index {ci_s:.3g})", sw_s >= thr,
                              {"case": c.id, "step_v": sw_s, "index": ci_s}))
        out.append(Comparison(f"{_short(c)}: {dsvsc} steady |du| per sample {sw_d:.3g} V < {thr:.3g} V "
                              f"(chattering index {ci_d:.3g})", sw_d < thr,
                              {"case": c.id, "step_v": sw_d, "index": ci_d}))
        ratio = tv_s / tv_d if tv_d > 0 else math.inf
        out.append(Comparison(
            f"{_short(c)}: control total variation {smc} {tv_s:.4g} V vs {dsvsc} {tv_d:.4g} V "
            f"(ratio {ratio:.3g} >= {cfg.chatter_ratio:g})",
            ratio >= cfg.chatter_ratio, {"case": c.id, smc: tv_s, dsvsc: tv_d}))
    return out


def switching_threshold(cases: Sequence[Case]) -> float | None:
    """The matched-disturbance bound [V] over the bench cases (``None`` without one)."""
    from ehservo.optimize.tuning.constraints import bench_disturbance

    bench = [c for c in cases if c.study == "bench"]
    bounds = [d.total_v for c in bench if (d := bench_disturbance(c.plant, bench)) is not None]
    return max(bounds) if bounds else None


def smooth(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Bench steps: DSVSC output varies less than SMC output over the last 20 %."""
    smc, dsvsc = ctx.smc, ctx.dsvsc
    out = []
    for c in _steps(ctx.cases):
        if c.study != "bench" or not ctx.both(c):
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


def sine_amplitude(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Sine amplitude error grows with the amplitude."""
    return _grows(ctx, get, "amplitude", True, "amplitude_error_pct", None)


def sine_frequency(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Sine amplitude error grows as the frequency falls."""
    return _grows(ctx, get, "omega", False, "amplitude_error_pct", None)


def phase_unchanged(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Spread of the simulation sines' phase lag, per controller, within the tolerance."""
    out = []
    sims = [c for c in _sines(ctx.cases) if c.study == "simulation"]
    limit = ctx.cfg.phase_unchanged_deg
    for label in ctx.labels:
        vals = [(c, get(c, label).get("phase_lag_deg")) for c in sims if label in c.controllers]
        vals = [(c, v) for c, v in vals if v is not None]
        if len(vals) < 2:
            continue
        spread = max(v for _, v in vals) - min(v for _, v in vals)
        noise = max(ctx.spread(c, label, "phase_lag_deg") for c, _ in vals)
        tol = max(limit, 2.0 * noise)
        listing = ", ".join(f"{_short(c)} {v:.3g} deg" for c, v in vals)
        out.append(Comparison(f"{label}: spread {spread:.3g} deg <= {tol:.3g} deg (stated {limit:g} deg, "
                              f"seed spread {noise:.3g} deg; {listing})",
                              spread <= tol, {"label": label, "spread_deg": spread, "tolerance_deg": tol}))
    return out


def phase_grows_bench(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Bench sines: phase lag grows with amplitude, and with frequency."""
    return (_grows(ctx, get, "amplitude", True, "phase_lag_deg", "bench")
            + _grows(ctx, get, "omega", True, "phase_lag_deg", "bench"))


def step_amplitude(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Steps: |steady-state error| and overshoot grow with the final value."""
    return (_grows(ctx, get, "final", True, "steady_state_abs_error_m", None)
            + _grows(ctx, get, "final", True, "overshoot_pct", None))


def step_time(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Steps differing only in the step time: metrics from t0 unchanged."""
    return _unchanged(ctx, get, "at", ("rise_time_s", "overshoot_pct", "settling_time_s",
                                       "steady_state_abs_error_m"))


def step_times_unchanged(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Steps differing only in the final value: rise and settling time unchanged."""
    return _unchanged(ctx, get, "final", ("rise_time_s", "settling_time_s"))


def _same_reference(s: Case, b: Case) -> tuple[bool, float]:
    """A simulation case ``s`` matches bench case ``b`` (and the distance of their step times)."""
    rs, rb = s.reference, b.reference
    if s.kind != b.kind:
        return False, 0.0
    if b.kind == "sine":
        return _close(rs.amplitude, rb.amplitude) and _close(rs.omega, rb.omega), 0.0
    return _close(rs.final_value, rb.final_value) and _close(rs.initial, rb.initial), abs(rs.at - rb.at)


def sim_vs_bench(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Each bench case against the simulation cases of the same reference: simulation errors smaller."""
    out = []
    sims = [c for c in ctx.cases if c.study == "simulation"]
    for b in (c for c in ctx.cases if c.study == "bench"):
        match = []
        for s in sims:
            same, dist = _same_reference(s, b)
            if same:
                match.append((dist, s))
        key = "amplitude_error_pct" if b.kind == "sine" else "steady_state_abs_error_m"
        for _, s in sorted(match, key=lambda m: m[0]):
            for label in ctx.labels:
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


def tracking(ctx: ClaimContext, get: _Getter) -> list[Comparison]:
    """Every case: DSVSC IAE and amplitude / steady-state error below SMC's."""
    smc, dsvsc = ctx.smc, ctx.dsvsc
    out = []
    for c in ctx.cases:
        if not ctx.both(c):
            continue
        for k in ("iae", "amplitude_error_pct" if c.kind == "sine" else "steady_state_abs_error_m"):
            a, b = get(c, dsvsc).get(k), get(c, smc).get(k)
            if a is None or b is None:
                continue
            name = "IAE" if k == "iae" else ("amplitude error" if c.kind == "sine" else "|steady-state error|")
            holds, note = _less(a, b, k)
            out.append(Comparison(f"{_short(c)} ({c.study}), {name}: {dsvsc} {_fmt(a, k)} vs {smc} "
                                  f"{_fmt(b, k)}{note}", holds, {"case": c.id, "key": k, dsvsc: a, smc: b}))
    return out


# --------------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class ClaimSpec:
    """A claim of the paper: its wording and the function that checks it.

    ``statement`` and ``method`` are :meth:`str.format` templates with the fields
    ``smc``, ``dsvsc`` (the labels), ``SMC``, ``DSVSC`` (upper case) and ``cfg``
    (:class:`~ehservo.study.scenarios.ClaimSettings`).
    """

    id: str
    statement: str
    source: str
    method: str
    compare: Callable[[ClaimContext, _Getter], list[Comparison]]

    def check(self, ctx: ClaimContext, ours: _Getter | Sequence[_Getter], paper: _Getter,
              paper_ctx: ClaimContext | None = None) -> Claim:
        """The claim's verdicts on both data sources.

        ``ours`` may be one getter per noise seed: a comparison then holds only if
        it holds for every seed (:func:`merge_seeds`).
        """
        words = {"smc": ctx.smc, "dsvsc": ctx.dsvsc, "SMC": ctx.smc.upper(), "DSVSC": ctx.dsvsc.upper(),
                 "cfg": ctx.cfg}
        getters = [ours] if callable(ours) else list(ours)
        mine = merge_seeds([self.compare(ctx, g) for g in getters])
        return Claim(self.id, self.statement.format(**words), self.source, self.method.format(**words),
                     _verdict(mine), _verdict(self.compare(paper_ctx or ctx, paper)))


def merge_seeds(per_seed: Sequence[list[Comparison]]) -> list[Comparison]:
    """One comparison per comparison of the first seed, holding only if it holds for every seed.

    Comparisons whose numbers do not change with the seed (noise-free cases) are
    kept as they are; the others say for how many seeds they hold. If the seeds
    give different sets of comparisons, the first seed's are used.
    """
    first = list(per_seed[0]) if per_seed else []
    if len(per_seed) < 2 or any(len(c) != len(first) for c in per_seed):
        return first
    out = []
    for i, c0 in enumerate(first):
        row = [comps[i] for comps in per_seed]
        if all(c.text == c0.text for c in row):
            out.append(c0)
            continue
        k = sum(c.holds for c in row)
        out.append(Comparison(f"{c0.text} [holds for {k}/{len(row)} noise seeds]", k == len(row),
                              {**c0.values, "seeds_holding": k, "seeds": len(row)}))
    return out


#: the claims of the paper's sections 5-7, in the order of the report
CLAIMS: tuple[ClaimSpec, ...] = (
    ClaimSpec("overshoot", "{DSVSC} has a smaller overshoot than {SMC} (simulation and bench).",
              "sections 5, 6.2 and 7", "overshoot % of every step case, compared per case", overshoot),
    ClaimSpec("chattering", "On the bench {SMC} chatters and {DSVSC} does not.", "sections 6.2 and 7",
              "per bench case and noise seed: the mean change of the command per sample over the last "
              "20 % of the run of {smc} at least the bench's matched-disturbance bound (docs/smc.md: the "
              "smallest switching that rejects its friction) and of {dsvsc} below it, and the control "
              "total variation of {smc} at least {cfg.chatter_ratio:g} times that of {dsvsc}; the "
              "chattering index (share of the power of u above 50 Hz) is shown", chattering),
    ClaimSpec("smooth", "{DSVSC} gives a smoother response curve after reaching steady state (bench).",
              "section 6.2", "total variation of the position over the last 20 % of each bench step run",
              smooth),
    ClaimSpec("sine_amplitude", "The sine amplitude error grows with the sine amplitude.",
              "sections 5 and 6.2", "amplitude error |attenuation| % of sine cases that differ only in "
              "amplitude (same study, same frequency), smaller amplitude -> larger", sine_amplitude),
    ClaimSpec("sine_frequency", "The sine amplitude error grows as the sine frequency decreases.",
              "sections 5 and 6.2", "amplitude error |attenuation| % of sine cases that differ only in "
              "frequency, higher frequency -> lower", sine_frequency),
    ClaimSpec("phase_unchanged_sim", "In simulation the phase lag remains basically unchanged across the "
              "sines.", "section 5", "spread (max - min) of the phase lag over the simulation sine cases, "
              "per controller, at most {cfg.phase_unchanged_deg:g} deg", phase_unchanged),
    ClaimSpec("phase_grows_bench", "On the bench the phase lag grows when the sine amplitude or frequency "
              "grows.", "section 6.2", "phase lag of bench sine cases that differ only in amplitude, or "
              "only in frequency", phase_grows_bench),
    ClaimSpec("step_amplitude", "The step steady-state error and the overshoot grow with the step's final "
              "value.", "sections 5 and 6.2", "|steady-state error| and overshoot % of step cases that "
              "differ only in the final value (same study, same step time)", step_amplitude),
    ClaimSpec("step_time", "The step time does not affect the step metrics.", "section 5 (Fig. 8 b vs f)",
              "rise time, overshoot, settling time (from t0) and |steady-state error| of step cases that "
              "differ only in the step time", step_time),
    ClaimSpec("step_times_unchanged", "Rise time and settling time remain basically unchanged as the "
              "step's final value grows.", "sections 5 and 6.2", "rise time and settling time (from t0) "
              "of step cases that differ only in the final value", step_times_unchanged),
    ClaimSpec("sim_vs_bench", "The control errors of the experiment (bench) are greater than those of "
              "the simulation.", "section 6.2", "each bench case against every simulation case with the "
              "same reference (for steps: the same final value, any step time): amplitude error % "
              "(sine) or |steady-state error| (step), and RMS error", sim_vs_bench),
    ClaimSpec("tracking", "{DSVSC} tracks better than {SMC}.", "sections 5, 6.2 and 7",
              "IAE of every case, and the amplitude error (sine) or |steady-state error| (step), "
              "{dsvsc} smaller than {smc}", tracking),
)


def check_claims(study: Study, claims: Sequence[ClaimSpec] = CLAIMS) -> list[Claim]:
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
        In the order of ``claims`` (default :data:`CLAIMS`: the paper's sections 5 and 6), then
        the claims of the study's robust-tuning cases (:func:`robust_claims`).
    """
    sc = study.scenarios
    thr = switching_threshold(sc.cases)
    paper_ctx = ClaimContext(tuple(sc.cases), sc.claims.smc, sc.claims.dsvsc, sc.claims, switching_v=thr)
    ctx = ClaimContext(tuple(sc.cases), sc.claims.smc, sc.claims.dsvsc, sc.claims,
                       spread=lambda case, label, key: seed_spread(study, case, label, key), switching_v=thr)
    n_seeds = max((len(c.seeds) for c in sc.cases), default=1)

    def ours(seed: int) -> _Getter:
        return lambda case, label: our_metrics(study, case, label, seed=seed)

    repeated = _repeated_paper_cases(sc.cases)

    def paper(case: Case, label: str) -> Mapping[str, float | None]:
        return {} if case.id in repeated else paper_metrics(case, label)

    checked = [spec.check(ctx, [ours(i) for i in range(n_seeds)], paper, paper_ctx) for spec in claims]
    if study.robust:  # the robust-tuning cases' claims, computed from their runs (ehservo.study.robust_case)
        checked += robust_claims(study.robust)
    return checked


def _repeated_paper_cases(cases: Sequence[Case]) -> set[str]:
    """Cases that repeat an earlier case's published numbers for the same figure (another reading).

    Fig. 8(b) with the actuator limit shows the paper's Fig. 8(b) numbers beside a second
    reading; the paper's numbers are counted once, on the first case.
    """
    seen: list[tuple[str, str, Any]] = []
    out = set()
    for c in cases:
        if not c.paper:
            continue
        key = (c.plant.name, c.reference_text, {k: dict(v) for k, v in c.paper.items()})
        if key in seen:
            out.add(c.id)
        else:
            seen.append(key)
    return out


def seed_spread(study: Study, case: Case, label: str, key: str) -> float:
    """max - min of a metric over the case's noise seeds (0 with one seed or no values)."""
    run = study.run(case.id, label)
    if run is None or run.failed:
        return 0.0
    vals = [m.get(key) for m in run.seed_metrics] if run.seed_metrics else []
    if key not in METRICS:  # a derived key
        vals = [complete_metrics(m, case.reference).get(key) for m in run.seed_metrics]
    vals = [v for v in vals if v is not None and math.isfinite(v)]
    return max(vals) - min(vals) if len(vals) > 1 else 0.0


# --------------------------------------------------------------------------- robust-tuning cases
#: below this difference of two IAE statistics [m s] they count as equal (the claims' IAE resolution)
IAE_RESOLUTION = 1e-9


def robust_claims(outcomes: Sequence[Any]) -> list:
    """One claim per compared kind: robust-tuned ``stat`` of the held-out IAE < the nominally tuned one's."""
    out = []
    for oc in outcomes:
        c = oc.case
        for kind in c.controllers:
            nom, rob = oc.get(kind, "nominal"), oc.get(kind, "robust")
            a, b = rob.stat(c.stat), nom.stat(c.stat)
            holds = bool(b - a > IAE_RESOLUTION)
            rel = (a / b - 1.0) * 100.0 if b and math.isfinite(b) and math.isfinite(a) else math.nan
            others = ", ".join(f"{w} {rob.stat(w) * 1e3:.4g} vs {nom.stat(w) * 1e3:.4g}"
                               for w in ("mean", "p95", "max") if w != c.stat)
            trade = ("; lower on the nominal plant too, so this is no trade of nominal for worst-case "
                     "performance" if rob.nominal_iae < nom.nominal_iae - IAE_RESOLUTION else
                     "; paid for on the nominal plant" if holds and rob.nominal_iae > nom.nominal_iae else "")
            text = (f"{c.id}: {c.stat} of the IAE over {len(oc.values)} held-out plants (seed {c.seed}): robust-tuned "
                    f"{a * 1e3:.5g} mm s {'<' if holds else 'not <'} nominally tuned {b * 1e3:.5g} mm s "
                    f"({rel:+.2f} %); {others} mm s; nominal plant {rob.nominal_iae * 1e3:.5g} vs "
                    f"{nom.nominal_iae * 1e3:.5g} mm s{trade}")
            values = {"stat": c.stat, "robust_iae_m_s": a, "nominal_iae_m_s": b, "relative_pct": rel,
                      "held_out": int(len(oc.values)), "seed": c.seed}
            name = kind.upper()
            out.append(Claim(
                id=f"robust_{kind}_{c.id}",
                statement=f"On held-out plants the robust-tuned {name} has a lower {c.stat} tracking error (IAE) "
                          f"than the nominally tuned {name}.",
                source="ehservo (issue 12, robust tuning); not a claim of the paper",
                method=f"{c.stat} of the per-plant IAE ({' + '.join(s.name for s in c.scenarios)}) over "
                       f"{len(oc.values)} plants drawn ({c.design}, seed {c.seed}) from {c.vary}, the controller "
                       f"designed on the nominal model, noise seed {c.noise_seed}; strict, {IAE_RESOLUTION:g} m s "
                       f"resolution",
                ours=_verdict([Comparison(text, holds, values)]), paper=Verdict("not checked", ())))
    return out
