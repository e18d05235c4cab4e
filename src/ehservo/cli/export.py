"""``ehservo export fmu|controller``: models and controllers as FMI 2.0 FMUs and C99 (docs/fmi.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import click

from ehservo.cli._common import (
    DEADBAND_HELP, INTEGRAL_HELP, PLANT_NAMES, UserError, app, check_name, gains_text, option_value, out_option,
    parse_deadband_option, parse_integral_option, path_option, resolve_actuator, resolve_controller,
)

GENERATOR = "ehservo export controller"
#: controllers and state sources with a C kernel (ehservo.export.controller, kept here to check before numba loads)
EXPORT_CONTROLLERS = ("dsvsc", "pid", "smc")
EXPORT_ESTIMATORS = ("fd", "levant", "observer")


@app.group()
def export() -> None:
    """Export a plant as an FMU, or a controller as C99 or an FMU."""


def _need_tools(fmu: bool) -> None:
    """A compiler (always) and fmpy (for FMUs), before any work starts."""
    from ehservo.export.build import CompilerMissing, find_compiler

    try:
        find_compiler()
    except CompilerMissing as exc:
        raise UserError(f"export: {exc}") from None
    if fmu:
        import importlib.util

        if importlib.util.find_spec("fmpy") is None:
            raise UserError("export: building an FMU needs fmpy (its FMI headers and validation); "
                            "pip install 'ehservo[fmi]'")


def _period(ts: Optional[str]) -> float:
    from ehservo.core.units import parse_time_option

    return option_value(lambda s: parse_time_option(s, name="--ts"), "--ts", ts) if ts is not None else 1e-3


def _plant(plant: Optional[str], params: Optional[Path]):
    from ehservo.sim.config import build_plant, read_params_file

    file = read_params_file(params) if params is not None else {}
    name = plant or file.get("plant") or ("bench" if file.get("bench") is not None else "linear3")
    check_name("--plant", name, PLANT_NAMES, "plant")
    return build_plant(name, file.get("params"), file.get("bench"), source=f"--params: {params}"), file


def _validated(path: Path) -> None:
    from ehservo.export.fmu import validate

    problems = validate(path)
    if problems:
        path.unlink()
        raise UserError(f"export: fmpy finds the FMU invalid: {'; '.join(problems)}")


@export.command("fmu")
@click.option("--plant", help="bench, linear3 (default) or linear5; or the one a --params tuned.toml names.")
@click.option("--params", type=path_option, help="TOML: [plant] parameters, [bench] options.")
@click.option("--ts", help="Controller period = the FMU's communication step (default 1ms).")
@click.option("--substeps", type=click.IntRange(min=1), help="RK4 sub-steps per period (bench; default 10).")
@click.option("--out", required=True, type=path_option, help="The FMU file to write (X.fmu).")
def export_fmu(plant: Optional[str], params: Optional[Path], ts: Optional[str], substeps: Optional[int],
               out: Path) -> None:
    """Write the plant as an FMI 2.0 co-simulation FMU (C sources + linux64 binary)."""
    if plant is not None:
        check_name("--plant", plant, PLANT_NAMES, "plant")
    if out.suffix != ".fmu":
        raise UserError(f"--out: an FMU file name ends in .fmu (got {out})")
    if out.is_dir():
        raise UserError(f"--out: {out} is a folder; name the .fmu file")
    period = _period(ts)
    _need_tools(fmu=True)
    plant_obj, _ = _plant(plant, params)
    from ehservo.export.fmu import plant_fmu_model, write_fmu

    try:
        model = plant_fmu_model(plant_obj, period, substeps)
        path = write_fmu(model, out)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except RuntimeError as exc:  # the C did not compile: a bug of ours, said in one line
        raise UserError(f"export: {str(exc).splitlines()[0]}") from None
    _validated(path)
    ins = [v.name for v in model.variables if v.causality == "input"]
    outs = [v.name for v in model.variables if v.causality == "output"]
    click.echo(f"{plant_obj.name} plant, ts {period:g} s: inputs {', '.join(ins)}; outputs {', '.join(outs)}; "
               f"fmpy validation passed")
    click.echo(f"wrote {path}")


@export.command("controller")
@click.option("--controller", help="pid (default), smc or dsvsc; or the one in --params.")
@click.option("--gains", help="Controller gains, e.g. 'kp=5,ki=0.5'.")
@click.option("--tuned", is_flag=True, help="The GWO-tuned gains shipped with ehservo (smc, dsvsc).")
@click.option("--params", type=path_option,
              help="TOML: [plant], optional [controller] (a tuned.toml), [estimator], [daq], [bench].")
@click.option("--plant", help="The plant whose DAQ, design model and state source the controller runs with.")
@click.option("--estimator", help="State source: observer, fd, levant (default: the plant's own; observer "
                                   "where that is the true state).")
@click.option("--ts", help="Controller period (default 1ms).")
@click.option("--target", type=click.Choice(["c", "fmu"]), default="c", show_default=True,
              help="c: C99 sources, golden vectors and Makefile; fmu: the same plus a co-simulation FMU.")
@click.option("--deadband-inverse", "deadband", help=DEADBAND_HELP)
@click.option("--integral", help=INTEGRAL_HELP)
@click.option("--out", required=True, type=out_option, help="Output folder.")
def export_controller(controller: Optional[str], gains: Optional[str], tuned: bool, params: Optional[Path],
                      plant: Optional[str], estimator: Optional[str], ts: Optional[str], target: str,
                      deadband: Optional[str], integral: Optional[str], out: str) -> None:
    """Write the controller with its state source and DAQ as C99 (ehservo_controller.h)."""
    from ehservo.core.atomic import atomic_output, check_output_dir

    check_output_dir(out, generator=GENERATOR)
    if plant is not None:
        check_name("--plant", plant, PLANT_NAMES, "plant")
    if controller is not None:
        check_name("--controller", controller, EXPORT_CONTROLLERS, "exportable controller")
    if estimator is not None:
        check_name("--estimator", estimator, EXPORT_ESTIMATORS, "state source for an exported controller")
    if gains is not None:
        gains_text("--gains", gains)
    period = _period(ts)
    stage = (parse_deadband_option(deadband) if deadband is not None else None,
             parse_integral_option(integral) if integral is not None else None, deadband is not None,
             integral is not None)
    _need_tools(fmu=target == "fmu")
    setup = _setup(controller, gains, tuned, params, plant, estimator, period, stage)
    from ehservo.export.controller import export_controller as write_c

    with atomic_output(out, generator=GENERATOR) as tmp:
        write_c(setup, tmp)
        worst = _check(tmp)
        if target == "fmu":
            from ehservo.export.controller import controller_sources
            from ehservo.export.fmu import controller_fmu_model, write_fmu

            try:
                fmu = write_fmu(controller_fmu_model(setup, controller_sources(setup)),
                                tmp / f"ehservo_{setup.controller.name}_controller.fmu")
            except RuntimeError as exc:
                raise UserError(f"export: {str(exc).splitlines()[0]}") from None
            _validated(fmu)
    what = f"{setup.controller.name} with the {setup.estimator.name} state source on the {setup.plant.name} DAQ"
    if setup.actuator is not None:
        what += " and the actuator stage"
    click.echo(f"{what}: golden vectors replayed by the compiled C, {worst}")
    click.echo(f"wrote {out}{' (C sources, golden.txt, Makefile, FMU)' if target == 'fmu' else ''}")


def _setup(controller, gains, tuned, params, plant, estimator, period, stage=(None, None, False, False)):
    from ehservo.control.defaults import plant_defaults
    from ehservo.export.controller import ControllerSetup
    from ehservo.sim.config import daq_for
    from ehservo.sim.estimators import make_estimator
    from ehservo.sim.simulation import default_daq, default_estimator

    plant_obj, file = _plant(plant, params)
    file_ctrl = file.get("controller")
    name = controller or (file_ctrl.name if file_ctrl else "pid")
    check_name("--controller", name, EXPORT_CONTROLLERS, "exportable controller")
    ctrl = resolve_controller(name, file_ctrl=file_ctrl, tuned=tuned, gains=gains, source=str(params),
                              defaults=plant_defaults(plant_obj.name, name))
    if estimator:
        est = make_estimator(estimator)
    else:
        est = file.get("estimator") or default_estimator(plant_obj)
        if est.name == "full":  # the C gets the measured position only
            est = make_estimator("observer")
    if est.name not in EXPORT_ESTIMATORS:
        raise UserError(f"--params: the state source {est.name!r} reads the plant's true state; an exported "
                        f"controller needs one of {', '.join(EXPORT_ESTIMATORS)}")
    daq = daq_for(plant_obj, file.get("daq"), source=f"--params: {params} [daq]") or default_daq(plant_obj)
    dead, integ, dead_given, integ_given = stage
    actuator = resolve_actuator(dead, integ, plant_obj, file.get("actuator"), deadband_given=dead_given,
                                integral_given=integ_given)
    try:
        return ControllerSetup(ctrl, plant_obj, est, daq, plant_obj.params, period, actuator)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _check(folder: Path) -> str:
    """Compile the export with ehs_check and replay golden.txt (double build, bitwise)."""
    import subprocess

    from ehservo.export.build import CFLAGS, find_compiler

    exe = folder / "ehs_check"
    cmd = [find_compiler(), *CFLAGS, "-o", str(exe), str(folder / "ehs_check.c"),
           str(folder / "ehservo_controller.c"), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise UserError(f"export: the exported C does not compile: {proc.stderr.strip().splitlines()[0]}")
    run = subprocess.run([str(exe), str(folder / "golden.txt"), "0"], capture_output=True, text=True)
    exe.unlink()
    if run.returncode != 0:
        raise UserError(f"export: the compiled C differs from ehservo: {' | '.join(run.stdout.split(chr(10)))}")
    return "bitwise equal to ehservo's logged commands"
