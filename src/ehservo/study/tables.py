"""The report's tables (paper layout, effort, all metrics, gains, claims) and notes."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ehservo.analysis.metrics import sine_fit_start
from ehservo.analysis.vocabulary import METRICS
from ehservo.study.claims import Claim
from ehservo.study.run import Study, our_metrics, paper_metrics, short_name as _short

__all__ = ["TableData", "paper_tables", "effort_table", "regime_table", "metrics_table", "gains_table", "claims_table",
           "report_notes", "robust_tables", "claim_runs", "PEAK_HEADER"]

#: the header of the peak-command column every table of the report carries (issue 21)
PEAK_HEADER = METRICS["peak_command_v"].label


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

    Rows: metric x case (the case's ``label``); columns: for the controllers in the
    paper's roles (``[claims]``) the paper's value and ours, for every other
    controller (the paper's own designs ``smc_paper``, ``dsvsc_paper``, a user's)
    ours. A metric that does not apply to a case's reference (a step metric for a
    sine) gives no row. Every table ends with the peak command ``max |u|`` per case.
    """
    out = []
    sc = study.scenarios
    roles = [sc.claims.dsvsc, sc.claims.smc]
    for spec in sc.tables:
        cases = [sc.case(i) for i in spec.cases]
        labels: list[str] = []
        for c in cases:
            for label in c.controllers:
                if label not in labels:
                    labels.append(label)
        # the paper's DSVSC column comes first, as in Tables 3 and 4
        labels.sort(key=lambda x: roles.index(x) if x in roles else len(roles))
        header = ("Evaluating indicator", "Case") + tuple(
            f"{label.upper()} {src}" for label in labels for src in (("paper", "ours") if label in roles
                                                                      else ("ours",)))
        rows = []
        keys = list(spec.metrics) + ([] if "peak_command_v" in spec.metrics else ["peak_command_v"])
        for key in keys:
            m = METRICS[key]
            for c in cases:
                if m.applies not in ("any", c.kind):
                    continue
                row = [m.label, c.label]
                for label in labels:
                    o = our_metrics(study, c, label).get(key) if label in c.controllers else None
                    if label in roles:
                        p = paper_metrics(c, label).get(key) if label in c.controllers else None
                        row.append(_cell(p, key, 6))
                    row.append(_cell(o, key, 4))
                rows.append(tuple(row))
        out.append(TableData(spec.id, spec.title, header, tuple(rows), spec.note))
    return out


def effort_table(study: Study) -> TableData:
    """Chattering and effort of every run: total variation, chattering index, clamp share."""
    keys = ("control_total_variation_v", "steady_total_variation_v", "chattering_index", "clamp_share_pct",
            "peak_command_v")
    header = ("Case", "Study", "Controller", "TV of u (V)", "TV of u, last 20 % (V)",
              "Chattering index", "Clamp share (%)", "Peak |u| (V)")
    rows = []
    for r in study.runs:
        cells = [_cell(r.metrics.get(k), k, 4) for k in keys]
        rows.append((_short(r.case), r.case.study, r.label + (" (failed)" if r.failed else ""), *cells))
    return TableData("effort", "Chattering and control effort", header, tuple(rows),
                     "TV: total variation sum |u[k+1] - u[k]|; chattering index: share of the power of u "
                     "above 50 Hz (metrics.chattering_index); clamp share: samples with |u| at the "
                     "actuator limit u0.")


def _num(value: float | None, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if value is None else f"{value * scale:.{digits}g}"


def _p_range(g: dict) -> str:
    if g.get("p_min") is None:
        return "-"
    return f"[{g['p_min']:.3g}, {g['p_max']:.3g}] (P {g['p_bound']:.3g})"


def _step(g: dict) -> str:
    text = _num(g.get("max_step_m"), 1e3, 4)
    if g.get("step_limit_m") is not None:
        text += f" (tuned for >= {g['step_limit_m'] * 1e3:g}: {'met' if g['step_constraint_met'] else 'VIOLATED'})"
    return text


def _hurwitz(g: dict) -> str:
    h = g.get("hurwitz_p")
    if not h:
        return "-"
    return f"({h[0]:.4g}, {h[1]:.4g})"


def regime_table(study: Study) -> TableData:
    """Per case and controller: the regime that decides whether this is the paper's comparison."""
    header = ("Case", "Regime", "Controller", "V(x0)/c_max", "max V/c_max", "Guaranteed step (mm)",
              "p range in the run (bound P)", "p with a Hurwitz frozen law", "Worst frozen-law Re(eig) (1/s)",
              "Clamp share (%)", "Peak |u| (V)", "Switching eps/b (V)", "p l share of feedback",
              "Gains on a bound")
    rows = []
    for r in study.runs:
        g = r.regime
        if not g:
            rows.append((_short(r.case), r.case.regime, r.label + " (failed)", *("-",) * 11))
            continue
        bound = ", ".join(f"{k} ({v})" for k, v in g.get("on_bound", {}).items()) or "none"
        worst = "-" if g.get("frozen_worst_real") is None else \
            f"{g['frozen_worst_real']:.3g} at p = {g['frozen_worst_p']:.3g}"
        rows.append((_short(r.case), r.case.regime, r.label, _num(g.get("level_start")), _num(g.get("level_max")),
                     _step(g), _p_range(g), _hurwitz(g), worst,
                     _num(g.get("clamp_share_pct")), _num(g.get("peak_command_v")),
                     _num(g.get("switching_v")), _num(g.get("pl_share")), bound))
    return TableData("regime", "The regime of every run", header, tuple(rows),
                     "V(x0)/c_max: the level of the DSVSC's Lyapunov function at the initial error state "
                     "(the step from rest, or the sine's start) relative to its guaranteed level c_max (<= 1: "
                     "the run starts inside the guaranteed ellipsoid); c_max is the largest level on which "
                     "|k^T x| <= ub = u0 / (1 + mu), the bound the law enforces (docs/dsvsc.md §2); max V/c_max: "
                     "the largest level over the run (the continuous-time design never exceeds the start; the "
                     "sampled loop, the bench's nonlinearity and its noise can); guaranteed step: the largest "
                     "step from rest inside it (DSVSC.max_step), beside the tuning constraint the gains were tuned "
                     "under (with the earlier level from u0; 'VIOLATED': today's consistent guarantee no longer "
                     "meets it, see the section 'The DSVSC guarantee'); p range: min and max "
                     "of the selection parameter in the run and its bound P; Hurwitz p: the interval of p on "
                     "which A - B (k + p l)^T is Hurwitz (closed form); worst frozen-law Re(eig): the largest "
                     "real part of its eigenvalues over the run's p range (> 0: the run visits frozen laws "
                     "unstable on their own); clamp share: samples at the actuator limit (0 without a limit); "
                     "peak |u|: the largest command; eps/b: the SMC's switching amplitude in volts (it must "
                     "exceed the matched-disturbance bound of docs/smc.md on the bench); p l share: "
                     "rms(p l^T x) / rms((k + p l)^T x); gains on a bound: tuned parameters at an end of the "
                     "tuning's search box (from the tuned file).")


def metrics_table(study: Study) -> TableData:
    """Our main metrics of every run."""
    keys = ("amplitude_attenuation_pct", "phase_lag_deg", "rise_time_s", "overshoot_pct",
            "settling_time_s", "steady_state_error_m", "rmse_m", "max_abs_error_m", "iae", "peak_command_v")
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
    seen: dict[tuple[str, str, str, str], list] = {}
    for r in study.runs:
        gains = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in r.controller.gains().items())
        seen.setdefault((r.label, r.controller.name, gains, r.gains_source), []).append(r)
    for (label, kind, gains, source), runs in seen.items():
        rows.append((label, kind, gains, source, ", ".join(r.case.id for r in runs), _peak(runs)))
    return TableData("controllers", "Controllers and gains",
                     ("Label", "Kind", "Gains", "Source", "Cases", PEAK_HEADER), tuple(rows),
                     f"{PEAK_HEADER}: the largest command of the controller over its cases.")


def _peak(runs: Sequence[Any]) -> str:
    """The largest ``peak_command_v`` of some runs, formatted (``-`` if none has one)."""
    vals = [r.metrics.get("peak_command_v") for r in runs if not r.failed]
    vals = [v for v in vals if v is not None and math.isfinite(v)]
    return _cell(max(vals), "peak_command_v", 4) if vals else "-"


def claim_runs(claim: Claim, study: Study) -> list[Any]:
    """The runs the counted comparisons of a claim (on our runs) rest on.

    A comparison names its case (``case``) or cases (``cases``) and, where it is about one
    controller, its ``label``; otherwise it compares the two controllers in the paper's roles.
    """
    sc = study.scenarios
    out: list[Any] = []
    for comp in claim.ours.comparisons:
        v = comp.values
        ids = [v["case"]] if "case" in v else list(v.get("cases", []))
        labels = [v["label"]] if "label" in v else [sc.claims.smc, sc.claims.dsvsc]
        for cid in ids:
            for label in labels:
                r = study.run(cid, label)
                if r is not None and r not in out:
                    out.append(r)
    return out



def claims_table(claims: Sequence[Claim], study: Study | None = None) -> TableData:
    """The summary table of the claims' verdicts, with the peak command of the runs each claim counted."""
    rows = tuple((c.statement, f"{c.ours.verdict} ({c.ours.score})", str(len(c.ours.excluded)),
                  f"{c.paper.verdict} ({c.paper.score})", c.refutation,
                  _peak(claim_runs(c, study)) if study is not None else "-") for c in claims)
    return TableData("claims-summary", "Claims of the paper: verdicts",
                     ("Claim", "Our runs", "Excluded by construction", "The paper's own numbers",
                      "Refuted by", PEAK_HEADER), rows,
                     "supported: every comparison holds; partly: some do; not supported: none does; "
                     "not checked: no comparison possible (k/n: comparisons that hold / made). A comparison "
                     "whose outcome is fixed by how the run is built (ehservo.study.claim_rules) is not "
                     "made, for support and refutation alike; 'Claims in detail' lists each with its reason. "
                     f"{PEAK_HEADER}: the largest command over the runs the claim's counted comparisons rest on "
                     "('-': none counted).")


def report_notes(study: Study) -> list[str]:
    """Per-case notes: single-period sine fits, rise-time bounds of the actuator limit."""
    notes = []
    for case in study.scenarios.cases:
        if case.kind == "sine":
            start = sine_fit_start(0.0, case.duration, case.reference.omega)
            period = 2.0 * math.pi / case.reference.omega
            if start == 0.0:
                notes.append(f"{_short(case)}: the run holds only one period ({period:.4g} s), so the sine "
                             f"fit covers the whole record, start-up transient included.")
            elif start is None:
                notes.append(f"{_short(case)}: the run is shorter than one period ({period:.4g} s): "
                             f"no amplitude attenuation or phase lag.")
        else:
            p = case.plant.params
            if case.u_limit is not None and math.isinf(case.u_limit):
                notes.append(f"{_short(case)}: simulated without an actuator limit (u_limit = none), the regime "
                             f"the paper's simulation evidently used (docs/reproduce.md): the speed bound "
                             f"Kv u0 / Kf of the limited actuator does not apply to it.")
                continue
            limit = case.u_limit if case.u_limit is not None else p.u0
            vmax = p.Kv * limit / p.Kf  # no-load speed at the actuator limit [m/s]
            span = abs(case.reference.final_value - case.reference.initial)
            bound = 0.8 * span / vmax
            below = [f"{label.upper()} {v['rise_time_s']:.4g} s" for label in case.controllers
                     if (v := paper_metrics(case, label)).get("rise_time_s") is not None
                     and v["rise_time_s"] < bound]
            paper = (f" The paper's rise time{'s' if len(below) > 1 else ''} ({', '.join(below)}) "
                     f"{'are' if len(below) > 1 else 'is'} below this bound.") if below else ""
            notes.append(f"{_short(case)}: at |u| <= u0 = {limit:g} V the linear model moves at most "
                         f"Kv u0 / Kf = {vmax * 1e3:.4g} mm/s, so a 10-90 % rise over {span * 1e3:.4g} mm takes "
                         f"at least {bound:.4g} s (t0 + {bound:.4g} s = {case.reference.at + bound:.4g} s)."
                         + paper)
    return notes


def robust_tables(outcomes: Sequence[Any]) -> list:
    """One table per robust case: per gain set the nominal-plant IAE, the held-out mean, p95, max and max |e|."""
    tables = []
    for oc in outcomes:
        c = oc.case
        rows = []
        for s in oc.sets:
            t = s.tuning
            budget = (f"{t.get('agents')} x {t.get('iterations')}" if t.get("agents") else "-")
            robust = (f"{t.get('robust_stat', '?')} over {t.get('robust_samples', '?')} plants"
                      if s.variant == "robust" else "nominal plant")
            rows.append((s.kind.upper(), f"{s.variant}-tuned", f"{budget}, {robust}",
                         f"{s.nominal_iae * 1e3:.4f}", f"{s.stat('mean') * 1e3:.4f}", f"{s.stat('p95') * 1e3:.4f}",
                         f"{s.stat('max') * 1e3:.4f}", f"{np.max(s.max_e) * 1e3:.3f}",
                         f"{100 * np.max(s.clamp):.2f}", str(int(np.sum(s.failed))),
                         "-" if s.nominal_peak_u is None else f"{s.nominal_peak_u:.4g}",
                         "-" if s.peak_u is None else f"{np.max(s.peak_u):.4g}"))
        durations = ", ".join(f"{s.name} {s.duration:g} s" for s in c.scenarios)
        tables.append(TableData(
            f"robust-{c.id}", c.title,
            ("Controller", "Gains", "Tuned (GWO budget, cost)", "Nominal plant IAE [mm s]", "Held-out mean [mm s]",
             "Held-out p95 [mm s]", "Held-out max [mm s]", "Held-out max |e|, sine [mm]", "Max clamp [%]", "Failed",
             f"{PEAK_HEADER}, nominal plant", f"{PEAK_HEADER}, held-out max"),
            tuple(rows),
            f"{len(oc.values)} held-out plants ({c.design} design, seed {c.seed}; the robust tuning sample used "
            f"seed {', '.join(f'{k} {v}' for k, v in oc.tuning_seeds.items())}) drawn from {c.vary} around the "
            f"nominal {c.plant.name}; IAE summed over {durations}, noise seed {c.noise_seed}; every controller "
            f"designed on the nominal model. Per-plant numbers: robust/{c.id}/held_out.csv. "
            f"Simulated in {oc.elapsed_s:.2f} s."))
    return tables
