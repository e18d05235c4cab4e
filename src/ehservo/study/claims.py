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
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence

from ehservo.study.run import Study, our_metrics, paper_metrics, short_name as _short
from ehservo.analysis.vocabulary import METRICS, complete_metrics
from ehservo.study.scenarios import Case, ClaimSettings
from ehservo.study.claim_rules import by_construction, forced_metric, forced_switching

__all__ = ["Comparison", "Verdict", "Claim", "ClaimContext", "ClaimSpec", "CLAIMS", "check_claims",
           "merge_seeds", "seed_spread", "by_construction", "robust_claims"]

from ehservo.study.verdicts import Claim, Comparison, Verdict, _fmt, _less, _verdict  # noqa: F401  (re-exported)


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
    #: the controller of a (case, label) run; ``None`` for the paper's numbers (no by-construction rules)
    controller: Callable[[Case, str], Any] | None = None
    #: the comparisons left out by the by-construction rules (filled while a claim is checked)
    excluded: list = field(default_factory=list)

    def forced(self, case: Case, label: str, key: str) -> bool:
        """Whether ``key`` of this run cannot go either way (:func:`claim_rules.forced_metric`); records why."""
        if self.controller is None:
            return False
        why = forced_metric(case, key, self.controller(case, label))
        if why is not None:
            m = METRICS.get(key)
            self.excluded.append(f"{_short(case)}, {label}, {(m.label if m else key).split(' (')[0]}: {why}")
        return why is not None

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
            if ctx.forced(lo, label, key) | ctx.forced(hi, label, key):
                continue
            first, second = (lo, hi) if increasing else (hi, lo)
            va, vb = (a, b) if increasing else (b, a)
            holds, note = _less(va, vb, key)
            out.append(Comparison(
                f"{lo.study}, {label}: {_fmt(va, key)} ({_short(first)}) -> {_fmt(vb, key)} "
                f"({_short(second)}){note}", holds,
                {"cases": [first.id, second.id], "label": label, "key": key, "values": [va, vb]}))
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


def _unchanged(ctx: ClaimContext, get: _Getter, vary: str, keys: Sequence[str]) -> list[Comparison]:
    """Each of ``keys`` stays within its tolerance along step pairs that differ only in ``vary``.

    Pairs identical by construction (:func:`by_construction`, when ``vary`` is the
    step time) are not comparisons: they could not fail.
    """
    out = []
    for lo, hi in _pairs(_steps(ctx.cases), vary):
        if vary == "at" and by_construction(lo) and by_construction(hi):
            if ctx.controller is not None:
                ctx.excluded.append(f"{_short(lo)} vs {_short(hi)}: a noise-free run of a linear time-invariant "
                                    "plant shifted in time is the same run")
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
        why = None
        if ctx.controller is not None:
            ctrl = ctx.controller(c, smc)
            why = forced_switching(ctrl, thr, c.plant.params.b)
        if why is None:
            out.append(Comparison(f"{_short(c)}: {smc} steady |du| per sample {sw_s:.3g} V >= {thr:.3g} V "
                                  f"(chattering index {ci_s:.3g})", sw_s >= thr,
                                  {"case": c.id, "step_v": sw_s, "index": ci_s}))
        else:
            ctx.excluded.append(f"{_short(c)}, {smc} switching and the control-TV ratio: {why}")
        out.append(Comparison(f"{_short(c)}: {dsvsc} steady |du| per sample {sw_d:.3g} V < {thr:.3g} V "
                              f"(chattering index {ci_d:.3g})", sw_d < thr,
                              {"case": c.id, "step_v": sw_d, "index": ci_d}))
        if why is not None:
            continue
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
        vals = [(c, v) for c, v in vals if v is not None and not ctx.forced(c, label, "phase_lag_deg")]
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
                    if vs is None or vb is None or ctx.forced(s, label, k):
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
            if a is None or b is None or ctx.forced(c, dsvsc, k) | ctx.forced(c, smc, k):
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
    refutation: str = ""

    def check(self, ctx: ClaimContext, ours: _Getter | Sequence[_Getter], paper: _Getter,
              paper_ctx: ClaimContext | None = None) -> Claim:
        """The claim's verdicts on both data sources.

        ``ours`` may be one getter per noise seed: a comparison then holds only if
        it holds for every seed (:func:`merge_seeds`).
        """
        words = {"smc": ctx.smc, "dsvsc": ctx.dsvsc, "SMC": ctx.smc.upper(), "DSVSC": ctx.dsvsc.upper(),
                 "cfg": ctx.cfg}
        getters = [ours] if callable(ours) else list(ours)
        excluded: list[str] = []
        per_seed = []
        for g in getters:
            c = replace(ctx, excluded=[])
            per_seed.append(self.compare(c, g))
            excluded += c.excluded
        mine = merge_seeds(per_seed)
        theirs = replace(paper_ctx or ctx, excluded=[], controller=None)
        return Claim(self.id, self.statement.format(**words), self.source, self.method.format(**words),
                     _verdict(mine, excluded), _verdict(self.compare(theirs, paper)),
                     self.refutation.format(**words))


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
              "sections 5, 6.2 and 7", "overshoot % of every step case, compared per case", overshoot,
              "a step case where {dsvsc} overshoots at least as much as {smc}"),
    ClaimSpec("chattering", "On the bench {SMC} chatters and {DSVSC} does not.", "sections 6.2 and 7",
              "per bench case and noise seed: the mean change of the command per sample over the last "
              "20 % of the run of {smc} at least the bench's matched-disturbance bound (docs/smc.md: the "
              "smallest switching that rejects its friction) and of {dsvsc} below it, and the control "
              "total variation of {smc} at least {cfg.chatter_ratio:g} times that of {dsvsc}; the "
              "chattering index (share of the power of u above 50 Hz) is shown", chattering,
              "a bench case where {dsvsc}'s steady command changes per sample by at least the bound, or (where not forced by a sign law) {smc}'s by less, or the TV ratio below {cfg.chatter_ratio:g}"),
    ClaimSpec("smooth", "{DSVSC} gives a smoother response curve after reaching steady state (bench).",
              "section 6.2", "total variation of the position over the last 20 % of each bench step run",
              smooth,
              "a bench step where the position of {dsvsc} varies at least as much as that of {smc} over the last 20 %"),
    ClaimSpec("sine_amplitude", "The sine amplitude error grows with the sine amplitude.",
              "sections 5 and 6.2", "amplitude error |attenuation| % of sine cases that differ only in "
              "amplitude (same study, same frequency), smaller amplitude -> larger", sine_amplitude,
              "a pair of sines differing only in amplitude where the larger one has an amplitude error no larger than the smaller one's"),
    ClaimSpec("sine_frequency", "The sine amplitude error grows as the sine frequency decreases.",
              "sections 5 and 6.2", "amplitude error |attenuation| % of sine cases that differ only in "
              "frequency, higher frequency -> lower", sine_frequency,
              "a pair of sines differing only in frequency where the lower frequency has an amplitude error no larger"),
    ClaimSpec("phase_unchanged_sim", "In simulation the phase lag remains basically unchanged across the "
              "sines.", "section 5", "spread (max - min) of the phase lag over the simulation sine cases, "
              "per controller, at most {cfg.phase_unchanged_deg:g} deg", phase_unchanged,
              "a spread of the simulation sines' phase lag above the tolerance, for either controller"),
    ClaimSpec("phase_grows_bench", "On the bench the phase lag grows when the sine amplitude or frequency "
              "grows.", "section 6.2", "phase lag of bench sine cases that differ only in amplitude, or "
              "only in frequency", phase_grows_bench,
              "a bench pair where the larger amplitude or the higher frequency has a phase lag no larger"),
    ClaimSpec("step_amplitude", "The step steady-state error and the overshoot grow with the step's final "
              "value.", "sections 5 and 6.2", "|steady-state error| and overshoot % of step cases that "
              "differ only in the final value (same study, same step time)", step_amplitude,
              "a step pair where the larger final value has a |steady-state error| or an overshoot no larger"),
    ClaimSpec("step_time", "The step time does not affect the step metrics.", "section 5 (Fig. 8 b vs f)",
              "rise time, overshoot, settling time (from t0) and |steady-state error| of step cases that "
              "differ only in the step time", step_time,
              "a step pair differing only in t0 whose rise, overshoot, settling or |sse| differ by more than the tolerance"),
    ClaimSpec("step_times_unchanged", "Rise time and settling time remain basically unchanged as the "
              "step's final value grows.", "sections 5 and 6.2", "rise time and settling time (from t0) "
              "of step cases that differ only in the final value", step_times_unchanged,
              "a step pair differing only in the final value whose rise or settling time differ by more than the tolerance"),
    ClaimSpec("sim_vs_bench", "The control errors of the experiment (bench) are greater than those of "
              "the simulation.", "section 6.2", "each bench case against every simulation case with the "
              "same reference (for steps: the same final value, any step time): amplitude error % "
              "(sine) or |steady-state error| (step), and RMS error", sim_vs_bench,
              "a bench case whose error is no larger than that of a simulation case with the same reference"),
    ClaimSpec("tracking", "{DSVSC} tracks better than {SMC}.", "sections 5, 6.2 and 7",
              "IAE of every case, and the amplitude error (sine) or |steady-state error| (step), "
              "{dsvsc} smaller than {smc}", tracking,
              "a case where the IAE, amplitude error or |steady-state error| of {dsvsc} is at least that of {smc}"),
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
        In the order of ``claims`` (default :data:`CLAIMS`: the paper's sections 5 and 6). The
        robust-tuning cases' results are not claims of the paper: :func:`robust_claims`, reported in
        their own section. Comparisons whose outcome is fixed by how the run is built are left out
        (for support and refutation alike) and listed in each verdict's ``excluded``
        (:mod:`ehservo.study.claim_rules`).
    """
    sc = study.scenarios
    thr = switching_threshold(sc.cases)
    paper_ctx = ClaimContext(tuple(sc.cases), sc.claims.smc, sc.claims.dsvsc, sc.claims, switching_v=thr)

    def controller(case: Case, label: str):
        run = study.run(case.id, label)
        return None if run is None else run.controller

    ctx = ClaimContext(tuple(sc.cases), sc.claims.smc, sc.claims.dsvsc, sc.claims,
                       spread=lambda case, label, key: seed_spread(study, case, label, key), switching_v=thr,
                       controller=controller)
    n_seeds = max((len(c.seeds) for c in sc.cases), default=1)

    def ours(seed: int) -> _Getter:
        return lambda case, label: our_metrics(study, case, label, seed=seed)

    repeated = _repeated_paper_cases(sc.cases)

    def paper(case: Case, label: str) -> Mapping[str, float | None]:
        return {} if case.id in repeated else paper_metrics(case, label)

    return [spec.check(ctx, [ours(i) for i in range(n_seeds)], paper, paper_ctx) for spec in claims]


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


# the robust-tuning cases' results (not claims of the paper) live in ehservo.study.robust_claims
from ehservo.study.robust_claims import IAE_RESOLUTION, robust_claims  # noqa: E402  (re-exported)
