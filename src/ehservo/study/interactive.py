"""The interactive figures of ``report.html`` (``ehservo reproduce``): one per case.

Each case's figure (:func:`case_panels`, drawn by
:func:`ehservo.core.interactive.timeseries_figure`) shows every controller's
position against the reference [mm], the tracking error [mm], the command
[V] and, when the run recorded them, the chamber pressures [MPa], on one
zoomable time axis. The static PNG of the case stays beside it (and in
``report.md``).

:func:`case_specs` gives each figure's data without plotly; :func:`write_fragment`, a
report worker's task (``ehservo.study.workers``), makes the figure and writes its HTML
fragment to a file, which the report reads when it renders ``report.html``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ehservo.core.interactive import Line, Panel, TimeseriesSpec, figure_html, spec_figure, timeseries_spec

if TYPE_CHECKING:
    from ehservo.study.run import RunRecord, Study

__all__ = ["case_panels", "case_specs", "case_figures", "write_fragment"]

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


def case_specs(study: "Study") -> list[tuple[str, str, TimeseriesSpec]]:
    """``(case id, caption, figure data)`` of every case of the study that has runs, in the study's order."""
    out = []
    for case in study.scenarios.cases:
        runs = [r for r in (study.run(case.id, label) for label in case.controllers) if r is not None]
        if not runs:
            continue
        title = f"{case.figure + ': ' if case.figure else ''}{case.title}"
        out.append((case.id, f"{title} ({case.plant.name}): drag to zoom, double-click to reset",
                    timeseries_spec(title, runs[0].result.t, case_panels(runs))))
    return out


def fragment(case_id: str, spec: TimeseriesSpec) -> str:
    """A case's figure as the HTML fragment of ``report.html`` (its ``<div>`` id ``case-<id>``)."""
    return figure_html(spec_figure(spec), f"case-{case_id}")


def case_figures(study: "Study") -> list[tuple[str, str]]:
    """``(caption, HTML fragment)`` of every case of the study that has runs, in the study's order."""
    return [(caption, fragment(cid, spec)) for cid, caption, spec in case_specs(study)]


def write_fragment(case_id: str, spec: TimeseriesSpec, path: str | Path, *, reuse: dict | None = None) -> Path:
    """Write :func:`fragment` to ``path`` (UTF-8); a report worker's task (``reuse`` is the protocol's, unused)."""
    path = Path(path)
    path.write_text(fragment(case_id, spec), encoding="utf-8")
    return path
