"""``--plant fmu:PATH.fmu`` for ``simulate`` and ``tune``: the pieces the commands share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ehservo.cli._common import UserError, fmu_plant, option_value, resolve_controller

__all__ = ["FmuSpec", "fmu_setup", "simulate_fmu", "fmu_study_plant", "check_fmu_study"]


@dataclass(frozen=True)
class FmuSpec:
    """What one run around an FMU plant needs (``ehservo.export.fmu_plant.simulate_fmu_plant``)."""

    plant: Any
    controller: Any
    reference: Any
    duration: float
    ts: float
    estimator: Any
    daq: Any
    model: Any
    seed: int

    def run(self, controller=None):
        """The run (with ``controller`` in place of the spec's, for tuning)."""
        from ehservo.export.fmu_plant import simulate_fmu_plant

        return simulate_fmu_plant(self.plant, controller or self.controller, self.reference,
                                  duration=self.duration, ts=self.ts, estimator=self.estimator, daq=self.daq,
                                  model=self.model, rng=self.seed)


def warn_fmu_substeps(file: dict, params) -> None:
    """A ``[simulation] substeps`` in ``--params`` cannot reach an FMU (it integrates as it was
    exported: ``ehservo export fmu --substeps``): say so rather than ignore it silently."""
    if file.get("substeps") is not None:
        from ehservo.core.warn import warn

        warn(f"--params: {params} [simulation] substeps is ignored on an FMU plant (the FMU integrates "
             f"with the sub-steps it was exported with)")


def fmu_setup(fmu, params):
    """Design model, state source and DAQ of an FMU plant from a ``--params`` file.

    The design model is the file's ``[plant]`` (Table 1 by default); the state source the
    file's ``[estimator]`` or the observer (the FMU gives only its position); the DAQ the
    file's ``[daq]`` fields over an ideal path.
    """
    from ehservo.model.parameters import SystemParameters
    from ehservo.sim.config import read_params_file
    from ehservo.sim.daq import Daq
    from ehservo.sim.estimators import Observer

    file = read_params_file(params) if params is not None else {}
    if file.get("actuator") is not None and not file["actuator"].is_off:  # as robustness refuses it
        raise UserError(f"--params: {params} has an [actuator] table; the actuator stage does not apply to "
                        f"an FMU plant")
    warn_fmu_substeps(file, params)
    model = file.get("params") or SystemParameters()
    est = file.get("estimator") or Observer()
    daq = Daq(**{**Daq().to_dict(), **(file.get("daq") or {})})
    return file, model, est, daq


def simulate_fmu(fmu, controller, gains, tuned, reference, dur, period, estimator, seed, params):
    """``ehservo simulate --plant fmu:...``: ``(spec, result, controller name, plant label)``."""
    from ehservo.control.defaults import plant_defaults
    from ehservo.sim.estimators import make_estimator
    from ehservo.sim.signals import parse_reference

    file, model, est, daq = fmu_setup(fmu, params)
    file_ctrl = file.get("controller")
    name = controller or (file_ctrl.name if file_ctrl else "pid")
    ctrl = resolve_controller(name, file_ctrl=file_ctrl, tuned=tuned, gains=gains, source=str(params),
                              defaults=plant_defaults("linear3", name))
    if estimator:
        est = option_value(make_estimator, "--estimator", estimator)
    if est.name == "full":
        raise UserError("--estimator: an FMU plant gives only its position output; use observer, fd or levant")
    ref = option_value(parse_reference, "--reference", reference) if reference is not None else \
        parse_reference("step:final=20mm,at=1s")
    spec = FmuSpec(fmu, ctrl, ref, dur if dur is not None else 10.0, period if period is not None else 1e-3,
                   est, daq, model, seed if seed is not None else 0)
    from ehservo.core.budget import check_run_size

    check_run_size(spec.duration, spec.ts, states=3, signals=len(ctrl.signal_names))
    try:
        result = spec.run()
    except ValueError as exc:
        raise UserError(f"{name} on {fmu.path.name}: {exc}") from None
    return spec, result, name, f"FMU {fmu.path.name}"


def fmu_study_plant(plant: str, fmu_io, file: dict, params, vary, uncertainty_file):
    """The plant and the uncertainty of ``robustness --plant fmu:PATH`` (``ehservo.robust.fmu``).

    The design model is ``--params [plant]`` (Table 1 by default). An FMU ehservo exported
    from its bench maps ehservo's parameter names through the bench of ``--params``; any other
    FMU takes its own parameter names. One-line ``UserError`` for every refusal.
    """
    from dataclasses import replace

    from ehservo.model.parameters import SystemParameters
    from ehservo.robust.fmu import FmuStudyPlant, fmu_space
    from ehservo.sim.config import build_plant

    fmu = fmu_plant(plant, fmu_io)
    warn_fmu_substeps(file, params)
    fmu = replace(fmu, params=file.get("params") or SystemParameters())
    bench = build_plant("bench", file.get("params"), file.get("bench"), source=f"--params: {params}") \
        if fmu.is_ehservo_bench else None
    try:
        study_plant = FmuStudyPlant.from_fmu(fmu, bench)
    except ValueError as exc:
        raise UserError(f"--plant fmu: {exc}") from None
    try:
        space = fmu_space(fmu, bench, table=file.get("uncertainty"), table_source=f"--params: {params} [uncertainty]",
                          file=uncertainty_file, vary=vary)
    except ValueError as exc:
        message = str(exc)
        if uncertainty_file is not None and message.startswith(str(uncertainty_file)):
            message = f"--uncertainty: {message}"
        raise UserError(message) from None
    return fmu, study_plant, space


def check_fmu_study(fmu, study_plant, ctrl, ts: float) -> None:
    """Before any cluster starts: the FMU steps at ``ts`` and runs a few periods in this process
    (a binary that fails to load or to initialise is one ``error:`` line here, not a failed task)."""
    from ehservo.export.fmu_plant import check_period

    try:
        check_period(fmu, ts)
    except ValueError as exc:  # "ts: ..."
        raise UserError(f"--{exc}") from None
    try:
        study_plant.warm_up(ctrl, ts)
    except Exception as exc:  # noqa: BLE001 - whatever the binary does, one line before any work
        raise UserError(f"--plant fmu: {fmu.path.name} does not run ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())})") from None
