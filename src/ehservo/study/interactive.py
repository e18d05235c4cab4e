"""The interactive figures of ``report.html`` (``ehservo reproduce``): one per case.

Each case's figure (:func:`case_panels`, drawn by
:func:`ehservo.core.interactive.timeseries_figure`) shows every controller's
position against the reference [mm], the tracking error [mm], the command
[V] and, when the run recorded them, the chamber pressures [MPa], on one
zoomable time axis. The static PNG of the case stays beside it (and in
``report.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

from ehservo.core.interactive import Line, Panel, figure_html, timeseries_figure

if TYPE_CHECKING:
    from ehservo.study.run import RunRecord, Study

__all__ = ["case_panels", "case_figures"]

_PRESSURES = ("P1", "P2", "Ps_state")


def case_panels(runs: Sequence["RunRecord"]) -> list[Panel]:
    """The panels of a case's figure from its runs (one line per controller, the reference dashed)."""
    if not runs:
        raise ValueError("runs: a case figure needs at least one run")
    first = runs[0].result
    panels = [Panel("position", "mm", [Line("reference", first.r, dash="dash"),
                                       *(Line(r.label, r.result.y) for r in runs)], scale=1e3),
              Panel("error r - y", "mm", [Line(r.label, r.result.e) for r in runs], scale=1e3),
              Panel("command u", "V", [Line(r.label, r.result.u) for r in runs])]
    pressure = [Line(f"{r.label} {name}", r.result.signals[name]) for r in runs for name in _PRESSURES[:2]
                if name in r.result.signals]
    if pressure:
        panels.append(Panel("chamber pressure", "MPa", pressure, scale=1e-6))
    return panels


def case_figures(study: "Study") -> list[tuple[str, str]]:
    """``(caption, HTML fragment)`` of every case of the study that has runs, in the study's order."""
    out = []
    for case in study.scenarios.cases:
        runs = [r for r in (study.run(case.id, label) for label in case.controllers) if r is not None]
        if not runs:
            continue
        title = f"{case.figure + ': ' if case.figure else ''}{case.title}"
        fig = timeseries_figure(title, runs[0].result.t, case_panels(runs))
        out.append((f"{title} ({case.plant.name}): drag to zoom, double-click to reset",
                    figure_html(fig, f"case-{case.id}")))
    return out
