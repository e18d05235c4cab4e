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
@click.option("--data", "data_paths", type=path_option, required=True, multiple=True,
              help="Estimation record: CSV with t [s], u [V], y [m]; optional r [m], P1, P2 [Pa], F_L [N]. "
                   "Repeat for several records (same sample rate and columns): one joint fit.")
@click.option("--validate", "validate_path", type=path_option, help="Validation record (same columns).")
@click.option("--plant", default="bench", show_default=True, help="Model to fit: bench, linear3, linear5.")
@click.option("--free", required=True, help="Free parameters, e.g. 'beta_e,mt,Bp,Ksv,coulomb_force': any float "
                                            "field of [plant] or [bench] (the default structure).")
@click.option("--bounds", help="Bounds with units, e.g. 'mt=10..100kg,beta_e=0.3..1.5GPa,spool_lap=-0.05..0.1' "
                               "(default: x/3..x3).")
@click.option("--structures", help="Structures to fit and rank: auto, or a comma list of default, lap, friction, "
                                   "spool, air and their + combinations (docs/identify.md). Default: default.")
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
def identify(data_paths: tuple[Path, ...], validate_path: Optional[Path], plant: str, free: str,
             bounds: Optional[str], structures: Optional[str], controller: Optional[str], gains: Optional[str],
             params: Optional[Path], model_params: Optional[Path], estimator: Optional[str], no_pressures: bool,
             agents: int, iterations: int, max_evals: int, seed: int, quiet: bool, out: Path) -> None:
    """Fit free model parameters to a record; write identified.toml, fit.json, fit.png.

    Closed-loop data (a controller given) are reproduced by closing the loop
    with that controller on the logged reference r; open-loop data by
    playing the logged command u. The fit is checked (residual tests, channel
    fits, rest pressures: one verdict line); with --structures several model
    structures are fitted and the best adequate one is written. Run the result
    with 'ehservo simulate --plant bench --params DIR/identified.toml'.
    """
    from ehservo.identify.data import read_dataset
    from ehservo.identify.output_error import Experiment, check_records
    from ehservo.identify.parameters import free_parameters, parse_bounds
    from ehservo.identify.structures import parse_structures
    from ehservo.core.atomic import atomic_output, check_output_dir
    from ehservo.model.registry import PLANTS
    from ehservo.sim.config import build_plant, daq_for, read_params_file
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
    daq = daq_for(plant_obj, file.get("daq"), source=f"--params: {params} [daq]") if file.get("daq") else None
    # sub-steps: chosen per batch from the stiffness (rk4_substeps), not fixed by the file
    experiment = Experiment(plant=plant_obj, controller=ctrl, estimator=est, daq=daq, model=model)
    names = [n.strip() for n in free.split(",") if n.strip()]
    box = option_value(parse_bounds, "--bounds", bounds) if bounds else {}
    ladder = option_value(parse_structures, "--structures", structures) if structures else \
        parse_structures("default")
    for s in ladder:  # every structure's names and bounds checked before any work
        try:
            free_parameters(plant_obj, s.free(names), s.bounds(names, box))
        except ValueError as exc:
            where = "--free" if s.name == "default" else f"--structures {s.name}"
            raise UserError(f"{where}: {exc}") from None
    p = plant_obj.params
    limits = {"stroke": p.stroke, "u0": p.u0, "supply_pressure": p.Ps}
    from ehservo.identify.data import require_information

    # a record without information is refused before the fit
    records = [require_information(read_dataset(path, **limits)) for path in data_paths]
    val_data = read_dataset(validate_path, **limits) if validate_path is not None else None
    check_records(records)
    if val_data is not None:  # the validation record runs the same loop: same period, same columns
        try:
            check_records([records[0], val_data])
        except ValueError as exc:
            raise UserError("--validate: " + str(exc).removeprefix("estimation records: ")
                            .replace("estimation records must", "the validation record must")) from None
    if ctrl is not None:
        for d in [*records, *filter(None, [val_data])]:
            if d.r is None:
                raise UserError(f"{d.source}: column r missing; closed-loop data (--controller) need the reference")
    options = dict(use_pressures=not no_pressures, global_start="gwo" if iterations else "none",
                   n_agents=agents, n_iter=max(iterations, 1), max_nfev=max_evals, rng=seed)
    outcome = _run_ladder(ladder, records, val_data, experiment, names, box, options,
                          progress=not quiet and sys.stdout.isatty(),
                          extend=bool(structures) and structures.strip() == "auto")
    result, adequacy, chosen = outcome["result"], outcome["adequacy"], outcome["chosen"]
    validation = outcome["validation"]
    from ehservo.identify.experiment import rk4_substeps
    from ehservo.robust.handoff import write_uncertainty
    from ehservo.identify.report import plot_fit, summary_lines, write_fit_html, write_fit_json, write_params

    # the sub-steps the identified plant needs (BenchPlant.stiffness with a 10 % margin), written
    # to identified.toml ([simulation] substeps) when more than the plant's default
    need = rk4_substeps([result.plant], records[0].ts)
    default_sub = getattr(result.plant, "default_substeps", None)
    substeps = need if need is not None and default_sub is not None and need > default_sub else None

    words = ["ehservo", "identify"]
    for path in data_paths:
        words += ["--data", str(path)]
    words += ["--plant", plant, "--free", free]
    for flag, value in (("--validate", validate_path), ("--bounds", bounds), ("--structures", structures),
                        ("--controller", controller), ("--gains", gains), ("--params", params),
                        ("--model-params", model_params), ("--estimator", estimator)):
        if value is not None:
            words += [flag, str(value)]
    ranked = outcome["ranked"]
    from ehservo.identify.envelope import measure

    envelope = measure(result.plant, result.experiment, records)  # what the data exercised
    with atomic_output(out, generator=GENERATOR) as tmp:
        files = [write_params(result, tmp / "identified.toml", command=shlex.join(words), substeps=substeps,
                              structure=chosen, adequate=adequacy.adequate, daq=daq, envelope=envelope),
                 write_fit_json(result, tmp / "fit.json", validation=validation,
                                validation_source=val_data.source if val_data else None, adequacy=adequacy,
                                structure=chosen, structures=[c.to_dict() for c in ranked], substeps=substeps,
                                envelope=envelope),
                 plot_fit(result, tmp / "fit.png", adequacy=adequacy),
                 write_fit_html(result, tmp / "fit.html", command=shlex.join(words)),
                 write_uncertainty(result, tmp / "uncertainty.toml", adequate=adequacy.adequate)]
    loop = f"closed loop ({ctrl.name})" if ctrl is not None else "open loop"
    sources = ", ".join(f"{d.source} ({d.n} samples)" for d in records)
    click.echo(f"{plant} from {sources}, {loop}: {result.nsim} simulations "
               f"in {result.wall_time:.1f} s ({result.sim_time:.1f} s simulating); {result.message}")
    if len(ranked) > 1:
        for c in ranked:
            val = f"{c.validation_fit:.1f} %" if c.validation_fit is not None else "-"
            click.echo(f"  structure {c.name:22s} {'adequate' if c.adequate else 'not adequate':13s} "
                       f"validation fit {val:>8s}  BIC {c.bic:.1f}  ({c.n_free} free, {c.wall_time:.0f} s)")
        click.echo(f"chosen structure: {chosen}")
    for line in summary_lines(result, validation):
        if line.lstrip().startswith("warning:"):  # diagnostics on stderr, results on stdout
            click.echo(line.lstrip(), err=True)
        else:
            click.echo(line)
    for line in adequacy.warnings:
        click.echo(f"warning: {line}", err=True)  # diagnostics on stderr, results on stdout
    click.echo(adequacy.verdict())
    click.echo(f"wrote {', '.join(str(out / f.name) for f in files)}")
    if substeps is not None and default_sub is not None and substeps > default_sub:
        click.echo(f"note: the identified plant needs {substeps} RK4 sub-steps (default {default_sub}); "
                   f"identified.toml carries them ([simulation] substeps)")


def _run_ladder(ladder, records, val_data, experiment, names, box, options, *, progress: bool,
                extend: bool = False) -> dict:
    """Fit every structure, check and rank them; the chosen one's result (internal).

    With ``extend`` (``--structures auto``) and nothing adequate, the best structure is
    extended by each element it lacks (``structures.extensions``), up to
    ``EXTEND_ROUNDS`` rounds.
    """
    from ehservo.identify.structures import EXTEND_ROUNDS, extensions, rank

    fits: dict = {}
    candidates: list = []
    by_name = {}
    for s in ladder:
        by_name[s.name] = s
        candidates.append(_fit_structure(s, records, val_data, experiment, names, box, options, progress, fits))
    for _ in range(EXTEND_ROUNDS if extend else 0):
        ranked = rank(candidates)
        if ranked[0].adequate:
            break
        more = extensions(by_name[ranked[0].name], set(by_name))
        if not more:
            break
        for s in more:
            by_name[s.name] = s
            candidates.append(_fit_structure(s, records, val_data, experiment, names, box, options, progress,
                                             fits))
    ranked = rank(candidates)
    chosen = ranked[0].name
    result, adequacy, validation = fits[chosen]
    return {"result": result, "adequacy": adequacy, "validation": validation, "chosen": chosen,
            "ranked": ranked}


def _fit_structure(s, records, val_data, experiment, names, box, options, progress, fits):
    """Fit one structure, check it; its ranking entry (``fits[name]`` gets the result)."""
    import time

    from ehservo.identify.adequacy import assess
    from ehservo.identify.output_error import fit
    from ehservo.identify.report import validate
    from ehservo.identify.structures import Candidate, information_criteria

    t0 = time.perf_counter()
    free_names = s.free(names)
    kwargs = dict(options, bounds=s.bounds(names, box) or None, validation=val_data)
    if progress:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed} sims"),
                       TextColumn("cost {task.fields[cost]}"), TimeElapsedColumn())
        with bar:
            task = bar.add_task(f"identify {s.name}", total=None, cost="-")
            result = fit(records, experiment, free_names, **kwargs,
                         callback=lambda pr: bar.update(task, completed=pr.nsim, cost=f"{pr.cost:.6g}",
                                                        description=f"identify {s.name} ({pr.stage})"))
    else:
        result = fit(records, experiment, free_names, **kwargs)
    adequacy = assess(result, records, val_data)
    validation = validate(result, val_data) if val_data is not None else None
    estimation = [c for c in adequacy.records if c.role == "estimation"]
    n_total = sum(c.samples for c in estimation)
    mse = {ch: sum(c.mse[ch] * c.samples for c in estimation) / n_total for ch in estimation[0].mse}
    ic = information_criteria(mse, n_total, len(free_names))
    fits[s.name] = (result, adequacy, validation)
    return Candidate(
        s.name, adequacy.adequate, ic["bic"], ic["aic"],
        validation.get("y") if validation is not None else None, result.fit_percent.get("y", float("nan")),
        len(free_names), list(adequacy.failures), time.perf_counter() - t0)
