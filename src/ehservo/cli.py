"""The ``ehservo`` command line: thin wrappers that parse, validate, call and write.

Every user error (unknown plant, unit-less length, bad parameter file ...) is
printed as one line ``error: ...`` on stderr with exit status 2.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Optional

# Before numpy loads: on a busy 2-core machine OpenBLAS's threads (woken by each
# small LAPACK call: ZOH expm, Lyapunov solves, observer design) compete with the
# numba loop, up to 4x slower cost evaluations (benchmarks/bench_tuning.py); one
# BLAS thread avoids that for every command. The user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click  # noqa: E402


class UserError(Exception):
    """An error in what the user asked for (reported in one line, exit 2)."""


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ehservo")
def app() -> None:
    """ehservo: design, tune and verify position controllers (SMC, DSVSC, PID) for
    electro-hydraulic valve-controlled cylinders."""


_path = click.Path(path_type=Path, dir_okay=False)


@app.command()
@click.option("--plant", help="Plant model: linear3 (default), linear5, bench.")
@click.option("--controller", help="pid (default), smc, stsmc, ismc, tsmc, dsvsc; or the one in --params.")
@click.option("--gains", help="Controller gains, e.g. 'kp=5,ki=0.5'.")
@click.option("--tuned", is_flag=True,
              help="Start from the GWO-tuned gains shipped with ehservo (smc, dsvsc; tuned on the bench).")
@click.option("--reference", help="'step:final=20mm,at=1s' (default) or 'sine:amp=20mm,omega=0.4pi'.")
@click.option("--duration", help="Run length: seconds, or with a unit (default 10).")
@click.option("--ts", help="Controller period: seconds, or with a unit (default 1ms).")
@click.option("--estimator", help="State source: full, fd, observer, levant (default: the plant's own; observer on the bench).")
@click.option("--substeps", type=int, help="Integrator sub-steps per period (nonlinear plants).")
@click.option("--seed", type=int, help="Seed of the sensor noise (default 0).")
@click.option("--load", help="External load force on the bench: '500N', 'step:final=1kN,at=2s', 'sine:amp=200N,omega=2pi'.")
@click.option("--params", type=_path, help="TOML: [plant] parameters, optional [controller], [estimator], [daq], [bench].")
@click.option("--config", type=_path, help="Repeat a run from its run.json (other options override it).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=Path("ehservo-run"),
              show_default=True, help="Output folder.")
def simulate(
    plant: Optional[str],
    controller: Optional[str],
    gains: Optional[str],
    tuned: bool,
    reference: Optional[str],
    duration: Optional[str],
    ts: Optional[str],
    estimator: Optional[str],
    substeps: Optional[int],
    seed: Optional[int],
    load: Optional[str],
    params: Optional[Path],
    config: Optional[Path],
    out: Path,
) -> None:
    """Simulate one closed loop; write timeseries.csv, metrics.json, run.json, response.png."""
    from .config import RunSpec, build_plant, read_params_file, read_run_json
    from .controllers import CONTROLLERS, make_controller, parse_gains
    from .estimators import make_estimator
    from .plants import PLANTS
    from .signals import parse_load, parse_reference
    from .units import parse_time_option

    base = read_run_json(config) if config is not None else None
    file = read_params_file(params) if params is not None else {}

    plant_name = plant or (base.plant.name if base else "linear3")
    if plant_name not in PLANTS:
        raise UserError(f"--plant: unknown plant {plant_name!r}; known: {', '.join(sorted(PLANTS))}")
    plant_params = file.get("params") or (base.plant.params if base else None)
    plant_obj = build_plant(plant_name, plant_params, file.get("bench"), source=f"--params: {params}")
    if (base is not None and plant is None and plant_params is base.plant.params
            and file.get("bench") is None):
        plant_obj = base.plant  # keep plant options stored in run.json

    file_ctrl = file.get("controller")
    ctrl_name = controller or (file_ctrl.name if file_ctrl else None) or (
        base.controller.name if base else "pid")
    if ctrl_name not in CONTROLLERS:
        raise UserError(
            f"--controller: unknown controller {ctrl_name!r}; known: {', '.join(sorted(CONTROLLERS))}"
        )
    if file_ctrl is not None and file_ctrl.name != ctrl_name:
        raise UserError(f"--params: {params} holds gains for {file_ctrl.name!r}, not {ctrl_name!r}")
    start = file_ctrl or (base.controller if base and base.controller.name == ctrl_name else None)
    merged = dict(start.gains()) if start is not None else {}
    if tuned:
        from .scenarios import load_tuned

        if file_ctrl is not None:
            raise UserError(f"--tuned: {params} already holds gains for {file_ctrl.name!r}; give one or the other")
        shipped = load_tuned()
        if ctrl_name not in shipped:
            raise UserError(
                f"--tuned: no shipped tuned gains for {ctrl_name!r}; shipped: {', '.join(sorted(shipped)) or 'none'}"
            )
        merged = dict(shipped[ctrl_name].gains)
    if gains:
        try:
            merged.update(parse_gains(gains))
        except ValueError as exc:
            raise UserError(f"--gains: {exc}") from None
    ctrl_obj = make_controller(ctrl_name, merged)

    ref = _option(parse_reference, "--reference", reference) if reference else (
        base.reference if base else parse_reference("step:final=20mm,at=1s"))
    dur = _option(parse_time_option, "--duration", duration) if duration else (
        base.duration if base else 10.0)
    period = _option(parse_time_option, "--ts", ts) if ts else (base.ts if base else 1e-3)
    if estimator:
        est = _option(make_estimator, "--estimator", estimator)
    else:
        est = file.get("estimator") or (base.estimator if base else None) or plant_obj.default_estimator()
    daq = file.get("daq") or (base.daq if base else None) or plant_obj.default_daq()
    spec = RunSpec(
        plant=plant_obj,
        controller=ctrl_obj,
        reference=ref,
        duration=dur,
        ts=period,
        substeps=substeps if substeps is not None else (base.substeps if base else None),
        estimator=est,
        daq=daq,
        model=base.model if base else None,
        seed=seed if seed is not None else (base.seed if base else 0),
        load=_option(parse_load, "--load", load) if load else (base.load if base else None),
    )
    result = spec.run()
    files = result.write(out)
    metrics = result.metrics()
    shown = ", ".join(
        f"{k}={v:.4g}" for k, v in metrics.items()
        if v is not None and k in ("overshoot_pct", "settling_time_s", "amplitude_attenuation_pct",
                                   "phase_lag_deg", "rmse_m", "control_total_variation_v")
    )
    click.echo(f"{ctrl_name} on {plant_name}, {ref.spec()}: {shown}")
    click.echo(f"wrote {', '.join(str(p) for p in files.values())}")


@app.command()
@click.option("--controller", required=True, help="Controller to tune: smc, dsvsc, pid, stsmc, ismc, tsmc.")
@click.option("--plant", default="linear3", show_default=True, help="Plant simulated: linear3, linear5, bench.")
@click.option("--agents", type=click.IntRange(min=1), default=30, show_default=True,
              help="Population size (wolves).")
@click.option("--iterations", type=click.IntRange(min=1), default=100, show_default=True,
              help="Iterations; the budget is agents x iterations candidates.")
@click.option("--seed", type=click.IntRange(min=0), default=1, show_default=True, help="Optimizer seed.")
@click.option("--method", type=click.Choice(["gwo", "de", "random"]), default="gwo", show_default=True,
              help="Optimizer: Grey Wolf, scipy differential evolution, random search.")
@click.option("--cost", "index", type=click.Choice(["iae", "itae"]), default="iae", show_default=True,
              help="Tracking-error index summed over the scenarios.")
@click.option("--duration", help="Length of each scenario run: seconds, or with a unit (default 10 s).")
@click.option("--overshoot-weight", type=float, default=0.0, show_default=True,
              help="Weight of the step overshoot [m] in the cost.")
@click.option("--tv-weight", type=float, default=0.0, show_default=True,
              help="Weight of the control total variation [V] in the cost.")
@click.option("--gains", help="Fixed (not tuned) gains, e.g. 'switching=sat'.")
@click.option("--params", type=_path, help="TOML: [plant] parameters, optional [estimator], [daq].")
@click.option("--quiet", is_flag=True, help="No progress bar (also off when stdout is not a terminal).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=Path("ehservo-tune"),
              show_default=True, help="Output folder.")
def tune(
    controller: str,
    plant: str,
    agents: int,
    iterations: int,
    seed: int,
    method: str,
    index: str,
    duration: Optional[str],
    overshoot_weight: float,
    tv_weight: float,
    gains: Optional[str],
    params: Optional[Path],
    quiet: bool,
    out: Path,
) -> None:
    """Tune a controller by simulation; write tuned.toml, convergence.csv, convergence.png.

    The cost is the IAE (or ITAE) summed over the paper's 20 mm step and
    20 mm / 0.4 pi rad/s sine; run the result with
    'ehservo simulate --params DIR/tuned.toml'.
    """
    import shlex

    from .config import build_plant, read_params_file
    from .controllers import parse_gains
    from .plants import PLANTS
    from .tuning import PROBLEMS, make_problem, plot_convergence, write_convergence_csv, write_tuned_toml
    from .tuning import tune as run_tuning
    from .units import parse_time_option

    if controller not in PROBLEMS:
        raise UserError(f"--controller: no tuning problem for {controller!r}; known: {', '.join(sorted(PROBLEMS))}")
    if plant not in PLANTS:
        raise UserError(f"--plant: unknown plant {plant!r}; known: {', '.join(sorted(PLANTS))}")
    file = read_params_file(params) if params is not None else {}
    if file.get("controller") is not None:
        raise UserError(f"--params: {params} has a [controller] table; give fixed gains with --gains")
    try:
        fixed = parse_gains(gains) if gains else {}
    except ValueError as exc:
        raise UserError(f"--gains: {exc}") from None
    dur = _option(parse_time_option, "--duration", duration) if duration else 10.0
    plant_obj = build_plant(plant, file.get("params"), file.get("bench"), source=f"--params: {params}")
    problem = make_problem(
        controller, plant_obj, duration=dur, index=index, overshoot_weight=overshoot_weight,
        tv_weight=tv_weight, fixed=fixed, estimator=file.get("estimator"), daq=file.get("daq"),
    )
    problem.default_controller()  # invalid fixed gains fail here, before the run

    words = ["ehservo", "tune", "--controller", controller, "--plant", plant, "--agents", str(agents),
             "--iterations", str(iterations), "--seed", str(seed), "--method", method, "--cost", index]
    if duration:
        words += ["--duration", duration]
    if overshoot_weight:
        words += ["--overshoot-weight", repr(overshoot_weight)]
    if tv_weight:
        words += ["--tv-weight", repr(tv_weight)]
    if gains:
        words += ["--gains", gains]
    if params is not None:
        words += ["--params", str(params)]
    command = shlex.join(words)

    show = not quiet and sys.stdout.isatty()
    if show:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("best cost {task.fields[best]}"), TimeElapsedColumn())
        with bar:
            task = bar.add_task(f"{method} {controller}/{plant}", total=iterations, best="-")
            result = run_tuning(
                problem, method, n_agents=agents, n_iter=iterations, rng=seed,
                callback=lambda p: bar.update(task, completed=p.nit, best=f"{p.cost:.6g}"),
            )
    else:
        result = run_tuning(problem, method, n_agents=agents, n_iter=iterations, rng=seed)
    if result.controller is None:
        raise UserError(f"tune: {result.message} (every candidate was infeasible or unstable)")
    default_cost = float(problem.evaluate([problem.default_controller()]).total[0])

    out.mkdir(parents=True, exist_ok=True)
    files = [
        write_tuned_toml(result, out / "tuned.toml", command=command),
        write_convergence_csv(result, out / "convergence.csv"),
        out / "convergence.png",
    ]
    plot_convergence(result, files[2], title=f"{method}: {controller} on {plant}, {index.upper()}")
    shown = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                      for k, v in result.gains().items())
    unit = "m s" if index == "iae" else "m s^2"
    click.echo(f"{controller} on {plant}, {method} {agents}x{iterations}, seed {seed}: "
               f"{index} cost {result.cost:.6g} {unit} (hand-set defaults {default_cost:.6g}), "
               f"{result.nfev} candidates in {result.wall_time:.1f} s")
    click.echo(f"gains: {shown}")
    click.echo(f"wrote {', '.join(str(p) for p in files)}")
    if plant != "linear3":
        click.echo(f"run it with: ehservo simulate --params {files[0]} --plant {plant}")


@app.command()
@click.option("--scenarios", type=_path,
              help="Scenario file (TOML; default: the paper's study, ehservo/data/paper.toml).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=Path("ehservo-report"),
              show_default=True, help="Report folder (replaces only a previous ehservo report).")
@click.option("--tuned", "tuned_files", type=_path, multiple=True,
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
    import time

    from .report import check_output_dir, scenario_tuned_gains
    from .report import reproduce as run_reproduce
    from .scenarios import load_scenarios, load_tuned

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


def _option(parse, option: str, text: str):
    """Parse an option value, naming the option in the error."""
    try:
        return parse(text)
    except ValueError as exc:
        raise UserError(f"{option}: {exc}") from None


def main(argv: list[str] | None = None) -> None:
    """Console entry point: run the app, turning user errors into one line and exit 2."""
    from .simulation import SimulationError

    try:
        code = app.main(args=argv, prog_name="ehservo", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        sys.exit(130)
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else "usage: ehservo COMMAND [OPTIONS]")
        sys.exit(0)
    except click.exceptions.UsageError as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(2)
    except (UserError, ValueError, SimulationError) as exc:
        click.echo(f"error: {' '.join(str(exc).split())}", err=True)
        sys.exit(2)
    except OSError as exc:
        click.echo(f"error: {exc.filename or ''}: {exc.strerror or exc}".replace("error: : ", "error: "), err=True)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
