"""``ehservo robustness``: a Monte Carlo study of one controller over uncertain plants, on Dask."""

from __future__ import annotations

import contextlib
import dataclasses
import shlex
import sys
from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import (
    count_range, processes_range,
    CONTROLLER_NAMES, DEADBAND_HELP, INTEGRAL_HELP, UserError, app, check_integrator, check_name,
    integrator_options, option_value, out_option, parse_deadband_option, parse_integral_option, path_option,
    resolve_actuator, resolve_controller, with_file_substeps,
)


def uncertainty_space(vary: Optional[str], file: dict, params_file: Optional[Path], plant,
                      uncertainty_file: Optional[Path] = None):
    """The uncertainty of a command: ``--params``' [uncertainty] table, replaced per parameter by
    ``--uncertainty FILE`` (or ``--vary @FILE``), replaced by the items of ``--vary``
    (``ehservo.robust.uncertainty.combined_space``)."""
    from ehservo.robust.uncertainty import combined_space

    try:
        return combined_space(plant.params, getattr(plant, "bench", None), table=file.get("uncertainty"),
                              table_source=f"--params: {params_file} [uncertainty]",
                              file=uncertainty_file, vary=vary)
    except ValueError as exc:
        message = str(exc)
        if uncertainty_file is not None and message.startswith(str(uncertainty_file)):
            message = f"--uncertainty: {message}"
        raise UserError(message) from None


@contextlib.contextmanager
def robust_tuning_problem(problem, *, vary: Optional[str], file: dict, params_file: Optional[Path],
                          samples: int, stat: str, seed: int, workers: Optional[int],
                          scheduler: Optional[str], uncertainty_file: Optional[Path] = None):
    """For ``ehservo tune --vary``: yield the robust version of ``problem`` on a Dask executor.

    Without ``--vary`` (and no [uncertainty] table) yields ``problem`` unchanged
    and starts nothing.
    """
    from ehservo.robust.executor import DaskExecutor, check_address
    from ehservo.robust.tuning import robust_problem

    space = uncertainty_space(vary, file, params_file, problem.plant, uncertainty_file)
    if space.dim == 0:
        if workers is not None or scheduler is not None:
            raise UserError("--workers/--scheduler: only for robust tuning (give --vary)")
        yield problem
        return
    if scheduler is not None:
        option_value(check_address, "--scheduler", scheduler)
        if workers is not None:
            raise UserError("--workers: sizes the local cluster only; with --scheduler the cluster has its own")
    try:
        robust = robust_problem(problem, space, samples, seed=seed, stat=stat)
    except ValueError as exc:
        raise UserError(f"--robust-samples: {exc}") from None
    with DaskExecutor(workers=workers, scheduler=scheduler,
                      warm_with=[(problem.plant, problem.default_controller())]) as ex:
        yield dataclasses.replace(robust, executor=ex)


def progress_bar(quiet: bool, what: str):
    """A rich progress bar with runs per second (or None when quiet / not a terminal)."""
    if quiet or not sys.stdout.isatty():
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[rate]} runs/s"), TimeElapsedColumn())


def _command_line(ctx: click.Context) -> str:
    """The command as typed, rebuilt from the options that differ from their defaults."""
    words = ["ehservo", ctx.info_name or "robustness"]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if getattr(param, "is_flag", False):
            words += [param.opts[0]] if value else []
        elif value is not None and value != param.default and param.opts:
            words += [param.opts[0], str(value)]
    return shlex.join(words)


def _check_before_start(spec, plant_obj, ctrl, rank_metric: str) -> None:
    """Size of one task's batch and the rank metric, before any cluster starts."""
    from ehservo.core.budget import check_run_size
    from ehservo.robust.study import metric_names

    check_run_size(spec.duration, spec.ts, batch=min(spec.chunk_size, spec.samples), states=plant_obj.n_states,
                   signals=len(ctrl.signal_names), log=False)
    check_run_size(spec.duration, spec.ts, states=plant_obj.n_states, signals=len(ctrl.signal_names))  # a worst
    # case replayed by 'simulate --config' logs every signal: refused here as simulate would refuse it
    from ehservo.sim.signals import aliasing_error

    if (alias := aliasing_error(spec.reference, spec.ts)) is not None:
        raise UserError(f"--reference: {alias}")
    names = metric_names(spec)
    if rank_metric not in names:
        raise UserError(f"--rank-metric: {rank_metric!r} is not a metric of this study; known: {', '.join(names)}")


@app.command()
@click.option("--plant", help="Plant model: linear3, linear5, bench (default: the one --params was tuned on, bench "
                             "when --params has a [bench] table, else linear3); fmu:PATH.fmu, any co-simulation "
                             "FMU (--vary names its parameters; docs/fmi.md).")
@click.option("--fmu-io", help="With --plant fmu:PATH: 'u=NAME,y=NAME' (default u=u,y=x_pos).")
@click.option("--controller", help="pid (default), smc, stsmc, ismc, tsmc, dsvsc; or the one in --params.")
@click.option("--gains", help="Controller gains, e.g. 'kp=5,ki=0.5'.")
@click.option("--tuned", is_flag=True, help="Start from the GWO-tuned gains shipped with ehservo (smc, dsvsc).")
@click.option("--reference", default="step:final=20mm,at=1s", show_default=True,
              help="'step:final=20mm,at=1s' or 'sine:amp=20mm,omega=0.4pi'.")
@click.option("--vary", help="Uncertain parameters, e.g. 'beta_e=±30%,mt=20..60kg,Ps=4..6MPa,"
                             "coulomb_force=50..250N,Bp=normal(400N s/m, 10%)'.")
@click.option("--samples", type=count_range("samples"), default=1000, show_default=True, help="Sample size.")
@click.option("--seed", type=click.IntRange(min=0), default=1, show_default=True, help="Seed of the design.")
@click.option("--design", type=click.Choice(["sobol", "lhs"]), default="sobol", show_default=True,
              help="Quasi-random design: scrambled Sobol' or Latin hypercube.")
@click.option("--noise-seeds", type=count_range("samples"), default=1, show_default=True,
              help="Distinct sensor-noise seeds spread over the samples (1: common noise).")
@click.option("--duration", help="Run length: seconds, or with a unit (default 10).")
@click.option("--ts", help="Controller period: seconds, or with a unit (default 1ms).")
@click.option("--estimator", help="State source: full, fd, observer, levant (default: the plant's own).")
@integrator_options
@click.option("--load", help="External load force on the bench: '500N', 'step:final=1kN,at=2s'.")
@click.option("--uncertainty", "uncertainty_file", type=path_option,
              help="TOML holding an [uncertainty] table (e.g. identify's uncertainty.toml; same as --vary @FILE): "
                   "replaces --params' [uncertainty] per parameter; --vary items replace both.")
@click.option("--deadband-inverse", "deadband", help=DEADBAND_HELP)
@click.option("--integral", help=INTEGRAL_HELP)
@click.option("--params", type=path_option,
              help="TOML: [plant] nominal parameters, [bench], [controller], [estimator], [daq], [uncertainty], "
                   "[simulation] substeps, [actuator].")
@click.option("--chunk-size", type=count_range("chunk_size"), default=250, show_default=True,
              help="Runs per Dask task.")
@click.option("--workers", type=processes_range(1), help="Worker processes of the local cluster (default: cores).")
@click.option("--scheduler", help="Run on an existing Dask cluster: tcp://HOST:PORT.")
@click.option("--rank-metric", default="iae", show_default=True, help="Metric whose largest values are the worst cases.")
@click.option("--worst", type=count_range("worst", 0), default=5, show_default=True,
              help="Worst cases written as replayable run.json.")
@click.option("--quiet", is_flag=True, help="No progress bar (also off when stdout is not a terminal).")
@click.option("--out", type=out_option, default="ehservo-robustness", show_default=True,
              help="Output folder (replaces only a previous 'ehservo robustness' output).")
def robustness(plant: Optional[str], fmu_io: Optional[str], controller: Optional[str], gains: Optional[str],
               tuned: bool, reference: str,
               vary: Optional[str], samples: int, seed: int, design: str, noise_seeds: int,
               duration: Optional[str], ts: Optional[str], estimator: Optional[str],
               integrator: Optional[str], substeps: Optional[int], tol: Optional[float],
               load: Optional[str], uncertainty_file: Optional[Path], deadband: Optional[str],
               integral: Optional[str], params: Optional[Path], chunk_size: int, workers: Optional[int],
               scheduler: Optional[str], rank_metric: str, worst: int, quiet: bool, out: str) -> None:
    """Monte Carlo robustness study: the controller, designed on the nominal model, on sampled plants.

    Writes samples.parquet, summary.json, metrics.png, influence.png and
    worst/*/run.json (replay with 'ehservo simulate --config').
    """
    from ehservo.core.units import parse_time_option
    from ehservo.model.registry import PLANTS
    from ehservo.robust.executor import DaskExecutor, check_address
    from ehservo.core.atomic import check_output_dir
    from ehservo.robust.report import GENERATOR, write_study
    from ehservo.robust.study import StudySpec, run_study
    from ehservo.sim.config import build_plant, daq_for, read_params_file
    from ehservo.sim.estimators import make_estimator
    from ehservo.sim.signals import parse_load, parse_reference

    command = _command_line(click.get_current_context())
    from ehservo.cli._common import is_fmu_plant, plant_from_file

    fmu = is_fmu_plant(plant)
    if fmu_io is not None and not fmu:
        raise UserError("--fmu-io: only with --plant fmu:PATH.fmu")
    if fmu and (load is not None or integrator is not None or substeps is not None or tol is not None
                or deadband is not None or integral is not None):
        raise UserError("--plant fmu: --load, --integrator, --substeps, --tol, --deadband-inverse and --integral "
                        "do not apply to an FMU plant")
    if plant is not None and plant not in PLANTS and not fmu:
        raise UserError(f"--plant: unknown plant {plant!r}; known: {', '.join(sorted(PLANTS))}")
    if scheduler is not None:
        option_value(check_address, "--scheduler", scheduler)
        if workers is not None:
            raise UserError("--workers: sizes the local cluster only; with --scheduler the cluster has its own")
    check_output_dir(out, generator=GENERATOR)
    check_integrator(integrator, substeps, tol)
    if controller is not None:
        check_name("--controller", controller, CONTROLLER_NAMES, "controller")
    dead = parse_deadband_option(deadband) if deadband is not None else None
    integ = parse_integral_option(integral) if integral is not None else None
    file = read_params_file(params) if params is not None else {}
    if fmu:  # the FMU is the plant; --vary names its parameters (ehservo.robust.fmu)
        from ehservo.cli.fmu_run import fmu_study_plant

        if file.get("actuator") is not None:
            raise UserError(f"--params: {params} has an [actuator] table; the actuator stage does not apply to "
                            f"an FMU plant")
        fmu_obj, plant_obj, space = fmu_study_plant(plant, fmu_io, file, params, vary, uncertainty_file)
    else:
        integrator, substeps, tol = with_file_substeps(integrator, substeps, tol, file.get("substeps"))
        plant = plant_from_file(plant, params, file)
        plant_obj = build_plant(plant, file.get("params"), file.get("bench"), source=f"--params: {params}")
    file_ctrl = file.get("controller")
    try:
        ctrl = resolve_controller(controller or (file_ctrl.name if file_ctrl else "pid"), file_ctrl=file_ctrl,
                                  tuned=tuned, gains=gains, source=str(params))
    except (TypeError, ValueError) as exc:
        raise UserError(f"--gains: {exc}") from None
    if not fmu:
        space = uncertainty_space(vary, file, params, plant_obj, uncertainty_file)
    stage = None if fmu else resolve_actuator(dead, integ, plant_obj, file.get("actuator"),
                                              deadband_given=deadband is not None, integral_given=integral is not None)
    if space.dim == 0 and noise_seeds == 1:
        raise UserError("--vary: nothing varies; give --vary, an [uncertainty] table or --noise-seeds > 1")
    spec = StudySpec(
        plant=plant_obj, controller=ctrl, reference=option_value(parse_reference, "--reference", reference),
        space=space, samples=samples, seed=seed, method=design, noise_seeds=noise_seeds,
        duration=option_value(parse_time_option, "--duration", duration) if duration else 10.0,
        ts=option_value(parse_time_option, "--ts", ts) if ts else 1e-3,
        integrator=integrator, substeps=substeps, tol=tol,
        estimator=(option_value(make_estimator, "--estimator", estimator) if estimator
                   else file.get("estimator")),
        daq=daq_for(plant_obj, file.get("daq"), source=f"--params: {params} [daq]"), load=option_value(parse_load, "--load", load) if load else None,
        chunk_size=chunk_size, actuator=stage,
    )
    if fmu and spec.estimator_used.name == "full":
        raise UserError("--estimator: an FMU plant gives only its position output; use observer, fd or levant")
    ctrl.pack(spec.nominal, spec.ts)  # an infeasible design fails here, before any cluster starts
    _check_before_start(spec, plant_obj, ctrl, rank_metric)
    if fmu:
        from ehservo.cli.fmu_run import check_fmu_study

        check_fmu_study(fmu_obj, plant_obj, ctrl, spec.ts)

    bar = progress_bar(quiet, f"{ctrl.name}/{plant}")
    with DaskExecutor(workers=workers, scheduler=scheduler, warm_with=[(plant_obj, ctrl)]) as ex:
        if bar is None:
            result = run_study(spec, ex)
        else:
            import time

            t0 = time.perf_counter()
            with bar:
                task = bar.add_task("runs", total=samples, rate="-")
                result = run_study(spec, ex, progress=lambda done, _n: bar.update(
                    task, completed=done, rate=f"{done / max(time.perf_counter() - t0, 1e-9):.0f}"))
    if rank_metric not in result.metric_names:  # pragma: no cover - checked before the start
        raise UserError(f"--rank-metric: {rank_metric!r} is not a metric of this study; "
                        f"known: {', '.join(result.metric_names)}")
    summary = write_study(result, out, rank_metric=rank_metric, worst=worst, command=command)
    q = summary["quantiles"].get(rank_metric, {})
    shown = ", ".join(f"{k} {q[k]:.4g}" for k in ("p50", "p95", "max") if k in q)
    click.echo(f"{ctrl.name} on {plant}, {samples} samples in {result.wall_time:.1f} s "
               f"({result.runs_per_s:.0f} runs/s on {ex.info.n_workers} workers): "
               f"{result.n_failed} failed; {rank_metric} {shown}")
    click.echo(f"wrote {out}/ ({', '.join(summary['files'][:4])}{', ...' if len(summary['files']) > 4 else ''})")
    if not fmu and file.get("envelope") is not None:  # an identified plant: is the study extrapolated?
        from ehservo.core.warn import warn

        for message in _nominal_envelope_messages(spec, ctrl, file["envelope"]):
            warn(message)


def _nominal_envelope_messages(spec, ctrl, envelope) -> list[str]:
    """The warning for the nominal run of the study (first noise seed) beyond the identification's
    ``envelope`` (``ehservo.sim.envelope``): the samples vary values, not the structure, so
    a range computed outside the envelope does not cover what the model lacks there."""
    from ehservo.sim.envelope import messages, run_excess
    from ehservo.sim.simulation import SimulationError, simulate

    try:
        run = simulate(spec.plant, ctrl, spec.reference, duration=spec.duration, ts=spec.ts,
                       substeps=spec.substeps, integrator=spec.integrator, tol=spec.tol,
                       estimator=spec.estimator, daq=spec.daq, load=spec.load, actuator=spec.actuator)
    except (SimulationError, ValueError):
        return []
    return messages(run_excess(envelope, run), what="the study's nominal run")
