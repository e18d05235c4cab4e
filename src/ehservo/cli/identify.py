"""``ehservo identify``: fit the cylinder model to a measured record."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import UserError, app, count_range, option_value, path_option

GENERATOR = "ehservo identify"


def _controller(name, gains, file_ctrl, params):
    from ehservo.control import CONTROLLERS, make_controller, parse_gains

    name = name or (file_ctrl.name if file_ctrl else None)
    if name is None:
        if gains:
            raise UserError("--gains: give --controller too (the controller that ran)")
        return None
    if name not in CONTROLLERS:
        raise UserError(f"--controller: unknown controller {name!r}; known: {', '.join(sorted(CONTROLLERS))}")
    if file_ctrl is not None and file_ctrl.name != name:
        raise UserError(f"--params: {params} holds gains for {file_ctrl.name!r}, not {name!r}")
    merged = dict(file_ctrl.gains()) if file_ctrl is not None else {}
    if gains:
        merged.update(option_value(parse_gains, "--gains", gains))
    return make_controller(name, merged)


@app.command()
@click.option("--data", "data_path", type=path_option, required=True,
              help="Estimation record: CSV with t [s], u [V], y [m]; optional r [m], P1, P2 [Pa], F_L [N].")
@click.option("--validate", "validate_path", type=path_option, help="Validation record (same columns).")
@click.option("--plant", default="bench", show_default=True, help="Model to fit: bench, linear3, linear5.")
@click.option("--free", required=True, help="Free parameters, e.g. 'beta_e,mt,Bp,Ksv,coulomb_force'.")
@click.option("--bounds", help="Bounds with units, e.g. 'mt=10..100kg,beta_e=0.3..1.5GPa' (default: x/3..x3).")
@click.option("--controller", help="Controller that ran (closed-loop data); none: open loop, driven by u.")
@click.option("--gains", help="Its gains, e.g. 'kp=4,ki=0.5'.")
@click.option("--params", type=path_option,
              help="TOML: start values [plant], [bench]; optional [controller], [estimator], [daq] of the rig.")
@click.option("--model-params", type=path_option,
              help="TOML [plant]: the nominal model the controller and estimator were designed on (default: --params).")
@click.option("--estimator", help="The controller's state source: full, fd, observer, levant (default: the plant's).")
@click.option("--no-pressures", is_flag=True, help="Leave logged P1, P2 out of the residual.")
@click.option("--agents", type=count_range("agents", 2), default=20, show_default=True, help="GWO wolves (global start).")
@click.option("--iterations", type=count_range("iterations", 0), default=15, show_default=True,
              help="GWO iterations (0: no Grey Wolf search; the start values and Sobol starts remain).")
@click.option("--max-evals", type=count_range("max_evals"), default=60, show_default=True,
              help="Largest number of least-squares evaluations (each one batch of free+1 simulations).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="GWO seed.")
@click.option("--quiet", is_flag=True, help="No progress bar (also off when stdout is not a terminal).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False), default=Path("ehservo-identify"),
              show_default=True, help="Output folder.")
def identify(data_path: Path, validate_path: Optional[Path], plant: str, free: str, bounds: Optional[str],
             controller: Optional[str], gains: Optional[str], params: Optional[Path],
             model_params: Optional[Path], estimator: Optional[str], no_pressures: bool, agents: int, iterations: int, max_evals: int,
             seed: int, quiet: bool, out: Path) -> None:
    """Fit free model parameters to a record; write identified.toml, fit.json, fit.png.

    Closed-loop data (a controller given) are reproduced by closing the loop
    with that controller on the logged reference r; open-loop data by
    playing the logged command u. Run the result with
    'ehservo simulate --plant bench --params DIR/identified.toml'.
    """
    from ehservo.identify.data import read_dataset
    from ehservo.identify.output_error import Experiment, fit
    from ehservo.identify.parameters import parse_bounds
    from ehservo.core.atomic import atomic_output, check_output_dir
    from ehservo.identify.report import plot_fit, summary_lines, validate, write_fit_json, write_params
    from ehservo.model.registry import PLANTS
    from ehservo.sim.config import build_plant, read_params_file
    from ehservo.sim.estimators import make_estimator

    check_output_dir(out, generator=GENERATOR)
    if plant not in PLANTS:
        raise UserError(f"--plant: unknown plant {plant!r}; known: {', '.join(sorted(PLANTS))}")
    file = read_params_file(params) if params is not None else {}
    plant_obj = build_plant(plant, file.get("params"), file.get("bench"), source=f"--params: {params}")
    ctrl = _controller(controller, gains, file.get("controller"), params)
    est = option_value(make_estimator, "--estimator", estimator) if estimator else file.get("estimator")
    model = None
    if model_params is not None:
        model = read_params_file(model_params).get("params")
        if model is None:
            raise UserError(f"--model-params: {model_params} has no [plant] table")
    experiment = Experiment(plant=plant_obj, controller=ctrl, estimator=est, daq=file.get("daq"), model=model)
    p = plant_obj.params
    limits = {"stroke": p.stroke, "u0": p.u0, "supply_pressure": p.Ps}
    from ehservo.identify.data import require_information

    data = require_information(read_dataset(data_path, **limits))  # no information: refused before the fit
    val_data = read_dataset(validate_path, **limits) if validate_path is not None else None
    if ctrl is not None:
        for d in filter(None, (data, val_data)):
            if d.r is None:
                raise UserError(f"{d.source}: column r missing; closed-loop data (--controller) need the reference")
    names = [n.strip() for n in free.split(",") if n.strip()]
    box = option_value(parse_bounds, "--bounds", bounds) if bounds else None
    options = dict(bounds=box, use_pressures=not no_pressures, global_start="gwo" if iterations else "none",
                   n_agents=agents, n_iter=max(iterations, 1), max_nfev=max_evals, rng=seed)
    if not quiet and sys.stdout.isatty():
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        total = (agents * iterations if iterations else 0) + max_evals * (len(names) + 1)
        bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed} sims"),
                       TextColumn("cost {task.fields[cost]}"), TimeElapsedColumn())
        with bar:
            task = bar.add_task(f"identify {','.join(names)}", total=total, cost="-")
            result = fit(data, experiment, names, **options,
                         callback=lambda pr: bar.update(task, completed=pr.nsim, cost=f"{pr.cost:.6g}",
                                                        description=f"identify ({pr.stage})"))
            bar.update(task, completed=total)
    else:
        result = fit(data, experiment, names, **options)
    validation = validate(result, val_data) if val_data is not None else None

    words = ["ehservo", "identify", "--data", str(data_path), "--plant", plant, "--free", free]
    for flag, value in (("--validate", validate_path), ("--bounds", bounds), ("--controller", controller),
                        ("--gains", gains), ("--params", params), ("--model-params", model_params),
                        ("--estimator", estimator)):
        if value is not None:
            words += [flag, str(value)]
    with atomic_output(out, generator=GENERATOR) as tmp:
        files = [write_params(result, tmp / "identified.toml", command=shlex.join(words)),
                 write_fit_json(result, tmp / "fit.json", validation=validation,
                                validation_source=val_data.source if val_data else None),
                 plot_fit(result, tmp / "fit.png")]
    loop = f"closed loop ({ctrl.name})" if ctrl is not None else "open loop"
    click.echo(f"{plant} from {data.source} ({data.n} samples, {loop}): {result.nsim} simulations "
               f"in {result.wall_time:.1f} s ({result.sim_time:.1f} s simulating); {result.message}")
    for line in summary_lines(result, validation):
        click.echo(line)
    click.echo(f"wrote {', '.join(str(out / f.name) for f in files)}")
