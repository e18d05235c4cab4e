"""``ehservo tune``: GWO (or DE, random) tuning of a controller."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import UserError, app, option_value, path_option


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
@click.option("--scenarios", "scenario_set", type=click.Choice(["paper", "holdout"]), default="paper",
              show_default=True, help="Tuning runs: the paper's 20 mm step and sine, or the held-out "
                                      "25 mm step and 25 mm / 0.5 pi sine (none of the paper's cases).")
@click.option("--noise-seeds", help="Sensor-noise seeds, e.g. '11,12,13': every run once per seed, mean "
                                    "cost (default: seed 0).")
@click.option("--no-constraints", is_flag=True, help="Drop the controller's constraints (docs/tuning.md).")
@click.option("--params", type=path_option, help="TOML: [plant] parameters, optional [estimator], [daq].")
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
    scenario_set: str,
    noise_seeds: Optional[str],
    no_constraints: bool,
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

    from ehservo.sim.config import build_plant, read_params_file
    from ehservo.control import parse_gains
    from ehservo.model.registry import PLANTS
    from ehservo.optimize.tuning import (make_problem, plot_convergence, tunable_controllers, write_convergence_csv,
                                         write_tuned_toml)
    from ehservo.optimize.tuning import tune as run_tuning
    from ehservo.core.units import parse_time_option

    if controller not in tunable_controllers():
        raise UserError(f"--controller: no tuning problem for {controller!r}; known: {', '.join(tunable_controllers())}")
    if plant not in PLANTS:
        raise UserError(f"--plant: unknown plant {plant!r}; known: {', '.join(sorted(PLANTS))}")
    file = read_params_file(params) if params is not None else {}
    if file.get("controller") is not None:
        raise UserError(f"--params: {params} has a [controller] table; give fixed gains with --gains")
    try:
        fixed = parse_gains(gains) if gains else {}
    except ValueError as exc:
        raise UserError(f"--gains: {exc}") from None
    dur = option_value(parse_time_option, "--duration", duration) if duration else 10.0
    plant_obj = build_plant(plant, file.get("params"), file.get("bench"), source=f"--params: {params}")
    try:
        seeds = tuple(int(w) for w in noise_seeds.split(",")) if noise_seeds else ()
    except ValueError:
        raise UserError(f"--noise-seeds: must be integers separated by commas (got {noise_seeds!r})") from None
    from ehservo.optimize.tuning.problem import SCENARIO_SETS

    scen = SCENARIO_SETS[scenario_set](dur) if scenario_set != "paper" else None
    try:
        problem = make_problem(
            controller, plant_obj, duration=dur, index=index, overshoot_weight=overshoot_weight,
            tv_weight=tv_weight, fixed=fixed, estimator=file.get("estimator"), daq=file.get("daq"),
            scenarios=scen, noise_seeds=seeds, constraints=() if no_constraints else None,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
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
    if scenario_set != "paper":
        words += ["--scenarios", scenario_set]
    if noise_seeds:
        words += ["--noise-seeds", noise_seeds]
    if no_constraints:
        words.append("--no-constraints")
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
    import tomllib

    record = tomllib.loads(files[0].read_text(encoding="utf-8"))["tuning"]
    for con in record["constraints"]:
        state = "active" if con["active"] else ("satisfied" if con["satisfied"] else "VIOLATED")
        click.echo(f"constraint {con['name']}: {con['description']}: {state} (margin {con['margin']:.3g})")
    if record["on_bound"]:
        click.echo("on a bound of the search box: "
                   + ", ".join(f"{k} ({v})" for k, v in record["on_bound"].items()))
    click.echo(f"wrote {', '.join(str(p) for p in files)}")
    if plant != "linear3":
        click.echo(f"run it with: ehservo simulate --params {files[0]} --plant {plant}")
