"""``ehservo reproduce``: the paper's study as a report."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import (UserError, app, compiling_notice, loop_cache_warm, out_option, path_option,
                                 processes_range)

GENERATOR = "ehservo reproduce"
#: the report's marker, ``ehservo.study.output.MARKER`` (here so the folder is checked before
#: numpy loads; tests/test_cli_hardening.py checks they agree)
REPORT_MARKER = ".ehservo-report"
#: without a terminal, a progress line at most this often [s]
_LINE_EVERY_S = 10.0


@app.command()
@click.option("--scenarios", type=path_option,
              help="Scenario file (TOML; default: the paper's study, ehservo/study/data/paper.toml).")
@click.option("--out", type=out_option, default="ehservo-report",
              show_default=True, help="Report folder (replaces only a previous ehservo report).")
@click.option("--tuned", "tuned_files", type=path_option, multiple=True,
              help="Tuned gains (an 'ehservo tune' tuned.toml, or the packaged layout); repeatable, "
                   "later files win per controller kind.")
@click.option("--retune", is_flag=True, help="Rerun the recorded 'ehservo tune' commands first (slow).")
@click.option("--cases", help="Only these case ids, e.g. 'fig8a,fig8b'.")
@click.option("--quiet", is_flag=True, help="No progress bar (also off when stdout is not a terminal).")
@click.option("--jobs", type=processes_range(0), default=None,
              help="Worker processes drawing the figures and writing the CSVs while the study runs (0: none) "
                   "[default: one per CPU beyond the first, at most 2].")
def reproduce(scenarios: Optional[Path], out: str, tuned_files: tuple[Path, ...], retune: bool,
              cases: Optional[str], quiet: bool, jobs: Optional[int]) -> None:
    """Reproduce the paper's study (or a scenario file): report.md, report.html, figures, CSV, JSON."""
    from ehservo.core.atomic import check_output_dir as check_out

    check_out(out, generator=GENERATOR, marker=REPORT_MARKER)
    wanted = None
    if cases is not None:
        wanted = [c.strip() for c in cases.split(",") if c.strip()]
        if not wanted:
            raise UserError(f"--cases: no case ids in {cases!r}; e.g. 'fig8a,fig8b'")

    from ehservo.study import workers as _workers

    started = time.perf_counter()
    # the workers start now, loading matplotlib while this process loads the simulation
    with _workers.report_workers(_workers.default_jobs() if jobs is None else jobs) as pool:
        _reproduce(scenarios, out, tuned_files, retune, cases, wanted, quiet, pool, started)


def _reproduce(scenarios: Optional[Path], out: str, tuned_files: tuple[Path, ...], retune: bool,
               cases: Optional[str], wanted: Optional[list[str]], quiet: bool, pool, started: float) -> None:
    import shlex
    import tempfile

    from ehservo.study.report import reproduce as run_reproduce
    from ehservo.study.run import scenario_tuned_gains
    from ehservo.study.scenarios import load_scenarios, load_tuned

    words = ["ehservo", "reproduce"]
    if scenarios is not None:
        words += ["--scenarios", str(scenarios)]
    words += [w for f in tuned_files for w in ("--tuned", str(f))]
    if retune:
        words.append("--retune")
    if cases:
        words += ["--cases", cases]
    words += ["--out", str(out)]

    study = load_scenarios(scenarios)
    if wanted is not None:
        study = study.select(wanted)
    _check_size(study, Path(out))
    if tuned_files:
        tuned: dict = {}
        for f in tuned_files:
            tuned.update(load_tuned(f))
        source = ", ".join(str(f) for f in tuned_files)
    else:
        tuned, source = scenario_tuned_gains(study)
    show = not quiet and sys.stdout.isatty()
    from ehservo.model.integrator import DEFAULT_METHOD
    from ehservo.sim.precompile import background, worth_starting

    entries = [("one", case.plant.loop_family(case.integrator or DEFAULT_METHOD), study.controllers[label].kind)
               for case in study.cases for label in case.controllers if label in study.controllers]
    compiling_notice(entries)
    # a cold cache: the bench's kernels compile in a second process meanwhile (ehservo.sim.precompile)
    child = background(worth_starting(family for kind, family, ctrl in set(entries)
                                      if not loop_cache_warm(kind, family, ctrl)))

    with child, tempfile.TemporaryDirectory(prefix="ehservo-retune-") as work:
        extra: dict[str, Path] = {}
        if retune:
            tuned, source, extra = _retune(study, tuned, source, Path(work), show=show)

        if show:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                           TimeElapsedColumn())
            with bar:
                task = bar.add_task("reproducing", total=None)
                result, report = run_reproduce(
                    study, out, tuned=tuned, tuned_source=source, command=shlex.join(words), extra=extra,
                    pool=pool, progress=lambda done, total, what: bar.update(task, completed=done, total=total,
                                                                  description=what))
        else:
            result, report = run_reproduce(study, out, tuned=tuned, tuned_source=source,
                                           command=shlex.join(words), extra=extra, pool=pool,
                                           progress=None if quiet else _progress_lines())
    for item in report.get("answer", []):
        click.echo(f"{item['question']} {item['verdict']}")
    for claim in (*report["claims"], *report.get("robust_claims", [])):
        click.echo(f"{claim['ours']['verdict']:>13} ({claim['ours']['score']}): {claim['statement']}")
    failed = [f"{r.case.id}/{r.label}" for r in result.runs if r.failed]
    if failed:
        from ehservo.core.warn import warn

        warn(f"{len(failed)} run(s) became non-finite: {', '.join(failed)}")
    click.echo(f"wrote {Path(out) / 'report.md'}, {Path(out) / 'report.html'} ({len(result.runs)} runs, "
               f"{len(result.scenarios.cases)} cases) in {time.perf_counter() - started:.1f} s")


def _retune(study, tuned: dict, source: str, work: Path, *, show: bool):
    """Rerun the recorded ``ehservo tune`` command of every controller kind into ``work``."""
    import shlex

    from ehservo.study.scenarios import load_tuned

    extra: dict[str, Path] = {}
    kinds = sorted({spec.kind for spec in study.controllers.values()})
    for kind in kinds:
        entry = tuned.get(kind)
        command = entry.tuning.get("command") if entry is not None else None
        if not command:
            raise UserError(f"--retune: no recorded 'ehservo tune' command for {kind!r} "
                            f"(tuned gains: {source})")
        args = shlex.split(command)
        if args[:2] != ["ehservo", "tune"]:
            raise UserError(f"--retune: {entry.source}: {kind}.tuning.command: "
                            f"not an 'ehservo tune' command: {command!r}")
        dest = work / kind
        click.echo(f"retuning {kind}: {command}")
        app.main(args=args[1:] + ["--out", str(dest)] + (["--quiet"] if not show else []),
                 prog_name="ehservo", standalone_mode=False)
        tuned[kind] = load_tuned(dest / "tuned.toml")[kind]
        extra[f"tuning/{kind}"] = dest
    return tuned, f"retuned now ({', '.join(kinds)}), from the commands of {source}", extra


def _check_size(study, out: Path) -> None:
    """Refuse, before anything runs, a case too large for memory or its CSVs for the disk."""
    from ehservo.core.budget import RunSize, check_csv_size, check_run_size

    total = 0
    for case in study.cases:
        size = check_run_size(case.duration, case.ts, batch=1, states=case.plant.n_states, signals=4)
        if size is not None:
            total += size.csv_bytes * len(case.controllers)
    check_csv_size(RunSize(samples=0, batch=1, columns=0, memory_bytes=0, csv_bytes=total), out.parent)


def _progress_lines():
    """Progress for logs (stdout not a terminal): a line on stderr at most every few seconds."""
    last = [float("-inf")]

    def report(done: int, total: int, what: str) -> None:
        now = time.perf_counter()
        if now - last[0] >= _LINE_EVERY_S or done == total:
            last[0] = now
            click.echo(f"reproducing: {done}/{total} {what}", err=True)

    return report
