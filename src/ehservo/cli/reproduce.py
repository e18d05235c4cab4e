"""``ehservo reproduce``: the paper's study as a report."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import UserError, app, path_option


@app.command()
@click.option("--scenarios", type=path_option,
              help="Scenario file (TOML; default: the paper's study, ehservo/study/data/paper.toml).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=Path("ehservo-report"),
              show_default=True, help="Report folder (replaces only a previous ehservo report).")
@click.option("--tuned", "tuned_files", type=path_option, multiple=True,
              help="Tuned gains (an 'ehservo tune' tuned.toml, or the packaged layout); repeatable, "
                   "later files win per controller kind.")
@click.option("--retune", is_flag=True, help="Rerun the recorded 'ehservo tune' commands first (slow).")
@click.option("--cases", help="Only these case ids, e.g. 'fig8a,fig8b'.")
@click.option("--quiet", is_flag=True, help="No progress bar (also off when stdout is not a terminal).")
def reproduce(scenarios: Optional[Path], out: Path, tuned_files: tuple[Path, ...], retune: bool,
              cases: Optional[str], quiet: bool) -> None:
    """Reproduce the paper's study (or a scenario file): report.md, report.html, figures, CSV, JSON."""
    import shlex
    import tempfile

    from ehservo.study.output import check_output_dir
    from ehservo.study.report import reproduce as run_reproduce
    from ehservo.study.run import scenario_tuned_gains
    from ehservo.study.scenarios import load_scenarios, load_tuned

    started = time.perf_counter()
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
    if cases:
        study = study.select([c.strip() for c in cases.split(",") if c.strip()])
    check_output_dir(out)
    if tuned_files:
        tuned: dict = {}
        for f in tuned_files:
            tuned.update(load_tuned(f))
        source = ", ".join(str(f) for f in tuned_files)
    else:
        tuned, source = scenario_tuned_gains(study)
    show = not quiet and sys.stdout.isatty()

    with tempfile.TemporaryDirectory(prefix="ehservo-retune-") as work:
        extra: dict[str, Path] = {}
        if retune:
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
                dest = Path(work) / kind
                click.echo(f"retuning {kind}: {command}")
                app.main(args=args[1:] + ["--out", str(dest)] + (["--quiet"] if not show else []),
                         prog_name="ehservo", standalone_mode=False)
                tuned[kind] = load_tuned(dest / "tuned.toml")[kind]
                extra[f"tuning/{kind}"] = dest
            source = f"retuned now ({', '.join(kinds)}), from the commands of {source}"

        if show:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                           TimeElapsedColumn())
            with bar:
                task = bar.add_task("reproducing", total=None)
                result, report = run_reproduce(
                    study, out, tuned=tuned, tuned_source=source, command=shlex.join(words), extra=extra,
                    progress=lambda done, total, what: bar.update(task, completed=done, total=total,
                                                                  description=what))
        else:
            result, report = run_reproduce(study, out, tuned=tuned, tuned_source=source,
                                           command=shlex.join(words), extra=extra)
    for claim in report["claims"]:
        click.echo(f"{claim['ours']['verdict']:>13} ({claim['ours']['score']}): {claim['statement']}")
    failed = [f"{r.case.id}/{r.label}" for r in result.runs if r.failed]
    if failed:
        click.echo(f"warning: {len(failed)} run(s) became non-finite: {', '.join(failed)}", err=True)
    click.echo(f"wrote {out / 'report.md'}, {out / 'report.html'} ({len(result.runs)} runs, "
               f"{len(result.scenarios.cases)} cases) in {time.perf_counter() - started:.1f} s")
