"""``ehservo reproduce``: run a scenario file and write the report of the study.

Pipeline (each step a function usable from Python)::

    load_scenarios(FILE)                 ehservo.study.scenarios
      -> resolve_controllers, run_study  ehservo.study.run      (simulate every case)
      -> check_claims                    ehservo.study.claims   (computed verdicts)
      -> paper_tables, effort_table ...  ehservo.study.tables
      -> plot_case, plot_overview        ehservo.study.figures
      -> write_report(study, DIR)        ehservo.study.output   (report.md / .html / .json)

With worker processes (``jobs``), ``build_report`` hands each case's figure to
them as soon as the case is simulated, and writes the CSVs and tables while
they draw.

:func:`reproduce` chains them; the folder layout is described in
:mod:`ehservo.study.output`.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping

from ehservo.study.workers import ReportWorkers
from ehservo.study.output import build_report, check_output_dir
from ehservo.study.run import Study, run_study
from ehservo.study.scenarios import ScenarioSet, TunedEntry

__all__ = ["reproduce"]


def reproduce(scenarios: ScenarioSet, out: str | Path, *, tuned: Mapping[str, TunedEntry] | None = None,
              tuned_source: str = "", progress: Callable[[int, int, str], None] | None = None,
              command: str = "ehservo reproduce", extra: Mapping[str, Path] | None = None,
              jobs: int = 0, pool: ReportWorkers | None = None) -> tuple[Study, dict[str, Any]]:
    """Run a scenario set and write its report into ``out`` (see :func:`write_report`).

    The output folder is checked before anything is simulated, so a refused
    ``out`` costs nothing. Returns the study and the ``report.json`` content.
    With ``jobs`` worker processes (or a ``pool`` of them,
    :func:`ehservo.study.workers.report_workers`) each case's figure is drawn
    while the following cases are simulated; the files are the same.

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
    study_run = partial(run_study, scenarios, tuned, tuned_source=tuned_source, progress=sim, command=command)
    return build_report(study_run, out, extra=extra, progress=fig, jobs=jobs, pool=pool)
