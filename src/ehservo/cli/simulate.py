"""``ehservo simulate``: one closed loop."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

import click

from ehservo.cli._common import (
    count_range,
    CONTROLLER_NAMES, CONTROLLER_SIGNALS, DEADBAND_HELP, ESTIMATOR_NAMES, INTEGRAL_HELP, PLANT_NAMES, UserError, app, check_integrator,
    check_name, compiling_notice, fmu_plant, gains_text, integrator_options, is_fmu_plant, option_value, out_option,
    parse_deadband_option, parse_integral_option, path_option, PLANT_STATES, resolve_actuator, resolve_controller, working,
)

GENERATOR = "ehservo simulate"
#: runs with more samples than this show a spinner (or a line) while they run
_LONG_RUN_SAMPLES = 500_000


@app.command()
@click.option("--plant", help="Plant model: linear3 (default), linear5, bench, fmu:PATH.fmu (any co-simulation FMU); "
                             "or the one a --params tuned.toml was tuned on; bench when --params has a [bench] table.")
@click.option("--fmu-io", help="With --plant fmu:PATH: the FMU's command input and position output, "
                               "'u=NAME,y=NAME' (default u=u,y=x_pos).")
@click.option("--controller", help="pid (default), smc, stsmc, ismc, tsmc, dsvsc; or the one in --params.")
@click.option("--gains", help="Controller gains, e.g. 'kp=5,ki=0.5'.")
@click.option("--tuned", is_flag=True,
              help="Start from the GWO-tuned gains shipped with ehservo (smc, dsvsc; tuned on the bench).")
@click.option("--reference", help="'step:final=20mm,at=1s' (default) or 'sine:amp=20mm,omega=0.4pi'.")
@click.option("--duration", help="Run length: seconds, or with a unit (default 10).")
@click.option("--ts", help="Controller period: seconds, or with a unit (default 1ms).")
@click.option("--estimator", help="State source: full, fd, observer, levant (default: the plant's own; observer on the bench).")
@integrator_options
@click.option("--seed", type=click.IntRange(min=0), help="Seed of the sensor noise (default 0).")
@click.option("--load", help="External load force on the bench: '500N', 'step:final=1kN,at=2s', 'sine:amp=200N,omega=2pi'.")
@click.option("--deadband-inverse", "deadband", help=DEADBAND_HELP)
@click.option("--integral", help=INTEGRAL_HELP)
@click.option("--params", type=path_option, help="TOML: [plant] parameters, optional [controller], [estimator], [daq], "
                                                 "[bench], [simulation] substeps, [actuator].")
@click.option("--config", type=path_option, help="Repeat a run from its run.json (other options override it).")
@click.option("--out", type=out_option, default="ehservo-run", show_default=True,
              help="Output folder (replaces only a previous 'ehservo simulate' output).")
def simulate(
    plant: Optional[str],
    fmu_io: Optional[str],
    controller: Optional[str],
    gains: Optional[str],
    tuned: bool,
    reference: Optional[str],
    duration: Optional[str],
    ts: Optional[str],
    estimator: Optional[str],
    integrator: Optional[str],
    substeps: Optional[int],
    tol: Optional[float],
    seed: Optional[int],
    load: Optional[str],
    deadband: Optional[str],
    integral: Optional[str],
    params: Optional[Path],
    config: Optional[Path],
    out: str,
) -> None:
    """Simulate one closed loop; write timeseries.csv, metrics.json, run.json, response.png."""
    from ehservo.core.atomic import check_output_dir
    from ehservo.core.units import parse_time_option
    from ehservo.core.warn import warn

    # ---- checks that need no numerical library
    check_output_dir(out, generator=GENERATOR)
    if fmu_io is not None and not is_fmu_plant(plant):
        raise UserError("--fmu-io: only with --plant fmu:PATH.fmu")
    if plant is not None and not is_fmu_plant(plant):
        check_name("--plant", plant, PLANT_NAMES, "plant")
    if controller is not None:
        check_name("--controller", controller, CONTROLLER_NAMES, "controller")
    if estimator is not None:
        check_name("--estimator", estimator, ESTIMATOR_NAMES, "estimator")
    if gains is not None:
        gains_text("--gains", gains)
    stage_options = (parse_deadband_option(deadband) if deadband is not None else None, deadband is not None,
                     parse_integral_option(integral) if integral is not None else None, integral is not None)
    check_integrator(integrator, substeps, tol)
    dur = option_value(lambda s: parse_time_option(s, name="--duration"), "--duration", duration) \
        if duration is not None else None
    period = option_value(lambda s: parse_time_option(s, name="--ts"), "--ts", ts) if ts is not None else None
    if config is None and not is_fmu_plant(plant):  # refuse a huge run before numpy loads
        from ehservo.core.budget import check_run_size

        # the named plant's states and controller's signals; one named in --params only (or the
        # default) counts as the smallest, so this never refuses what the exact check of _run,
        # on the plant and controller built, accepts
        states = PLANT_STATES[plant] if plant is not None else min(PLANT_STATES.values())
        signals = CONTROLLER_SIGNALS[controller] if controller is not None else min(CONTROLLER_SIGNALS.values())
        check_run_size(dur or 10.0, period or 1e-3, states=states, signals=signals)

    if is_fmu_plant(plant):
        if (config is not None or load is not None or substeps is not None or integrator is not None
                or tol is not None or deadband is not None or integral is not None):
            raise UserError("--plant fmu: --config, --load, --integrator, --substeps, --tol, --deadband-inverse and "
                            "--integral do not apply to an FMU plant")
        from ehservo.cli.fmu_run import simulate_fmu

        spec, result, ctrl_name, plant_name = simulate_fmu(fmu_plant(plant, fmu_io), controller, gains, tuned,
                                                           reference, dur, period, estimator, seed, params)
    else:
        spec, ctrl_name, plant_name = _build_spec(plant, controller, gains, tuned, reference, dur, period,
                                                  estimator, (integrator, substeps, tol), seed, load, params,
                                                  config, stage_options)
        from ehservo.sim.signals import aliasing_error

        if (alias := aliasing_error(spec.reference, spec.ts)) is not None:
            raise UserError(f"--reference: {alias}")
        result = _run(spec, Path(out), source=f" (--params {params})" if params else
                      (f" (--config {config})" if config else ""))
        for message in _doubts(spec):  # after the run: an error above is the only line
            warn(message)
    excess = _envelope_excess(params, result)
    if excess:
        from ehservo.sim.envelope import messages

        for message in messages(excess):
            warn(message)
    from ehservo.sim.plotting import short_reference

    metrics = _write(result, out, spec, title=f"{ctrl_name} on {plant_name}: {short_reference(spec.reference)}",
                     extra={"envelope_exceeded": excess} if excess is not None else None)
    shown = ", ".join(
        f"{k}={v:.4g}" for k, v in metrics.items()
        if v is not None and k in ("overshoot_pct", "settling_time_s", "amplitude_attenuation_pct",
                                   "phase_lag_deg", "rmse_m", "control_total_variation_v")
    )
    click.echo(f"{ctrl_name} on {plant_name}, {short_reference(spec.reference)}: {shown}")
    names = ("timeseries.csv", "metrics.json", "run.json", "response.png")
    click.echo(f"wrote {', '.join(str(Path(out) / n) for n in names)}")


def _build_spec(plant, controller, gains, tuned, reference, dur, period, estimator, integration, seed, load,
                params, config, stage_options=(None, False, None, False)):
    """The ``RunSpec`` from the options, a ``--params`` file and a ``--config`` run.json.

    Precedence, highest first: the options, the ``--params`` file, the ``--config`` run.
    ``integration``: ``(integrator, substeps, tol)`` of the options; ``stage_options``:
    ``(deadband, given, integral, given)`` as parsed by ``parse_deadband_option`` /
    ``parse_integral_option``.
    """
    from ehservo.core.warn import warn
    from ehservo.model.bench import BenchPlant
    from ehservo.sim.config import RunSpec, build_plant, daq_for, read_params_file, read_run_json
    from ehservo.sim.estimators import make_estimator
    from ehservo.sim.signals import parse_load, parse_reference
    from ehservo.sim.simulation import default_daq, default_estimator

    base = read_run_json(config) if config is not None else None
    file = read_params_file(params) if params is not None else {}
    if file.get("uncertainty") is not None:
        warn(f"--params: {params} [uncertainty] is ignored by simulate (robustness and tune --vary read it); "
             f"running the nominal plant")

    tuned_on = file.get("plant")
    plant_name = plant or tuned_on or ("bench" if file.get("bench") is not None else None) or (
        base.plant.name if base else "linear3")  # a [bench] table (identified.toml) means the bench
    if tuned_on is not None and plant is not None and plant != tuned_on:
        warn(f"--params: {params} was tuned on the {tuned_on} plant; running it on {plant}")
    plant_params = file.get("params") or (base.plant.params if base else None)
    plant_obj = build_plant(plant_name, plant_params, file.get("bench"), source=f"--params: {params}")
    if (base is not None and plant is None and tuned_on is None and plant_params is base.plant.params
            and file.get("bench") is None):
        plant_obj = base.plant  # keep plant options stored in run.json

    file_ctrl = file.get("controller")
    ctrl_name = controller or (file_ctrl.name if file_ctrl else None) or (
        base.controller.name if base else "pid")
    from ehservo.control.defaults import plant_defaults

    # no gains from a file or a previous run: the plant may select defaults designed for it
    ctrl_obj = resolve_controller(
        ctrl_name, file_ctrl=file_ctrl, tuned=tuned, gains=gains, source=str(params),
        start=base.controller if base and base.controller.name == ctrl_name else None,
        defaults=plant_defaults(plant_name, ctrl_name))

    ref = option_value(parse_reference, "--reference", reference) if reference is not None else (
        base.reference if base else parse_reference("step:final=20mm,at=1s"))
    if estimator:
        est = option_value(make_estimator, "--estimator", estimator)
    else:
        est = file.get("estimator") or (base.estimator if base else None) or default_estimator(plant_obj)
    daq = (daq_for(plant_obj, file.get("daq"), source=f"--params: {params} [daq]")
           or (base.daq if base else None) or default_daq(plant_obj))
    force = option_value(parse_load, "--load", load) if load is not None else (base.load if base else None)
    if force is not None and not isinstance(plant_obj, BenchPlant):
        raise UserError(f"--load: the {plant_name} plant has no load input (only the bench models F_L)")
    from ehservo.cli._common import with_file_substeps

    integrator, substeps, tol = _integration(with_file_substeps(*integration, file.get("substeps")), base)
    deadband, deadband_given, integral, integral_given = stage_options
    stage = resolve_actuator(deadband, integral, plant_obj,
                             file.get("actuator") or (base.actuator if base else None),
                             deadband_given=deadband_given, integral_given=integral_given)
    spec = RunSpec(
        plant=plant_obj,
        controller=ctrl_obj,
        reference=ref,
        duration=dur if dur is not None else (base.duration if base else 10.0),
        ts=period if period is not None else (base.ts if base else 1e-3),
        substeps=substeps,
        integrator=integrator,
        tol=tol,
        estimator=est,
        daq=daq,
        model=base.model if base else None,
        seed=seed if seed is not None else (base.seed if base else 0),
        load=force,
        actuator=stage,
    )
    return spec, ctrl_name, plant_name


def _integration(options, base):
    """``(integrator, substeps, tol)`` from the options, completed by a --config run's own.

    The options win; a run.json's substeps or tol are kept when its integrator is the one used.
    """
    from ehservo.model.integrator import Integrator

    integrator, substeps, tol = options
    old = Integrator.resolve(base.integrator, base.substeps, base.tol) if base is not None else None
    method = integrator or ("rk4" if substeps is not None else "dp54" if tol is not None else None)
    if method is None:
        from ehservo.model.integrator import DEFAULT_METHOD

        method = old.method if old is not None else DEFAULT_METHOD
    same = old is not None and old.method == method
    if substeps is None and same:
        substeps = old.substeps
    if tol is None and same:
        tol = old.tol
    return method, substeps, tol


def _doubts(spec) -> list[str]:
    """Warnings for input that runs but is probably not what was meant."""
    from ehservo.sim.config import implausible_parameters

    out = implausible_parameters(spec.plant.params, source="plant")
    ref = spec.reference
    kind = getattr(ref, "kind", "")
    stroke = spec.plant.params.stroke
    if kind in ("step", "smoothstep"):
        if ref.at >= spec.duration:
            out.append(f"--reference: the step at {ref.at:g} s comes at or after the end of the run "
                 f"({spec.duration:g} s); no step metrics")
        if max(abs(ref.final), abs(ref.initial)) > stroke:
            out.append(f"--reference: step target {ref.final * 1e3:.4g} mm lies beyond the half stroke "
                 f"{stroke * 1e3:.4g} mm")
    elif kind == "sine" and abs(ref.amplitude) + abs(getattr(ref, "offset", 0.0)) > stroke:
        out.append(f"--reference: the sine reaches {(abs(ref.amplitude) + abs(ref.offset)) * 1e3:.4g} mm, "
             f"beyond the half stroke {stroke * 1e3:.4g} mm")
    return out


def _run(spec, out: Path, *, source: str = ""):
    """Check the size, say what is compiling or running, simulate."""
    from ehservo.core.budget import check_csv_size, check_run_size

    size = check_run_size(spec.duration, spec.ts, states=spec.plant.n_states,
                          signals=len(spec.controller.signal_names))
    if size is not None:
        check_csv_size(size, out.parent)
    from ehservo.model.integrator import Integrator

    method = Integrator.resolve(spec.integrator, spec.substeps, spec.tol).method
    compiled_now = compiling_notice([("one", spec.plant.loop_family(method), spec.controller.name)])
    long_run = size is not None and size.samples > _LONG_RUN_SAMPLES
    with working(f"simulating {spec.duration:g} s at ts {spec.ts:g} s ({size.samples if size else '?'} samples)",
                 show=long_run and not compiled_now):
        try:
            return spec.run()
        except ValueError as exc:  # a design or packing error: say which controller on which plant
            raise UserError(f"{spec.controller.name} on {spec.plant.name}{source}: {exc}") from None


def _envelope_excess(params: Optional[Path], result) -> dict | None:
    """The quantities of ``result`` beyond the ``[envelope]`` of the ``--params`` file (``None``
    without one): an identified model simulated outside what its data exercised."""
    if params is None:
        return None
    from ehservo.sim.config import read_params_file
    from ehservo.sim.envelope import run_excess

    envelope = read_params_file(params).get("envelope")
    return None if envelope is None else run_excess(envelope, result)


def _write(result, out: str, spec, *, title: str, extra: dict | None = None) -> dict[str, Any]:
    """timeseries.csv, metrics.json, run.json and response.png, moved into ``out`` together;
    ``extra`` entries are added to metrics.json (not to the returned metrics)."""
    from ehservo.core.atomic import atomic_output
    from ehservo.sim.plotting import plot_response
    from ehservo.sim.timeseries import write_timeseries_csv

    metrics = result.metrics()
    with atomic_output(out, generator=GENERATOR) as tmp:
        write_timeseries_csv(result, tmp / "timeseries.csv")
        (tmp / "metrics.json").write_text(json.dumps({**metrics, **(extra or {})}, indent=2) + "\n",
                                          encoding="utf-8")
        (tmp / "run.json").write_text(json.dumps(result.config, indent=2) + "\n", encoding="utf-8")
        plot_response(result, tmp / "response.png", title=title)
    return metrics
