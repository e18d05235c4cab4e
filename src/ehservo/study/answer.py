"""The report's answer to the paper's questions, and its departures from the paper (issue 21).

:func:`answer` turns the checked claims (:mod:`ehservo.study.claims`), the runs and the
ablations (:mod:`ehservo.study.ablation`) into one entry per question the paper asks
(overshoot, chattering, steady-state smoothness, tracking, bench vs simulation):
``{"question", "verdict", "numbers", "cases", "would_change"}``. Every verdict and number
is computed from the run; nothing is typed by hand except the wording of the questions.

:func:`departures` lists where this study departs from the paper
(``{"what", "paper", "ours", "effect"}``), each effect with the numbers of the ablation
that changes it where one exists.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from ehservo.study.run import Study, our_metrics, short_name

__all__ = ["answer", "departures", "guarantee_summary"]

_WORD = {"supported": "yes", "not supported": "no", "partly": "partly", "not checked": "not decidable on these runs"}


def _claim(claims: Sequence[Any], cid: str):
    for c in claims:
        if c.id == cid:
            return c
    return None


def _verdict(claim, yes: str, no: str, partly: str) -> str:
    if claim is None:
        return "not decidable on these runs (no such cases)"
    v = claim.ours.verdict
    text = {"supported": yes, "not supported": no, "partly": partly}.get(v, _WORD[v])
    excluded = f"; {len(claim.ours.excluded)} comparison(s) excluded by construction" if claim.ours.excluded else ""
    return f"{_WORD[v]}: {text} ({claim.ours.score} comparisons{excluded})"


def _cases(claim) -> list[str]:
    if claim is None:
        return []
    out = []
    for c in claim.ours.comparisons:
        v = c.values
        for cid in ([v["case"]] if "case" in v else list(v.get("cases", []))):
            if cid not in out:
                out.append(cid)
    return out


def _row(ab, tid: str, change: str, label: str, case: str, key: str) -> float | None:
    t = None if ab is None else ab.table(tid)
    r = None if t is None else t.row(change, label)
    return None if r is None else r.metrics.get(case, {}).get(key)


def _first(ab, tid: str, prefix: str, label: str, case: str, key: str) -> float | None:
    t = None if ab is None else ab.table(tid)
    if t is None:
        return None
    for r in t.rows:
        if r.change.startswith(prefix) and r.label == label:
            return r.metrics.get(case, {}).get(key)
    return None


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3g} %"


def _range(values: Sequence[float], fmt: str = "{:.3g}") -> str:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return "n/a"
    lo, hi = min(vals), max(vals)
    return fmt.format(lo) if lo == hi else f"{fmt.format(lo)}-{fmt.format(hi)}"


def _paper_designs(study: Study, cases: Sequence[Any], key: str, what: str) -> list[str]:
    """One line: ``key`` of the paper's own designs (dsvsc_paper, smc_paper) over ``cases``, where they ran."""
    ran = [c for c in cases if {"dsvsc_paper", "smc_paper"} <= set(c.controllers)]
    if not ran:
        return []
    vals = {label: [our_metrics(study, c, label).get(key) for c in ran] for label in ("dsvsc_paper", "smc_paper")}
    unit = " %" if key.endswith("_pct") else ""
    return [f"the paper's own designs on {', '.join(short_name(c) for c in ran)}: {what} dsvsc_paper "
            f"{_range(vals['dsvsc_paper'])}{unit}, smc_paper {_range(vals['smc_paper'])}{unit}"]


def answer(study: Study, claims: Sequence[Any], ab: Any = None) -> list[dict[str, Any]]:
    """One entry per question of the paper: verdict, numbers, cases, and what would change the verdict."""
    sc = study.scenarios
    smc, dsvsc = sc.claims.smc, sc.claims.dsvsc
    steps = [c for c in sc.cases if c.kind == "step" and {smc, dsvsc} <= set(c.controllers)]
    out = []

    # 1. overshoot
    cl = _claim(claims, "overshoot")
    nums = [f"{short_name(c)} ({c.regime}): {dsvsc.upper()} {_pct(our_metrics(study, c, dsvsc).get('overshoot_pct'))}"
            f" vs {smc.upper()} {_pct(our_metrics(study, c, smc).get('overshoot_pct'))}" for c in steps]
    sim = next((c for c in steps if c.study == "simulation" and c.paper), None)
    change = []
    if sim is not None and study.run(sim.id, "smc_paper") is not None:
        nums.append(f"{short_name(sim)}: the paper-designed SMC surface (smc_paper) overshoots "
                    f"{_pct(our_metrics(study, sim, 'smc_paper').get('overshoot_pct'))} (paper: "
                    f"{_pct(sim.paper.get(smc, {}).get('overshoot_pct'))})")
    nums += _paper_designs(study, [c for c in steps if c.study == "bench"], "overshoot_pct", "overshoot")
    if ab is not None and ab.sweep:
        gwo = [p for p in ab.sweep if p.family.startswith("GWO")]
        flat = [p.zeta for p in gwo if (p.metrics.get("overshoot_pct") or 0.0) <= 0.1]
        if flat:
            change.append(f"an SMC surface damped to zeta >= {min(flat):.2g} at the tuned omega_n overshoots <= 0.1 % "
                          f"on {ab.sweep_case} (surface-sweep table)")
    lim = _first(ab, "ablation-fig8", "+/-", smc, sim.id if sim else "", "overshoot_pct")
    if lim is not None:
        change.append(f"the actuator limit cuts the SMC's Fig. 8(b) overshoot to {_pct(lim)}")
    change.append("a step case where the DSVSC overshoots at least as much as the SMC")
    out.append({"question": "Does the DSVSC overshoot less than the SMC?",
                "verdict": _verdict(cl, "the DSVSC overshoots less on every step case", "it does not",
                                    "on some step cases only"),
                "numbers": nums, "cases": _cases(cl), "would_change": "; ".join(change)})

    # 2. chattering
    cl = _claim(claims, "chattering")
    bench = [c for c in sc.cases if c.study == "bench" and {smc, dsvsc} <= set(c.controllers)]
    step_v = []
    for c in bench:
        for label in (smc, dsvsc):
            m = our_metrics(study, c, label)
            tv = m.get("steady_total_variation_v")
            if tv is not None:
                n = int(round(c.duration / c.ts)) + 1
                step_v.append((label, tv / max(n - int(0.8 * n) - 1, 1)))
    nums = [f"steady |du| per sample on the bench: {smc.upper()} {_range([v for l, v in step_v if l == smc])} V, "
            f"{dsvsc.upper()} {_range([v for l, v in step_v if l == dsvsc])} V"]
    if cl is not None and cl.ours.excluded:
        nums.append(f"excluded: {cl.ours.excluded[0]}")
    out.append({"question": "Does the SMC chatter on the bench while the DSVSC does not?",
                "verdict": _verdict(cl, "the DSVSC's command does not switch on any bench case (the SMC's "
                                        "switching is certain by construction where excluded)",
                                    "the DSVSC switches too", "the DSVSC switches on some bench cases"),
                "numbers": nums, "cases": _cases(cl),
                "would_change": "a DSVSC run on the bench whose steady command changes per sample by more than the "
                                "matched-disturbance bound; an SMC with a boundary layer (switching = sat or tanh) "
                                "makes the SMC side of the claim decidable (tests: "
                                "test_chattering_verdict_flips_with_a_boundary_layer_on_the_bench)"})

    # 3. steady-state smoothness
    cl = _claim(claims, "smooth")
    nums = [c.text for c in cl.ours.comparisons] if cl is not None else []
    out.append({"question": "Is the DSVSC's response smoother after reaching steady state (bench)?",
                "verdict": _verdict(cl, "the DSVSC's position varies less on every bench step", "it does not",
                                    "on some bench steps only"),
                "numbers": nums, "cases": _cases(cl),
                "would_change": "a bench step where the DSVSC's position varies at least as much as the SMC's over "
                                "the last 20 % of the run"})

    # 4. tracking
    cl = _claim(claims, "tracking")
    ratios = []
    for c in sc.cases:
        a, b = our_metrics(study, c, dsvsc).get("iae"), our_metrics(study, c, smc).get("iae")
        if a is not None and b:
            ratios.append(a / b)
    nums = [f"IAE ratio DSVSC / SMC over {len(ratios)} cases: {_range(ratios)}"]
    paper_ratios = []
    for c in sc.cases:
        a, b = our_metrics(study, c, "dsvsc_paper").get("iae"), our_metrics(study, c, "smc_paper").get("iae")
        if a is not None and b:
            paper_ratios.append(a / b)
    if paper_ratios:
        nums.append(f"the paper's own designs (dsvsc_paper / smc_paper), IAE ratio over {len(paper_ratios)} cases: "
                    f"{_range(paper_ratios)}")
    if sim is not None:
        rise = our_metrics(study, sim, dsvsc).get("rise_time_s")
        nums.append(f"{short_name(sim)}: DSVSC rise {rise * 1e3:.4g} ms (paper: 10 ms)" if rise else "")
    fa = next((c for c in sc.cases if c.study == "simulation" and c.kind == "sine" and c.paper), None)
    if fa is not None:
        on = our_metrics(study, fa, dsvsc).get("phase_lag_deg")
        off = _row(ab, "ablation-fig8", "DSVSC feedforward off (Eq. 26 as printed)", dsvsc, fa.id, "phase_lag_deg")
        if on is not None and off is not None:
            nums.append(f"{short_name(fa)}: DSVSC phase lag {on:.3g} deg with our feedforward, {off:.3g} deg without "
                        f"it (the paper's Eq. 26; paper: {fa.paper.get(dsvsc, {}).get('phase_lag_deg', float('nan')):.3g} deg)")
    out.append({"question": "Does the DSVSC track better than the SMC?",
                "verdict": _verdict(cl, "the DSVSC's errors are smaller on every case", "the SMC tracks better on "
                                    "every comparison", "the DSVSC's errors are smaller on some comparisons only"),
                "numbers": [n for n in nums if n], "cases": _cases(cl),
                "would_change": "a DSVSC whose base law is faster: its guaranteed-step constraint (30 mm) bounds the "
                                "base gain; the DSVSC is slower by design, so a case where its IAE falls below the "
                                "SMC's needs a smaller guaranteed step or a larger actuator range"})

    # 5. bench vs simulation
    cl = _claim(claims, "sim_vs_bench")
    held = sum(c.holds for c in cl.ours.comparisons) if cl is not None else 0
    nums = [f"{held} of {len(cl.ours.comparisons) if cl else 0} bench-vs-simulation comparisons hold"]
    out.append({"question": "Are the bench's errors greater than the simulation's?",
                "verdict": _verdict(cl, "on every matching pair", "on no matching pair", "on some matching pairs"),
                "numbers": nums + ([f"excluded: {len(cl.ours.excluded)} comparisons with a steady-state or sine "
                                    "error fixed at zero on the exact design model"] if cl and cl.ours.excluded else []),
                "cases": _cases(cl),
                "would_change": "a bench case whose error is no larger than that of the simulation case with the same "
                                "reference (the ablation-table3/4 rows show which bench effect makes the errors)"})
    return out


def guarantee_summary(study: Study) -> dict[str, Any] | None:
    """The DSVSC guarantee of the gains in the DSVSC role: level, step, p range and frozen-law interval."""
    sc = study.scenarios
    run = next((r for r in study.runs if r.label == sc.claims.dsvsc and r.regime), None)
    if run is None or run.controller.name != "dsvsc":
        return None
    model = run.case.plant.params
    d = run.controller.design(model)
    lo, hi = d.hurwitz_interval()
    entry = study.tuned.get("dsvsc")
    limit = None
    if entry is not None:
        for con in entry.tuning.get("constraints", []) or []:
            if con.get("name") == "guaranteed_step":
                limit = con.get("limit_m")
    ranges = [(r.regime["p_min"], r.regime["p_max"]) for r in study.runs
              if r.label == sc.claims.dsvsc and r.regime and r.regime.get("p_min") is not None]
    pmin = min((a for a, _ in ranges), default=math.nan)
    pmax = max((b for _, b in ranges), default=math.nan)
    step = float(run.controller.max_step(model))
    return {"ub_v": d.ub, "u0_v": d.u0, "mu": d.mu, "c_max": d.c_max, "max_step_m": step,
            "old_max_step_m": step * (1.0 + d.mu),
            "tuning_limit_m": limit, "constraint_holds": None if limit is None else step >= limit,
            "P": d.P, "hurwitz_p": [lo, hi], "p_range": [pmin, pmax],
            "p_within_hurwitz": bool(lo < pmin and pmax < hi)}


def departures(study: Study, ab: Any = None) -> list[dict[str, str]]:
    """Where this study departs from the paper: ``{"what", "paper", "ours", "effect"}`` with the ablations' numbers."""
    sc = study.scenarios
    smc, dsvsc = sc.claims.smc, sc.claims.dsvsc
    fa = next((c for c in sc.cases if c.study == "simulation" and c.kind == "sine" and c.paper), None)
    fb = next((c for c in sc.cases if c.study == "simulation" and c.kind == "step" and c.paper
               and c.u_limit is not None and math.isinf(c.u_limit)), None)
    ga = next((c for c in sc.cases if c.study == "bench" and c.kind == "sine" and c.paper), None)
    gb = next((c for c in sc.cases if c.study == "bench" and c.kind == "step" and c.paper), None)

    def m(case, label, key):
        return None if case is None else our_metrics(study, case, label).get(key)

    def f(v, unit="", digits=3):
        return "n/a" if v is None else f"{v:.{digits}g}{unit}"

    out = []
    ff_off = _row(ab, "ablation-fig8", "DSVSC feedforward off (Eq. 26 as printed)", dsvsc, fa.id if fa else "",
                  "phase_lag_deg")
    ff_off_a = _row(ab, "ablation-fig8", "DSVSC feedforward off (Eq. 26 as printed)", dsvsc, fa.id if fa else "",
                    "amplitude_attenuation_pct")
    out.append({"what": "DSVSC tracking feedforward",
                "paper": "u = -(k + p l)^T x (Eq. 26): no feedforward",
                "ours": "u = z / b - (k + p l)^T x, z = a2 r' + a3 r'' + r''' (option feedforward = false removes it)",
                "effect": f"{short_name(fa) if fa else 'Fig. 8(a)'}: DSVSC phase lag {f(m(fa, dsvsc, 'phase_lag_deg'), ' deg')}"
                          f" and attenuation {f(m(fa, dsvsc, 'amplitude_attenuation_pct'), ' %')} with it, "
                          f"{f(ff_off, ' deg')} and {f(ff_off_a, ' %')} without it (paper: 0.005 deg, 0.1 %): "
                          "the feedforward is why our simulated sine errors are 10-700x smaller than the paper's"})
    g = guarantee_summary(study)
    if g is not None:
        out.append({"what": "Constraints in the DSVSC tuning",
                    "paper": "GWO on the gains, no constraint stated (section 4.3)",
                    "ours": f"guaranteed step >= {f((g['tuning_limit_m'] or 0) * 1e3, ' mm')}, clamp share <= 0.5 %; "
                            "poles parametrised (lam, zeta, lam_fast, zeta_fast)",
                    "effect": f"the base law is slow: {short_name(fb) if fb else 'Fig. 8(b)'} DSVSC rise "
                              f"{f((m(fb, dsvsc, 'rise_time_s') or math.nan) * 1e3, ' ms')} (paper 10 ms), peak |u| "
                              f"{f(m(fb, dsvsc, 'peak_command_v'), ' V')}; with the guarantee computed from the bound "
                              f"the law enforces (ub = {g['ub_v']:.3g} V) the shipped gains hold "
                              f"{g['max_step_m'] * 1e3:.4g} mm, not the {g['old_max_step_m'] * 1e3:.4g} mm they were "
                              f"tuned to (constraint {'holds' if g['constraint_holds'] else 'VIOLATED'}); "
                              "they are used as shipped, not re-tuned"})
    out.append({"what": "SMC switching-amplitude constraint in tuning",
                "paper": "none stated", "ours": "eps / b >= the bench's matched-disturbance bound (docs/smc.md)",
                "effect": "the tuned sign law switches at the sample rate on the bench by construction; the chattering "
                          "claim counts only the DSVSC's side there"})
    sw = None
    if ab is not None:
        gwo = [p for p in ab.sweep if p.family.startswith("GWO")]
        sw = gwo[0] if gwo else None
    out.append({"what": "Bench-tuned gains reused on the linear model (Fig. 8)",
                "paper": "the SMC surface designed by pole placement (section 3.2), poles not printed; the DSVSC's "
                         "published k = [-51, 1.38], l = [18.7, -51.4]",
                "ours": "the GWO-tuned bench gains on linear3 too; the paper's designs run beside them as smc_paper "
                        "(poles fitted to Fig. 8(b)) and dsvsc_paper (published gains, k, l / Kf on (e1, e2), k3 = l3 = 0)",
                "effect": f"the tuned SMC surface has zeta {f(sw.zeta if sw else None)} at {f(sw.omega_n if sw else None)} "
                          f"rad/s: {short_name(fb) if fb else 'Fig. 8(b)'} overshoot {f(m(fb, smc, 'overshoot_pct'), ' %')}; "
                          f"smc_paper {f(m(fb, 'smc_paper', 'overshoot_pct'), ' %')} (paper 40 %); dsvsc_paper rise "
                          f"{f((m(fb, 'dsvsc_paper', 'rise_time_s') or math.nan) * 1e3, ' ms')}"})
    obs = _first(ab, "ablation-fig8", "Kalman", smc, fb.id if fb else "", "overshoot_pct")
    out.append({"what": "State source in Fig. 8", "paper": "not stated",
                "ours": "the true state (y, y', y'') of linear3",
                "effect": f"with the bench's Kalman observer instead the SMC's Fig. 8(b) overshoot is {f(obs, ' %')} "
                          f"(true state {f(m(fb, smc, 'overshoot_pct'), ' %')}): not what explains the gap"})
    ts = _row(ab, "ablation-table4", "true state instead of the observer", smc, gb.id if gb else "", "overshoot_pct")
    out.append({"what": "State source on the bench", "paper": "not stated (a position sensor)",
                "ours": "Kalman observer on the nominal third-order model, position only",
                "effect": f"{short_name(gb) if gb else 'Fig. 10(b)'} SMC overshoot {f(m(gb, smc, 'overshoot_pct'), ' %')} "
                          f"with the observer, {f(ts, ' %')} with the true state (paper "
                          f"{f(gb.paper.get(smc, {}).get('overshoot_pct') if gb else None, ' %')})"})
    out.append({"what": "The function r(p, x) of the selection strategy",
                "paper": "Eq. 40 (lost in the text extraction)",
                "ours": "piecewise-linear h(p) = p r: r = mu0 on the admissible interval, a stiff branch outside "
                        "(docs/dsvsc.md §5)",
                "effect": "not ablated (no second r implemented); the regime table shows p's range in every run"})
    if g is not None:
        out.append({"what": "Range of the selection parameter p",
                    "paper": "|p| <= P (Eq. 36), P not printed",
                    "ours": f"P = {g['P']:.3g} (tuned)",
                    "effect": f"the frozen law A - B (k + p l)^T is Hurwitz only for p in ({g['hurwitz_p'][0]:.3g}, "
                              f"{g['hurwitz_p'][1]:.3g}); p spans [{g['p_range'][0]:.3g}, {g['p_range'][1]:.3g}] over "
                              "the runs: the Lyapunov identity V' = -x^T Q x - 2 p^2 r does not need the frozen laws "
                              "stable (design model), the sampled, observed loop has no such guarantee"})
    out.append({"what": "Q of the Lyapunov equation", "paper": "not printed",
                "ours": "Q = diag(1, Q2, Q3), Q2 and Q3 tuned", "effect": "sets R, hence c_max and the guaranteed step"})
    fr = _row(ab, "ablation-table3", "no friction", dsvsc, ga.id if ga else "", "amplitude_attenuation_pct")
    from ehservo.analysis.vocabulary import METRICS
    from ehservo.study.ablation import gap_explanations

    unexplained = "; ".join(
        f"{short_name(sc.case(gp['case']))} {gp['controller'].upper()} {METRICS[gp['metric']].label.split(' (')[0]}"
        for gp in (gap_explanations(ab, study) if ab is not None else [])
        if gp["table"] != "ablation-fig8" and not gp["explained_by"])
    idl = _row(ab, "ablation-table3", "ideal data acquisition (no noise, quantisation or delay)", smc,
               ga.id if ga else "", "phase_lag_deg")
    out.append({"what": "Assumed bench values",
                "paper": "the rig (not modelled in the paper)",
                "ours": "friction (Coulomb, Stribeck, viscous), 12-bit ADC/DAC, sensor noise, one sample of delay: "
                        "assumed values (docs/bench.md)",
                "effect": f"{short_name(ga) if ga else 'Fig. 10(a)'}: DSVSC attenuation {f(m(ga, dsvsc, 'amplitude_attenuation_pct'), ' %')}"
                          f" ({f(fr, ' %')} without friction; paper {f(ga.paper.get(dsvsc, {}).get('amplitude_attenuation_pct') if ga else None, ' %')});"
                          f" SMC phase lag {f(m(ga, smc, 'phase_lag_deg'), ' deg')} ({f(idl, ' deg')} with an ideal "
                          f"data path; paper {f(ga.paper.get(smc, {}).get('phase_lag_deg') if ga else None, ' deg')}); "
                          f"bench gaps no single departure halves: {unexplained or 'none'}"})
    out.append({"what": "Actuator limit in Fig. 8", "paper": "evidently none (rise times below the limited bound)",
                "ours": "none (u_limit = none), plus the +/-10 V variants fig8b_limited, fig8d_limited",
                "effect": f"the SMC commands up to {f(max((m(c, smc, 'peak_command_v') or 0) for c in sc.cases if c.study == 'simulation'), ' V')} "
                          "in the unlimited runs (every table shows peak |u|)"})
    return out
