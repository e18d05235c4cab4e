"""``ehservo tune``: GWO (or DE, random) tuning of a controller."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import (
    count_range, processes_range,
    CONTROLLER_NAMES, DEADBAND_HELP, INTEGRAL_HELP, PLANT_NAMES, UserError, app, check_name, compiling_notice,
    fmu_plant, gains_text, is_fmu_plant, option_value, out_option, parse_deadband_option, parse_integral_option,
    path_option, resolve_actuator,
)

GENERATOR = "ehservo tune"


@app.command()
@click.option("--controller", required=True, help="Controller to tune: smc, dsvsc, pid, stsmc, ismc, tsmc.")
@click.option("--plant", help="Plant simulated: linear3, linear5, bench, fmu:PATH.fmu (runs one after the other) "
                             "(default: the one --params was tuned on, bench when --params has a [bench] table, "
                             "else linear3).")
@click.option("--fmu-io", help="With --plant fmu:PATH: 'u=NAME,y=NAME' (default u=u,y=x_pos).")
@click.option("--agents", type=count_range("agents"), default=30, show_default=True,
              help="Population size (wolves).")
@click.option("--iterations", type=count_range("iterations"), default=100, show_default=True,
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
@click.option("--params", type=path_option,
              help="TOML: [plant] parameters, optional [bench], [estimator], [daq], [simulation] substeps, "
                   "[actuator], [uncertainty] (all kept in tuned.toml).")
@click.option("--vary", help="Robust tuning over sampled plants, e.g. 'beta_e=±30%,mt=20..60kg', or '@FILE' "
                             "(an [uncertainty] table, e.g. identify's uncertainty.toml) (docs/robustness.md).")
@click.option("--uncertainty", "uncertainty_file", type=path_option,
              help="TOML holding an [uncertainty] table, the same as --vary @FILE.")
@click.option("--deadband-inverse", "deadband", help=DEADBAND_HELP)
@click.option("--integral", help=INTEGRAL_HELP)
@click.option("--robust-samples", type=count_range("robust_samples"), default=32, show_default=True,
              help="Sampled plants of the robust cost (with --vary).")
@click.option("--robust-stat", type=click.Choice(["mean", "p95", "max"]), default="mean", show_default=True,
              help="Statistic of the cost over the sampled plants (with --vary).")
@click.option("--robust-seed", type=click.IntRange(min=0), default=1, show_default=True,
              help="Seed of the sampled plants (with --vary).")
@click.option("--start", type=path_option,
              help="GWO: one wolf of the first pack at the tuned point of this tuned.toml (an 'ehservo tune' "
                   "output or the packaged layout, the base gains of --controller), the others uniform.")
@click.option("--start-spread", type=click.FloatRange(min=0.0, min_open=True),
              help="With --start: the other wolves normal around the start point with this standard deviation "
                   "in the unit box [-1, 1] (a local refinement; default: uniform in the box).")
@click.option("--workers", type=processes_range(1), help="Local Dask workers of robust tuning (default: cores).")
@click.option("--scheduler", help="Robust tuning on an existing Dask cluster: tcp://HOST:PORT.")
@click.option("--quiet", is_flag=True, help="No progress bar (also off when stdout is not a terminal).")
@click.option("--out", type=out_option, default="ehservo-tune", show_default=True,
              help="Output folder (replaces only a previous 'ehservo tune' output).")
def tune(
    controller: str,
    plant: Optional[str],
    fmu_io: Optional[str],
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
    vary: Optional[str],
    uncertainty_file: Optional[Path],
    deadband: Optional[str],
    integral: Optional[str],
    robust_samples: int,
    robust_stat: str,
    robust_seed: int,
    start: Optional[Path],
    start_spread: Optional[float],
    workers: Optional[int],
    scheduler: Optional[str],
    quiet: bool,
    out: str,
) -> None:
    """Tune a controller by simulation; write tuned.toml, convergence.csv, convergence.png.

    The cost is the IAE (or ITAE) summed over the paper's 20 mm step and
    20 mm / 0.4 pi rad/s sine; run the result with
    'ehservo simulate --params DIR/tuned.toml'.
    """
    from ehservo.core.atomic import check_output_dir
    from ehservo.core.units import parse_time_option

    # ---- checks that need no numerical library
    check_output_dir(out, generator=GENERATOR)
    check_name("--controller", controller, CONTROLLER_NAMES, "controller")
    if fmu_io is not None and not is_fmu_plant(plant):
        raise UserError("--fmu-io: only with --plant fmu:PATH.fmu")
    if is_fmu_plant(plant):
        if vary is not None:
            raise UserError("--vary: robust tuning samples ehservo's own plants, not an FMU")
    else:
        if plant is not None:
            check_name("--plant", plant, PLANT_NAMES, "plant")
        from ehservo.cli._common import plant_from_file

        plant = plant_from_file(plant, params)
    if gains is not None:
        gains_text("--gains", gains)
    dur = option_value(lambda s: parse_time_option(s, name="--duration"), "--duration", duration) \
        if duration is not None else 10.0

    if noise_seeds is not None and not noise_seeds.strip():
        raise UserError("--noise-seeds: empty; give seeds such as '11,12,13' or leave the option out (seed 0)")
    try:
        seeds = tuple(int(w) for w in noise_seeds.split(",")) if noise_seeds else ()
    except ValueError:
        raise UserError(f"--noise-seeds: must be integers separated by commas (got {noise_seeds!r})") from None
    if any(x < 0 for x in seeds) or len(set(seeds)) != len(seeds):
        raise UserError(f"--noise-seeds: must be distinct integers >= 0 (got {noise_seeds!r})")
    from ehservo.core.budget import COUNT_LIMITS, check_count

    check_count("--noise-seeds", len(seeds), COUNT_LIMITS["noise_seeds"], "seeds")
    _robust_options_need_vary(click.get_current_context(), vary or uncertainty_file, params)
    if start is not None and method != "gwo":
        raise UserError(f"--start: only for --method gwo (got {method})")
    if start_spread is not None and start is None:
        raise UserError("--start-spread: needs --start")
    stage_options = (parse_deadband_option(deadband) if deadband is not None else None, deadband is not None,
                     parse_integral_option(integral) if integral is not None else None, integral is not None)
    extra = {"scenario_set": scenario_set, "noise_seeds": seeds, "constraints": () if no_constraints else None,
             "stage_options": stage_options, "fmu": fmu_plant(plant, fmu_io) if is_fmu_plant(plant) else None}
    problem, default_ctrl = _problem(controller, plant, dur, index, overshoot_weight, tv_weight, gains, params,
                                     agents, **extra)
    init = _start_pack(start, controller, problem, agents, seed, start_spread) if start is not None else None
    from ehservo.cli.robustness import robust_tuning_problem  # --vary: the robust cost, on Dask
    from ehservo.sim.config import read_params_file

    file = read_params_file(params) if params is not None else {}
    problem = click.get_current_context().with_resource(robust_tuning_problem(
        problem, vary=vary, file=file, params_file=params, uncertainty_file=uncertainty_file,
        samples=robust_samples, stat=robust_stat, seed=robust_seed, workers=workers, scheduler=scheduler))
    words = ["ehservo", "tune", "--controller", controller, "--plant", plant, "--agents", str(agents),
             "--iterations", str(iterations), "--seed", str(seed), "--method", method, "--cost", index]
    for flag, value in (("--duration", duration), ("--overshoot-weight", overshoot_weight and repr(overshoot_weight)),
                        ("--tv-weight", tv_weight and repr(tv_weight)), ("--gains", gains),
                        ("--scenarios", scenario_set if scenario_set != "paper" else None),
                        ("--noise-seeds", noise_seeds), ("--params", params and str(params)),
                        ("--uncertainty", uncertainty_file and str(uncertainty_file)),
                        ("--deadband-inverse", deadband), ("--integral", integral),
                        ("--start", start and str(start)), ("--start-spread", start_spread and repr(start_spread))):
        if value:
            words += [flag, value]
    if no_constraints:
        words.append("--no-constraints")
    if hasattr(problem, "sampled"):  # robust tuning (--vary or the [uncertainty] table of --params)
        words += (["--vary", vary] if vary else []) + [
            "--robust-samples", str(robust_samples), "--robust-stat", robust_stat, "--robust-seed", str(robust_seed)]
        click.echo(f"robust cost: {robust_stat} over {len(problem.sampled)} sampled plants (nominal design model)")

    result = _search(problem, method, agents, iterations, seed, show=not quiet and sys.stdout.isatty(), init=init)
    default_cost = float(problem.evaluate([default_ctrl]).total[0])
    envelope = file.get("envelope")
    _write_and_say(result, out, words, method, controller, plant, index, agents, iterations, seed, default_cost,
                   carry={"uncertainty": file.get("uncertainty"),
                          "envelope": envelope.to_dict() if envelope is not None else None})
    if envelope is not None:
        from ehservo.core.warn import warn

        for message in tuned_envelope_messages(result, envelope):
            warn(message)


def tuned_envelope_messages(result, envelope) -> list[str]:
    """Warnings for the tuned controller's runs of the cost (nominal plant, first noise seed)
    that leave the identification's ``envelope`` (``ehservo.sim.envelope``)."""
    from ehservo.sim.envelope import messages, run_excess
    from ehservo.sim.simulation import simulate

    problem = result.problem
    if result.controller is None or not hasattr(problem, "scenarios") or \
            not hasattr(getattr(problem, "plant", None), "state_names"):
        return []
    out = []
    for scen in problem.scenarios:
        try:
            run = simulate(problem.plant, result.controller, scen.reference, duration=scen.duration, ts=problem.ts,
                           integrator=problem.integrator_used, estimator=problem.estimator, daq=problem.daq,
                           model=problem.model, rng=int(problem.seeds[0]), u_limit=problem.u_limit,
                           actuator=problem.actuator)
        except Exception:  # noqa: BLE001 - a failed run is reported by the cost, not here
            continue
        out += messages(run_excess(envelope, run), what=f"the tuned {problem.controller} on scenario {scen.name}")
    return out


def _robust_options_need_vary(ctx: click.Context, vary: Optional[str], params: Optional[Path]) -> None:
    """``--robust-samples/--robust-stat/--robust-seed`` given without anything to vary: an error, not ignored."""
    from click.core import ParameterSource

    given = [f"--{name.replace('_', '-')}" for name in ("robust_samples", "robust_stat", "robust_seed")
             if ctx.get_parameter_source(name) not in (ParameterSource.DEFAULT, None)]
    if not given or vary:
        return
    if params is not None:
        from ehservo.sim.config import read_params_file

        if read_params_file(params).get("uncertainty"):
            return
    raise UserError(f"{'/'.join(given)}: only for robust tuning; give --vary (or an [uncertainty] table in --params)")


def _problem(controller, plant, dur, index, overshoot_weight, tv_weight, gains, params, agents, *,
             scenario_set="paper", noise_seeds=(), constraints=None, stage_options=(None, False, None, False),
             fmu=None):
    """The tuning problem and the default controller, every input checked before the search."""
    from ehservo.control import parse_gains
    from ehservo.core.budget import check_run_size
    from ehservo.optimize.tuning import make_problem, tunable_controllers
    from ehservo.sim.config import build_plant, daq_for, read_params_file

    if controller not in tunable_controllers():
        raise UserError(f"--controller: no tuning problem for {controller!r}; known: {', '.join(tunable_controllers())}")
    file = read_params_file(params) if params is not None else {}
    if file.get("controller") is not None:
        raise UserError(f"--params: {params} has a [controller] table; give fixed gains with --gains")
    fixed = option_value(parse_gains, "--gains", gains) if gains else {}
    if fmu is not None:  # the FMU is simulated; [plant] is the design model
        from dataclasses import replace

        plant_obj = replace(fmu, params=file.get("params") or fmu.params)
    else:
        plant_obj = build_plant(plant, file.get("params"), file.get("bench"), source=f"--params: {params}")
    from ehservo.optimize.tuning.problem import SCENARIO_SETS

    scen = SCENARIO_SETS[scenario_set](dur) if scenario_set != "paper" else None
    try:
        problem = make_problem(
            controller, plant_obj, duration=dur, index=index, overshoot_weight=overshoot_weight,
            tv_weight=tv_weight, fixed=fixed, estimator=file.get("estimator"),
            daq=daq_for(plant_obj, file.get("daq"), source=f"--params: {params} [daq]"),
            scenarios=scen, noise_seeds=noise_seeds, constraints=constraints, substeps=file.get("substeps"),
            actuator=resolve_actuator(stage_options[0], stage_options[2], plant_obj, file.get("actuator"),
                                      deadband_given=stage_options[1], integral_given=stage_options[3]),
        )
    except ValueError as exc:  # the library's "fixed" gains are this command's --gains
        if str(exc).startswith("fixed: "):
            raise UserError(f"--gains: {str(exc)[len('fixed: '):]}") from None
        raise
    default_ctrl = option_value(lambda _: problem.default_controller(), "--gains", gains)  # invalid fixed gains
    if fmu is not None and problem.actuator is not None and not problem.actuator.is_off:
        # the FMU plant's master loop has no actuator stage: refused, never dropped silently
        raise UserError("--plant fmu: the actuator stage (--deadband-inverse, --integral, [actuator]) does not "
                        "apply to an FMU plant")
    if fmu is not None:
        from ehservo.export.fmu_plant import check_period

        option_value(lambda ts: check_period(plant_obj, ts), "--plant", problem.ts)
    for scen in problem.scenarios:
        at = getattr(scen.reference, "at", None)
        if getattr(scen.reference, "kind", "") in ("step", "smoothstep") and at is not None and at >= scen.duration:
            raise UserError(f"--duration: {scen.duration:g} s ends before the step of the {scen.name!r} scenario "
                            f"at {at:g} s; give more than {at:g} s")
        check_run_size(scen.duration, problem.ts, batch=agents, states=plant_obj.n_states,
                       signals=len(default_ctrl.signal_names), log=False)
    if fmu is None:
        # the problem's integrator: the default, or RK4 when [simulation] substeps is given
        family = plant_obj.loop_family(problem.integrator_used.method)
        compiling_notice([("one", family, controller)] + ([("batch", family, controller)] if agents > 1 else []))
    return problem, default_ctrl


def _start_pack(path: Path, controller: str, problem, agents: int, seed: int, spread: float | None = None):
    """The first GWO pack of ``--start``: wolf 0 at the file's tuned point, the others uniform (seeded),
    or normal around it with standard deviation ``spread`` (unit box, clipped to it)."""
    import numpy as np

    from ehservo.study.scenarios import load_tuned

    try:
        entries = load_tuned(path)
    except ValueError as exc:
        raise UserError(f"--start: {exc}") from None
    entry = entries.get(controller)
    point = dict(entry.tuning.get("point", {})) if entry is not None else {}
    missing = [n for n in problem.names if n not in point]
    if entry is None or missing:
        raise UserError(f"--start: {path} has no tuned point of {controller!r}"
                        + (f" (missing {', '.join(missing)})" if entry is not None else ""))
    z = problem.to_unit(np.array([float(point[n]) for n in problem.names]))
    if not np.all(np.isfinite(z)) or np.any(np.abs(z) > 1.0 + 1e-12):
        raise UserError(f"--start: the tuned point of {path} is outside the search box")
    gen = np.random.default_rng(np.random.SeedSequence([int(seed), 0x57A27]))
    z = np.clip(z, -1.0, 1.0)
    if spread is None:
        pack = -1.0 + 2.0 * gen.random((agents, problem.dim))
    else:
        pack = np.clip(z + spread * gen.standard_normal((agents, problem.dim)), -1.0, 1.0)
    pack[0] = z
    return pack


def _search(problem, method, agents, iterations, seed, *, show: bool, init=None):
    """Run the optimizer, with a progress bar on a terminal (``init``: GWO's first pack, unit box)."""
    from ehservo.optimize.tuning import tune as run_tuning

    options = {} if init is None else {"init": init}

    if show:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("best cost {task.fields[best]}"), TimeElapsedColumn())
        with bar:
            task = bar.add_task(f"{method} {problem.controller}/{problem.plant.name}", total=iterations, best="-")
            result = run_tuning(
                problem, method, n_agents=agents, n_iter=iterations, rng=seed,
                callback=lambda p: bar.update(task, completed=p.nit, best=f"{p.cost:.6g}"), **options,
            )
    else:
        result = run_tuning(problem, method, n_agents=agents, n_iter=iterations, rng=seed, **options)
    if result.controller is None:
        raise UserError(f"tune: {result.message} (every candidate was infeasible or unstable)")
    return result


def _write_and_say(result, out, words, method, controller, plant, index, agents, iterations, seed, default_cost,
                   carry=None):
    """tuned.toml, convergence.csv and .png moved into ``out`` together; the summary on stdout."""
    import shlex

    from ehservo.core.atomic import atomic_output
    from ehservo.core.warn import warn
    from ehservo.optimize.tuning import plot_convergence, write_convergence_csv, write_tuned_toml

    unit = "m s" if index == "iae" else "m s^2"
    with atomic_output(out, generator=GENERATOR) as tmp:
        write_tuned_toml(result, tmp / "tuned.toml", command=shlex.join(words), carry=carry)
        write_convergence_csv(result, tmp / "convergence.csv")
        plot_convergence(result, tmp / "convergence.png", title=f"{method}: {controller} on {plant}, {index.upper()}",
                         unit=unit)
    files = [Path(out) / name for name in ("tuned.toml", "convergence.csv", "convergence.png")]
    shown = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                      for k, v in result.gains().items())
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
        click.echo("on a bound of the search box: " + ", ".join(f"{k} ({v})" for k, v in record["on_bound"].items()))
    click.echo(f"wrote {', '.join(str(p) for p in files)}")
    if not result.cost <= default_cost:
        warn(f"the tuned gains cost more than the hand-set defaults ({result.cost:.6g} > {default_cost:.6g} "
             f"{unit}); raise --agents / --iterations or keep the defaults")
    if is_fmu_plant(plant):
        click.echo(f"run it with: ehservo simulate --plant {shlex.quote(plant)} --params {files[0]}")
        return
    click.echo(f"run it with: ehservo simulate --params {files[0]}"
               + ("" if plant == "linear3" else f"   (the {plant} plant is recorded in it)"))
