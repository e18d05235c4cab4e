"""A warm ``ehservo reproduce`` (numba cache filled): the command's wall time and where it goes.

Three parts:

1. the command itself, ``ehservo reproduce --quiet --out DIR --jobs J`` in a
   new process, for J = 0 (everything in one process) and the default (figure
   workers), ``--repeat`` times each: median and range of the wall time, and
   the CPU time of the process and its workers;
2. the split of the work, each step alone in this process (so the sum is the
   one-process time, before any overlap): imports, simulation, CSV files,
   figures, other (claims, tables, JSON, markdown, HTML);
3. the timeline of one report with the default figure workers, in this process
   (what ``ehservo reproduce`` does after its imports): when the simulation,
   the CSV files and the tables end, how long this process then draws figures
   no worker has started and waits for the workers.

Issue 15's target: a warm ``reproduce`` under 5 s on 2 cores on a quiet machine.
The load average is printed before and after; the machine should be idle.

Usage::

    python benchmarks/bench_reproduce.py [--repeat 5] [--scenarios FILE]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _command(args: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + system, with the workers) time of one ``ehservo`` run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "ehservo.cli", *args], capture_output=True, text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"ehservo {' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


class _Clock:
    def __init__(self) -> None:
        self.rows: list[tuple[str, float, float]] = []

    def __call__(self, name: str):
        clock = self

        class _Step:
            def __enter__(self):
                self.wall, self.cpu = time.perf_counter(), time.process_time()

            def __exit__(self, *exc):
                clock.rows.append((name, time.perf_counter() - self.wall, time.process_time() - self.cpu))

        return _Step()


def _split(scenarios: str | None, root: Path) -> None:
    """Each step of the report alone, in this process."""
    clock = _Clock()
    with clock("imports"):
        from ehservo.study import output
        from ehservo.study import figures  # noqa: F401
        from ehservo.study.run import run_study, scenario_tuned_gains
        from ehservo.study.scenarios import load_scenarios
        import matplotlib.backends.backend_agg  # noqa: F401  (what the first figure would load)
    study_set = load_scenarios(Path(scenarios) if scenarios else None)
    tuned, source = scenario_tuned_gains(study_set)
    with clock("simulation"):
        study = run_study(study_set, tuned, tuned_source=source)
    root.mkdir()
    with clock("CSV files (timeseries.csv)"):
        from ehservo.sim.timeseries import write_timeseries_csv

        for i, run in enumerate(study.runs):
            write_timeseries_csv(run.result, root / f"{i}.csv")
    figs = output._Figures(root)
    figs.submit_rest(study)
    with clock(f"figures ({len(figs._jobs)}, matplotlib)"):
        figs.wait()
    with clock("other (claims, tables, JSON, markdown, HTML)"):
        content_root = root / "report"
        content_root.mkdir()
        shutil.copytree(root / "figures", content_root / "figures")
        _other(output, study, content_root)
    total_wall = sum(r[1] for r in clock.rows)
    total_cpu = sum(r[2] for r in clock.rows)
    print(f"\nsplit, one process (load {_load()}):")
    for name, wall, cpu in clock.rows:
        print(f"  {name:<46} {wall:6.2f} s wall {cpu:6.2f} s CPU")
    print(f"  {'sum':<46} {total_wall:6.2f} s wall {total_cpu:6.2f} s CPU")


def _other(output, study, root: Path) -> None:
    """What ``_build`` does besides the runs' files and the figures."""
    import datetime as _dt

    from ehservo.study.claims import check_claims
    from ehservo.study import tables

    sc = study.scenarios
    figures = {c.id: f"figures/{c.id}.png" for c in sc.cases}
    overviews = {s: f"figures/overview-{s}.png" for s in ("simulation", "bench")
                 if any(c.study == s for c in sc.cases)}
    files = {(r.case.id, r.label): {"timeseries": "t", "metrics": "m", "run": "r"} for r in study.runs}
    for r in study.runs:  # metrics.json and run.json, as _write_runs
        (root / f"{r.case.id}-{r.label}.json").write_text(output._dump(dict(r.metrics)) + output._dump(
            dict(r.result.config)), encoding="utf-8")
    content = output._Content(
        created=_dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        claims=check_claims(study), tables=tables.paper_tables(study), effort=tables.effort_table(study),
        regime=tables.regime_table(study), allm=tables.metrics_table(study), gains=tables.gains_table(study),
        notes=tables.report_notes(study), figures=figures, overviews=overviews, files=files)
    output._write_inputs(study, root, None)
    doc = output._document(study, root, content)
    (root / "report.md").write_text(doc.render_md(), encoding="utf-8")
    (root / "report.html").write_text(doc.render_html(sc.title), encoding="utf-8")
    (root / "report.json").write_text(output._dump(output._report_json(study, content)), encoding="utf-8")


def _timeline(scenarios: str | None, out: Path, jobs: int) -> None:
    """One report with ``jobs`` figure workers, timed step by step (the steps overlap the workers)."""
    from ehservo.study import output
    from ehservo.study.workers import report_workers
    from ehservo.study.report import reproduce
    from ehservo.study.scenarios import load_scenarios

    study_set = load_scenarios(Path(scenarios) if scenarios else None)
    n_runs = sum(len(c.controllers) for c in study_set.cases)
    marks: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                marks[name] = marks.get(name, 0.0) + time.perf_counter() - start
        return wrapper

    def progress(done, total, what):
        if done == n_runs:
            marks["simulation ends at"] = time.perf_counter() - start

    originals = (output._write_runs, output._Figures.wait, output._Figures.__dict__["_run_here"])
    output._write_runs = timed("CSV + metrics/run JSON", output._write_runs)
    output._Figures.wait = timed("drawing left-over figures here + waiting for the workers", output._Figures.wait)
    output._Figures._run_here = staticmethod(timed("  of which drawing here", originals[2].__func__))
    try:
        start = time.perf_counter()
        with report_workers(jobs) as pool:
            marks["workers started"] = time.perf_counter() - start
            reproduce(study_set, out, pool=pool, progress=progress)
        total = time.perf_counter() - start
    finally:
        output._write_runs, output._Figures.wait, output._Figures._run_here = originals
    print(f"\ntimeline with --jobs {jobs}, in this process after its imports (load {_load()}):")
    for name in ("workers started", "simulation ends at", "CSV + metrics/run JSON",
                 "drawing left-over figures here + waiting for the workers", "  of which drawing here"):
        print(f"  {name:<62} {marks.get(name, 0.0):6.2f} s")
    print(f"  {'total (the command adds its imports, see the split)':<62} {total:6.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenarios", help="scenario file (default: the paper's study)")
    opts = parser.parse_args()
    from ehservo.study.workers import default_jobs

    extra = ["--scenarios", opts.scenarios] if opts.scenarios else []
    print(f"{sys.executable} -m ehservo.cli reproduce --quiet --out DIR{' ' + ' '.join(extra) if extra else ''}; "
          f"{os.cpu_count()} CPUs; default --jobs {default_jobs()}; load average {_load()}")
    with tempfile.TemporaryDirectory() as tmp:
        _command(["reproduce", "--quiet", "--out", f"{tmp}/warm", *extra])  # fill the numba cache
        for jobs in (0, default_jobs()):
            runs = [_command(["reproduce", "--quiet", "--out", f"{tmp}/r{jobs}", "--jobs", str(jobs), *extra])
                    for _ in range(opts.repeat)]
            walls = [w for w, _ in runs]
            print(f"  --jobs {jobs}: median {statistics.median(walls):5.2f} s wall (min {min(walls):5.2f}, "
                  f"max {max(walls):5.2f}), {statistics.median(c for _, c in runs):5.2f} s CPU   "
                  f"[load {_load()}]")
        _split(opts.scenarios, Path(tmp) / "split")
        _timeline(opts.scenarios, Path(tmp) / "timeline", default_jobs())


if __name__ == "__main__":
    main()
