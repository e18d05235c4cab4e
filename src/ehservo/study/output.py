"""Writing the report folder: runs, figures, tables, ``report.md`` / ``.html`` / ``.json``.

The folder (default ``./ehservo-report``)::

    report.md, report.html     the report (the HTML embeds every figure as base64 PNG)
    report.json                every number of the report: cases, metrics, tables, claims
    figures/<case>.png         per case: responses, steady-state zoom, error, control, s / p
    figures/overview-<study>.png  the responses of a study side by side (the paper's Fig. 8 / 10)
    runs/<case>/<controller>/  timeseries.csv (units in the header, ehservo.sim.timeseries), metrics.json, run.json
    scenarios.toml, tuned.toml the scenario file and the gains used (with their provenance)
    .ehservo-report            marker: this folder is an ehservo report (see write_report)

:func:`write_report` builds it through ``ehservo.core.atomic.atomic_output``: in a
partial folder next to the target, moved into place only when complete.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import shutil
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ehservo.core import atomic
from ehservo.sim.timeseries import timeseries_table, write_timeseries_csv
from ehservo.study.claims import Claim, check_claims
from ehservo.study.document import Document
from ehservo.study.interactive import case_specs, write_fragment
from ehservo.study.figures import case_figure, draw_case, draw_overview, draw_sweep, overview_figure
from ehservo.study.run import Study
from ehservo.study.scenarios import TunedEntry
from ehservo.study.tables import (TableData, claims_table, effort_table, gains_table, metrics_table, regime_table,
                                  paper_tables, report_notes)
from ehservo.study.workers import ReportWorkers, WorkerDied, describe, report_workers, run_task, write_csv

__all__ = ["MARKER", "FigureError", "check_output_dir", "write_report"]

#: name of the marker file that identifies a report folder
MARKER = ".ehservo-report"
#: the generator the marker names
GENERATOR = "ehservo reproduce"
#: the report's folder of interactive figures being written (HTML fragments), gone once report.html is
FRAGMENTS = ".interactive"


def check_output_dir(out: str | Path) -> Path:
    """Check that ``out`` may be (re)written: absent, empty, or a previous ehservo report.

    Raises
    ------
    ValueError
        One line, if ``out`` is a file or a non-empty folder without the
        ``.ehservo-report`` marker (a user's folder is never replaced).
    """
    return atomic.check_output_dir(out, generator=GENERATOR, marker=MARKER)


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


def _run_dir(root: Path, run) -> Path:
    return root / "runs" / run.case.id / run.label


def _write_runs(study: Study, root: Path, figs: "_Figures") -> dict[tuple[str, str], dict[str, str]]:
    """Each run's folder: ``timeseries.csv`` (here or by an idle worker, :meth:`_Figures.write_csvs`),
    ``metrics.json``, ``run.json``."""
    files = {}
    figs.write_csvs(study.runs)
    for r in study.runs:
        d = _run_dir(root, r)
        d.mkdir(parents=True, exist_ok=True)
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


class FigureError(ValueError):
    """A figure or a run's CSV could not be written by a worker (one line: the file and the cause)."""


class _Figures:
    """The report's figures and CSVs, written by worker processes (or in this process) while the rest is.

    With workers (:mod:`ehservo.study.workers`), a case's figure is handed to
    them as soon as the last of its runs is simulated (:meth:`add_run`, the
    ``on_run`` of ``run_study``), the overviews once the study is complete
    (:meth:`submit_rest`), then each case's interactive figure, as an HTML
    fragment (:meth:`submit_interactive`). A run's ``timeseries.csv`` goes to a worker only
    when the worker has said it is idle (the data then cross a pipe); the rest
    are written here by :meth:`write_csvs`, which goes on handing the first
    pending ones to idle workers while it writes the last. :meth:`wait` draws
    here the figures no worker has taken yet, then waits for the others; any
    failure becomes one :class:`FigureError` (an ``OSError`` here is passed on
    as it is). Without workers everything is written here.
    """

    def __init__(self, root: Path, workers: ReportWorkers | None = None) -> None:
        self.root = root
        self.workers = workers
        (root / "figures").mkdir()
        self._runs: dict[str, list] = {}
        #: figure file (relative to root) -> the task (function, arguments) if it is drawn here, else None
        self._jobs: dict[str, tuple | None] = {}
        self._reuse: dict = {}  # this process's canvases (ehservo.study.figures._canvas)
        self._csv: deque = deque()  # runs whose CSV is still to be written (here or by an idle worker)
        self._idle = 0  # workers that said they are idle and have not been given a task since

    def _csv_rel(self, run) -> str:
        return f"{_run_dir(self.root, run).relative_to(self.root).as_posix()}/timeseries.csv"

    def _csv_path(self, run) -> Path:
        """Where the run's ``timeseries.csv`` goes (its folder made)."""
        d = _run_dir(self.root, run)
        d.mkdir(parents=True, exist_ok=True)
        return d / "timeseries.csv"

    def add_run(self, run) -> None:
        """Record a simulated run (its CSV to an idle worker, if any); submit its case's figure when complete."""
        runs = self._runs.setdefault(run.case.id, [])
        runs.append(run)
        if self.workers is not None:
            self._csv.append(run)
        if len(runs) == len(run.case.controllers):
            by_label = {r.label: r for r in runs}
            self._case(run.case, [by_label[label] for label in run.case.controllers if label in by_label])
        self._feed()

    def _feed(self) -> None:
        """Hand pending CSVs, first first, to the workers that said they are idle."""
        if self.workers is None:
            return
        self._idle += self.workers.idle()
        while self._idle > 0 and self._csv:
            run = self._csv.popleft()
            self._submit(self._csv_rel(run), write_csv, (*timeseries_table(run.result), self._csv_path(run)))

    def write_csvs(self, runs) -> None:
        """Write every run's CSV not handed to a worker yet, last first, feeding idle workers between files."""
        self._csv = deque(r for r in runs if self._csv_rel(r) not in self._jobs)
        while self._csv:
            self._feed()
            if self._csv:
                run = self._csv.pop()
                write_timeseries_csv(run.result, self._csv_path(run))

    def _case(self, case, runs) -> str:
        rel = f"figures/{case.id}.png"
        if rel not in self._jobs:
            self._submit(rel, draw_case, (*case_figure(case, runs), self.root / rel))
        return rel

    def _submit(self, rel: str, fn, args: tuple) -> None:
        if self.workers is None:
            self._jobs[rel] = (fn, args)
            return
        try:
            self.workers.submit(rel, fn, args)
        except Exception as exc:  # e.g. a task that cannot be pickled
            raise FigureError(f"{rel}: {_cause(exc)}") from exc
        self._jobs[rel] = None
        self._idle = max(0, self._idle - 1)  # a worker that was idle has this one now

    def submit_interactive(self, study: Study) -> list[tuple[str, Path]]:
        """Submit each case's interactive figure (an HTML fragment in :data:`FRAGMENTS`, read when
        ``report.html`` is rendered and removed then); ``(caption, file)`` of each."""
        (self.root / FRAGMENTS).mkdir(exist_ok=True)
        out = []
        for cid, caption, spec in case_specs(study):
            rel = f"{FRAGMENTS}/case-{cid}.html"
            self._submit(rel, write_fragment, (cid, spec, self.root / rel))
            out.append((caption, self.root / rel))
        return out

    def submit_rest(self, study: Study) -> tuple[dict[str, str], dict[str, str]]:
        """Submit the figures not submitted yet; the figure files of the cases and of the overviews."""
        sc = study.scenarios
        figures = {}
        for case in sc.cases:
            runs = [study.run(case.id, label) for label in case.controllers]
            figures[case.id] = self._case(case, [r for r in runs if r is not None])
        overviews: dict[str, str] = {}
        for stud in ("simulation", "bench"):
            cases = [c for c in sc.cases if c.study == stud]
            if cases:
                figs = sorted({c.figure.split("(")[0].strip() for c in cases if c.figure})
                plants = ", ".join(sorted({c.plant.name for c in cases}))
                title = f"{', '.join(figs) + ': ' if figs else ''}{stud} study, plant {plants}"
                rel = f"figures/overview-{stud}.png"
                self._submit(rel, draw_overview, (overview_figure(cases, study), self.root / rel, title))
                overviews[stud] = rel
        return figures, overviews

    def wait(self, progress: Callable[[int, int, str], None] | None = None) -> None:
        """Return when every figure is written; then ``progress`` for each case figure."""
        for rel, task in self._jobs.items():
            if task is not None:
                self._run_here(rel, lambda fn=task[0], args=task[1]: fn(*args, reuse=self._reuse))
        if self.workers is not None:
            with_workers = {rel for rel, task in self._jobs.items() if task is None}
            while (item := self.workers.take()) is not None:  # tasks no worker has started
                rel, blob = item
                self._run_here(rel, lambda blob=blob: run_task(blob, self._reuse))
                with_workers.discard(rel)
            try:
                for rel, error in self.workers.results(with_workers):
                    if error is not None:
                        raise FigureError(f"{rel}: {error}")
            except WorkerDied as exc:
                raise FigureError(f"figures: {exc}") from None
        case_figures = [rel for rel in self._jobs
                        if rel.startswith("figures/") and not rel.startswith("figures/overview-")
                        and rel != "figures/surface-sweep.png"]
        if progress is not None:
            for i, rel in enumerate(case_figures):
                progress(i + 1, len(case_figures), f"figure {Path(rel).stem}")

    @staticmethod
    def _run_here(rel: str, draw: Callable[[], Any]) -> None:
        try:
            draw()
        except OSError:
            raise
        except Exception as exc:
            raise FigureError(f"{rel}: {_cause(exc)}") from exc


def _cause(exc: BaseException) -> str:
    """One line naming an exception: ``ValueError: message`` (a FigureError's own message as it is)."""
    return " ".join(str(exc).split()) if isinstance(exc, FigureError) else describe(exc)


def _write_inputs(study: Study, root: Path, extra: Mapping[str, Path] | None) -> None:
    """``scenarios.toml``, ``tuned.toml`` (the gains used) and the ``extra`` files."""
    from ehservo.study.scenarios import write_tuned

    (root / "scenarios.toml").write_text(study.scenarios.text or "", encoding="utf-8")
    used = {r.controller.name: TunedEntry(r.controller.name, r.controller.gains(),
                                          study.tuned[r.controller.name].tuning
                                          if r.controller.name in study.tuned else {},
                                          study.tuned_source)
            for r in study.runs}
    if study.robust:  # the robust-tuned gains of the robust cases ([KIND_robust]), so the file is complete
        from ehservo.study.robust_case import robust_entries

        used.update(robust_entries(study.robust))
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


@dataclass(frozen=True)
class _Content:
    """Everything the report shows, computed once for the document and the JSON."""

    created: str
    claims: Sequence[Claim]
    tables: Sequence[TableData]
    effort: TableData
    regime: TableData
    allm: TableData
    gains: TableData
    notes: list[str]
    figures: Mapping[str, str]
    overviews: Mapping[str, str]
    files: Mapping[tuple[str, str], Mapping[str, str]]
    robust: Sequence[TableData] = ()
    robust_files: Mapping[str, Mapping[str, str]] | None = None
    robust_claims: Sequence[Claim] = ()
    ablations: Any = None                 # ehservo.study.ablation.Ablations
    ablation: Sequence[TableData] = ()
    gaps: Sequence[Mapping[str, Any]] = ()
    sweep: TableData | None = None
    sweep_figure: str = ""
    answer: Sequence[Mapping[str, Any]] = ()
    departures: Sequence[Mapping[str, str]] = ()
    guarantee: Mapping[str, Any] | None = None
    interactive: Sequence[tuple[str, Path]] = ()  # (caption, fragment file) per case


_METRIC_NOTES = [
    "Step metrics follow docs/equations.md §7: 10-90 % rise time, peak time and settling time "
    "(band Delta of the step) measured from the step instant t0; the 'abs' rows add t0 back, "
    "as the paper's section 5 and Table 4 print absolute times. Table 4's row 'Amplitude "
    "attenuation (%)' holds the steady-state value in mm and its row 'Phase lag' the rise "
    "time; they are shown under those names.",
    "Sine metrics: least-squares fit of a sin + b cos + c over whole periods after the first "
    "period; attenuation = (A_out - A)/A * 100 (negative: smaller output), phase lag positive "
    "when the output lags.",
    "Every run's time series (SI units), metrics and configuration are under runs/<case>/<controller>/.",
]


def _document(study: Study, root: Path, c: _Content) -> Document:
    """The report as a :class:`Document` (rendered to ``report.md`` and ``report.html``)."""
    from ehservo import __version__

    sc = study.scenarios
    doc = Document(root)
    doc.heading(1, sc.title)
    if sc.description:
        doc.para(sc.description)
    doc.para(f"Generated by ehservo {__version__} on {c.created} from {sc.source}; gains: "
             f"{study.tuned_source}. {len(study.runs)} runs simulated in {study.elapsed_s:.1f} s (including the "
             f"one-time compilation of the simulation loop, if any).")
    doc.code(study.command)
    if c.answer:
        doc.heading(2, "Answer", "answer")
        doc.para("The paper's questions, answered from this run's metrics (verdicts computed by the claims below; "
                 "comparisons whose outcome is fixed by how the run is built are excluded).")
        for a in c.answer:
            doc.heading(3, a["question"], "")
            doc.para(f"Verdict: {a['verdict']}.")
            doc.bullets([*a["numbers"], f"cases: {', '.join(a['cases']) or 'none'}",
                         f"what would change it: {a['would_change']}"])
    doc.table(claims_table(c.claims, study), 2)
    doc.heading(2, "Tables in the paper's layout: the paper's values beside ours", "tables")
    for t in c.tables:
        doc.table(t)
    if c.departures:
        doc.heading(2, "Departures from the paper", "departures")
        doc.bullets([f"{d['what']}. Paper: {d['paper']}. Ours: {d['ours']}. Effect: {d['effect']}."
                     for d in c.departures])
    if c.ablation or c.sweep is not None:
        doc.heading(2, "Ablations: one departure changed at a time", "ablations")
        for t in c.ablation:
            doc.table(t)
        if c.sweep is not None:
            doc.table(c.sweep)
            if c.sweep_figure:
                doc.image(c.sweep_figure, "Fig. 8(b): the SMC's overshoot against the damping of its sliding surface")
    if c.guarantee:
        g = c.guarantee
        doc.heading(2, "The DSVSC guarantee", "guarantee")
        doc.para(f"c_max is the largest level on which |k^T x| <= ub = u0 / (1 + mu) = {g['ub_v']:.4g} V, the bound "
                 f"the selection strategy enforces (docs/dsvsc.md §2). With it the shipped DSVSC gains guarantee "
                 f"steps up to {g['max_step_m'] * 1e3:.4g} mm ({g['old_max_step_m'] * 1e3:.4g} mm with the earlier "
                 f"level from u0, the one they were tuned with); their tuning constraint "
                 f"({(g['tuning_limit_m'] or 0) * 1e3:.4g} mm) is "
                 f"{'satisfied' if g['constraint_holds'] else 'VIOLATED: the 30 mm steps start outside the guarantee'}. "
                 f"The gains are used as shipped, not re-tuned. The frozen law A - B (k + p l)^T is Hurwitz for p in "
                 f"({g['hurwitz_p'][0]:.4g}, {g['hurwitz_p'][1]:.4g}); the bound is P = {g['P']:.4g} and p spans "
                 f"[{g['p_range'][0]:.3g}, {g['p_range'][1]:.3g}] over the runs "
                 f"({'inside' if g['p_within_hurwitz'] else 'beyond'} the Hurwitz interval; the regime table gives "
                 "each run's range and worst frozen-law eigenvalue).")
    if c.robust:  # robust-tuning cases (ehservo.study.robust_case): not claims of the paper
        doc.heading(2, "Nominal vs robust tuning on held-out plants (not claims of the paper)", "robust")
        for t in c.robust:
            doc.table(t)
        doc.bullets([f"{x.statement} {x.ours.verdict} ({x.ours.score}): {x.ours.comparisons[0].text}"
                     for x in c.robust_claims if x.ours.comparisons])
    doc.heading(2, "Claims in detail", "claims")
    for claim in c.claims:
        doc.heading(3, claim.statement, f"claim-{claim.id}")
        doc.para(f"Paper: {claim.source}. Checked: {claim.method}. Refuted by: {claim.refutation}. Our runs: "
                 f"{claim.ours.verdict} ({claim.ours.score}); the paper's own numbers: {claim.paper.verdict} "
                 f"({claim.paper.score}).")
        doc.bullets([f"ours: {'holds' if x.holds else 'fails'}: {x.text}" for x in claim.ours.comparisons]
                    + [f"excluded (by construction): {x}" for x in claim.ours.excluded]
                    + [f"paper: {'holds' if x.holds else 'fails'}: {x.text}" for x in claim.paper.comparisons])
    doc.heading(2, "The regime of each run: guarantee, switching, clamping", "regime")
    doc.table(c.regime)
    doc.heading(2, "Control effort and chattering", "effort")
    doc.table(c.effort)
    doc.heading(2, "Setup", "setup")
    doc.table(c.gains)
    doc.table(c.allm)
    doc.interactive(2, "Interactive figures", "interactive", c.interactive)
    doc.heading(2, "Figures", "figures")
    for stud, rel in c.overviews.items():
        doc.image(rel, f"Responses of the {stud} cases")
    for case in sc.cases:
        doc.image(c.figures[case.id], f"{case.figure + ': ' if case.figure else ''}{case.title} "
                                      f"({case.plant.name}, {case.duration:g} s at {case.ts * 1e3:g} ms)")
    doc.heading(2, "Notes", "notes")
    doc.bullets(c.notes + _METRIC_NOTES)
    doc.heading(2, "Files", "files")
    doc.bullets([f"{cid}/{label}: {v['timeseries']}, {v['metrics']}, {v['run']}"
                 for (cid, label), v in c.files.items()])
    return doc


def _report_json(study: Study, c: _Content) -> dict[str, Any]:
    """The content of ``report.json``."""
    from ehservo import __version__
    from ehservo.sim.simulation import versions

    sc = study.scenarios
    return {
        "title": sc.title,
        "created": c.created,
        "ehservo": __version__,
        "versions": versions(),
        "command": study.command,
        "scenarios": sc.source,
        "tuned": study.tuned_source,
        "elapsed_s": study.elapsed_s,
        "cases": [
            {"id": case.id, "title": case.title, "label": case.label, "figure": case.figure,
             "study": case.study, "plant": case.plant.name, "reference": case.reference.to_dict(),
             "reference_text": case.reference_text, "duration_s": case.duration, "ts_s": case.ts,
             "band": case.band, "figure_file": c.figures[case.id],
             "u_limit": "design u0" if case.u_limit is None else ("none" if math.isinf(case.u_limit)
                                                                   else case.u_limit),
             "seeds": list(case.seeds),
             "runs": {r.label: {"kind": r.controller.name, "gains": r.controller.gains(),
                                "gains_source": r.gains_source, "failed": r.failed,
                                "fail_time_s": r.fail_time, "metrics": dict(r.metrics),
                                "regime": dict(r.regime),
                                "seed_metrics": [dict(m) for m in r.seed_metrics[1:]],
                                "paper": dict(case.paper.get(r.label, {})),
                                "files": c.files[(case.id, r.label)]}
                      for r in study.runs if r.case.id == case.id}}
            for case in sc.cases],
        "answer": [dict(a) for a in c.answer],
        "departures": [dict(d) for d in c.departures],
        "guarantee": dict(c.guarantee) if c.guarantee else None,
        "tables": [t.to_dict() for t in (*c.tables, c.regime, c.effort, c.allm, c.gains, *c.ablation,
                                         *((c.sweep,) if c.sweep is not None else ()),
                                         claims_table(c.claims, study))],
        "ablations": ({**c.ablations.to_dict(), "gaps": [dict(g) for g in c.gaps]}
                      if c.ablations is not None else None),
        "claims": [claim.to_dict() for claim in c.claims],
        "robust_claims": [claim.to_dict() for claim in c.robust_claims],
        **({"robust": [{**oc.to_dict(), "files": (c.robust_files or {}).get(oc.case.id, {})} for oc in study.robust],
            "robust_tables": [t.to_dict() for t in c.robust]} if study.robust else {}),
        "notes": c.notes,
    }


def _build(study: Study, root: Path, extra: Mapping[str, Path] | None,
           progress: Callable[[int, int, str], None] | None = None, figs: _Figures | None = None
           ) -> dict[str, Any]:
    """Write every file of the report into ``root`` (a fresh folder).

    ``figs`` holds the figures already handed to workers while the study ran
    (default: none yet, drawn here); the remaining ones are submitted first so
    that the workers draw while this process writes the CSVs and tables.
    """
    from ehservo.study.ablation import (ablation_tables, gap_explanations, gaps_table, run_ablations,
                                        sweep_points, sweep_table)
    from ehservo.study.answer import answer, departures, guarantee_summary

    figs = figs if figs is not None else _Figures(root)
    figures, overviews = figs.submit_rest(study)
    interactive = figs.submit_interactive(study)
    ab = run_ablations(study)  # simulated while the workers draw
    sweep_rel = ""
    if ab.sweep:
        sweep_rel = "figures/surface-sweep.png"
        figs._submit(sweep_rel, draw_sweep, (sweep_points(ab), root / sweep_rel))
    files = _write_runs(study, root, figs)
    claims = check_claims(study)
    gaps = gap_explanations(ab, study)
    content = _Content(
        created=_dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        claims=claims, tables=paper_tables(study), effort=effort_table(study),
        regime=regime_table(study),
        allm=metrics_table(study), gains=gains_table(study), notes=report_notes(study),
        figures=figures, overviews=overviews, files=files, **_robust_content(study, root),
        ablations=ab, ablation=(*ablation_tables(ab, study), *([gaps_table(gaps, study)] if gaps else [])),
        gaps=gaps, sweep=sweep_table(ab) if ab.sweep else None,
        sweep_figure=sweep_rel, answer=answer(study, claims, ab), departures=departures(study, ab),
        guarantee=guarantee_summary(study), interactive=interactive)
    _write_inputs(study, root, extra)
    doc = _document(study, root, content)
    (root / "report.md").write_text(doc.render_md(), encoding="utf-8")
    report = _report_json(study, content)
    (root / "report.json").write_text(_dump(report), encoding="utf-8")
    figs.wait(progress)  # the HTML embeds the figures, static and interactive
    (root / "report.html").write_text(doc.render_html(study.scenarios.title), encoding="utf-8")
    shutil.rmtree(root / FRAGMENTS)
    return report


def _robust_content(study: Study, root: Path) -> dict[str, Any]:
    """The robust-tuning cases' tables and files (``robust/<case>/``), if the study has any."""
    if not study.robust:
        return {}
    from ehservo.study.robust_case import write_robust_files
    from ehservo.study.robust_claims import robust_claims
    from ehservo.study.tables import robust_tables

    return {"robust": robust_tables(study.robust), "robust_files": write_robust_files(study.robust, root),
            "robust_claims": tuple(robust_claims(study.robust))}


def write_report(study: Study, out: str | Path, *, extra: Mapping[str, Path] | None = None,
                 progress: Callable[[int, int, str], None] | None = None, jobs: int = 0,
                 pool: ReportWorkers | None = None) -> dict[str, Any]:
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
    jobs : int
        Worker processes drawing the figures and writing CSVs when idle (0: all in this
        process); ignored with ``pool``.
    pool : ReportWorkers, optional
        Workers, from :func:`ehservo.study.workers.report_workers`. Figures no worker
        has taken when the rest is written are drawn in this process.
    """
    with atomic.atomic_output(out, generator=GENERATOR, marker=MARKER) as tmp, \
            _workers(pool, jobs) as workers:
        report = _build(study, tmp, extra, progress, _Figures(tmp, workers))
    return report


def _workers(pool: ReportWorkers | None, jobs: int):
    """``pool`` itself (its owner stops it), else a new pool of ``jobs`` workers."""
    from contextlib import nullcontext

    return nullcontext(pool) if pool is not None else report_workers(jobs)


def build_report(study_run: Callable[..., Study], out: str | Path, *, extra: Mapping[str, Path] | None = None,
                 progress: Callable[[int, int, str], None] | None = None, jobs: int = 0,
                 pool: ReportWorkers | None = None) -> tuple[Study, dict[str, Any]]:
    """Run the study and write its report, drawing each case's figure as soon as its runs are done.

    ``study_run(on_run=...)`` runs the study (``ehservo.study.run.run_study``
    with its other arguments bound) and calls ``on_run`` with each run. The
    report folder is built as by :func:`write_report` (atomically; on any
    error, in the study too, nothing is left); ``jobs`` and ``pool`` as there.
    """
    with atomic.atomic_output(out, generator=GENERATOR, marker=MARKER) as tmp, \
            _workers(pool, jobs) as workers:
        figs = _Figures(tmp, workers)
        study = study_run(on_run=figs.add_run if workers is not None else None)
        report = _build(study, tmp, extra, progress, figs)
    return study, report
