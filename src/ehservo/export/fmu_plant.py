"""Any FMI 2.0 co-simulation FMU as the plant of a closed loop (``--plant fmu:PATH.fmu``).

fmpy reads the model description, loads the binary and steps it (``fmpy.fmi2.FMU2Slave``);
ehservo maps the FMU's command input and position output (``--fmu-io 'u=NAME,y=NAME'``,
defaults ``u`` and ``x_pos``) and runs the controller side of its loop around it: the same
compiled controller and state-source kernels and the same DAQ as ``ehservo.sim.loop``, one
Python iteration per controller period, one ``doStep`` of length ``ts`` per period with the
command held. The plant's parameters are the FMU's; the controller is designed on the nominal
model (``--params [plant]``, Table 1 by default). With an exported ehservo plant FMU the loop
gives ehservo's compiled result bit for bit (tests/test_fmu_plant.py); it is slower than the
compiled path by the factor measured in docs/fmi.md.
"""

from __future__ import annotations

import importlib
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["FmuIO", "FmuPlant", "check_period", "parse_fmu_io", "simulate_fmu_plant", "simulate_fmu_batch",
           "unzipped"]


@dataclass(frozen=True)
class FmuIO:
    """The FMU's command input ``u`` [V] and position output ``y`` [m] by variable name."""

    u: str = "u"
    y: str = "x_pos"


def parse_fmu_io(text: str | None) -> FmuIO:
    """``'u=NAME,y=NAME'`` (either may be left out) as ``FmuIO``.

    Examples
    --------
    >>> parse_fmu_io("u=valve_cmd")
    FmuIO(u='valve_cmd', y='x_pos')
    >>> parse_fmu_io("z=1")
    Traceback (most recent call last):
    ...
    ValueError: unknown key 'z' in 'z=1'; write 'u=NAME,y=NAME'
    """
    if not text:
        return FmuIO()
    values: dict[str, str] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value:
            raise ValueError(f"item {item!r} of {text!r} is not NAME=VARIABLE; write 'u=NAME,y=NAME'")
        if key not in ("u", "y"):
            raise ValueError(f"unknown key {key!r} in {text!r}; write 'u=NAME,y=NAME'")
        values[key] = value
    return FmuIO(**values)


@dataclass(frozen=True)
class FmuPlant:
    """A co-simulation FMU with its command input and position output (checked at construction).

    Raises ``ValueError`` naming the problem: not an FMU, model exchange only, a mapped variable
    missing or of the wrong causality.
    """

    path: Path
    io: FmuIO = FmuIO()
    #: the nominal design model of the controllers run on it (Table 1 by default)
    params: object = None
    name: str = "fmu"
    #: ``(name, value)`` start values set before the FMU's initialisation (a robustness sample);
    #: each must be a real parameter (``tunable_parameters``)
    starts: tuple = ()
    _md: object = field(default=None, repr=False, compare=False)

    #: the state source and DAQ of runs that name none (the FMU gives only its position)
    default_estimator_name = "observer"
    default_daq_name = "ideal"
    family = "fmu"
    n_states = 1

    def __post_init__(self) -> None:
        from fmpy import read_model_description

        from ehservo.model.parameters import SystemParameters

        path = Path(self.path)
        object.__setattr__(self, "path", path)
        if self.params is None:
            object.__setattr__(self, "params", SystemParameters())
        md = self._md  # a copy (dataclasses.replace) keeps the description read and checked once
        if md is None:
            if not path.is_file():
                raise ValueError(f"--plant fmu:{path}: no such file")
            if not zipfile.is_zipfile(path):
                raise ValueError(f"--plant fmu:{path}: not an FMU (an FMU is a zip file with a modelDescription.xml)")
            try:
                md = read_model_description(str(path), validate=False)
            except Exception as exc:  # fmpy's own error for a broken archive or description
                raise ValueError(f"--plant fmu:{path}: not a readable FMU ({' '.join(str(exc).split())})") from None
            if md.coSimulation is None:
                raise ValueError(f"--plant fmu:{path}: a model-exchange-only FMU; ehservo steps co-simulation FMUs "
                                 f"(export it for co-simulation)")
            import fmpy

            platforms = fmpy.supported_platforms(str(path))
            if fmpy.platform not in platforms:
                raise ValueError(f"--plant fmu:{path}: no binary for this platform ({fmpy.platform}; it has: "
                                 f"{', '.join(platforms) or 'none'}); rebuild it here from its sources")
        by_name = {v.name: v for v in md.modelVariables}
        for role, name, causality in (("u", self.io.u, "input"), ("y", self.io.y, "output")):
            var = by_name.get(name)
            if var is None or var.causality != causality or var.type != "Real":
                have = ", ".join(v.name for v in md.modelVariables if v.causality == causality and v.type == "Real")
                raise ValueError(f"--fmu-io: {path.name} has no real {causality} {name!r} for {role} "
                                 f"(its real {causality}s: {have or 'none'})")
        object.__setattr__(self, "_md", md)
        object.__setattr__(self, "starts", tuple((str(n), float(v)) for n, v in self.starts))
        known = self.tunable_parameters()
        for n, _ in self.starts:
            if n not in known:
                raise ValueError(f"{n}: not a real parameter of {path.name} (its real parameters: "
                                 f"{', '.join(known) or 'none'})")

    def tunable_parameters(self) -> dict[str, tuple[float, str]]:
        """The FMU's real parameters whose start value can be set before initialisation
        (causality ``parameter``, variability ``fixed`` or ``tunable``): name -> (start, unit)."""
        out = {}
        for v in self._md.modelVariables:
            if v.type == "Real" and v.causality == "parameter" and v.variability in ("fixed", "tunable"):
                unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None) or ""
                out[v.name] = (float(v.start) if v.start is not None else math.nan, unit)
        return out

    @property
    def is_ehservo_bench(self) -> bool:
        """Whether ehservo exported it from its bench (``ehservo export fmu --plant bench``)."""
        return (self._md.generationTool or "").startswith("ehservo") and self._md.modelName == "ehservo_bench"

    @property
    def model_description(self):
        """fmpy's model description."""
        return self._md

    def vr(self, name: str) -> int:
        """Value reference of variable ``name``."""
        return next(v.valueReference for v in self._md.modelVariables if v.name == name)

    def to_dict(self) -> dict:
        out = {"kind": "fmu", "path": str(self.path), "io": {"u": self.io.u, "y": self.io.y},
               "model": self._md.modelName}
        if self.starts:
            out["starts"] = dict(self.starts)
        return out


_UNZIPPED: dict[tuple, str] = {}


def unzipped(path: Path) -> str:
    """The FMU extracted once per process (and file version), removed at the process's exit.

    fmpy's ``extract`` makes a new temporary folder per call and never removes it; a study or a
    tuning runs the FMU thousands of times.
    """
    import atexit
    import shutil

    from fmpy import extract

    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _UNZIPPED:
        folder = extract(str(path))
        atexit.register(shutil.rmtree, folder, True)
        _UNZIPPED[key] = folder
    return _UNZIPPED[key]


def _callbacks(messages: list[str]):
    """FMI callbacks whose logger keeps the FMU's messages (for the error) instead of printing them."""
    from fmpy import fmi2

    def log(env, name, status, category, message):
        messages.append((message or b"").decode("utf-8", "replace"))

    cb = fmi2.fmi2CallbackFunctions()
    cb.logger = fmi2.fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
    cb.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
    return cb


def check_period(plant: FmuPlant, ts: float) -> None:
    """An FMU exported by ehservo steps in whole periods of its exported ``ts``: say so before the run."""
    md = plant.model_description
    step = getattr(md.defaultExperiment, "stepSize", None) if md.defaultExperiment is not None else None
    if not (md.generationTool or "").startswith("ehservo") or not step:
        return
    ratio = ts / float(step)
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * max(round(ratio), 1):
        raise ValueError(f"ts: {plant.path.name} was exported for ts = {float(step):g} s and steps in whole "
                         f"periods of it (got ts = {ts:g} s); give --ts {float(step):g} or export it again")


def _kernel(obj, attr: str):
    name = getattr(type(obj), attr, "")
    return getattr(importlib.import_module(type(obj).__module__), name) if name else None


def simulate_fmu_plant(plant: FmuPlant, controller, reference, *, duration: float = 10.0, ts: float = 1e-3,
                       estimator=None, daq=None, model=None, rng: int = 0):
    """One closed loop around the FMU; a ``SimulationResult`` like ``ehservo.sim.simulation.simulate``.

    The loop of ``ehservo.sim.loop`` for one period, in Python around the compiled kernels::

        y_meas = Q_adc(Kf y_fmu + noise);  xh = update(y_meas);  u = Q_dac(clip(controller))
        ua = u delayed;  predict(ua);  FMU: set u = ua, doStep(t, ts)
    """
    from fmpy.fmi2 import FMU2Slave

    from ehservo.model.parameters import SystemParameters
    from ehservo.sim.daq import Daq
    from ehservo.sim.estimators import Observer
    from ehservo.sim.loop import quantize
    from ehservo.sim.simulation import (SimulationError, SimulationResult, _controller_state, _reference_table,
                                        time_grid)

    model = model or plant.params or SystemParameters()
    estimator = estimator or Observer()
    daq = daq or Daq()
    if estimator.name == "full":
        raise ValueError("estimator: an FMU plant gives only its position output; use observer, fd or levant")
    t = time_grid(duration, ts)
    ref = _reference_table(reference, duration, ts)
    n = t.size
    noise = np.random.default_rng(rng).standard_normal(n) if daq.noise_rms > 0 else np.zeros(n)
    step = _kernel(controller, "kernel")
    update, predict = _kernel(estimator, "update_kernel"), _kernel(estimator, "predict_kernel")
    cp = np.ascontiguousarray(controller.pack(model, ts), dtype=np.float64)
    cs = np.array(_controller_state(controller, model), dtype=np.float64)
    ep = np.ascontiguousarray(np.atleast_1d(estimator.pack(model, ts)), dtype=np.float64)
    es = np.array(estimator.initial_state(), dtype=np.float64)
    kf, u0 = model.Kf, model.u0
    delay = daq.delay_samples
    queue = [0.0] * max(delay, 1)
    head = 0
    n_log = len(controller.signal_names)
    log = np.zeros(max(n_log, 1))
    xe = np.zeros(3)
    out_y, out_u, out_ym = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    out_clamp, out_xh, out_log = np.zeros(n), np.zeros((n, 3)), np.zeros((n, n_log))

    md = plant.model_description
    check_period(plant, ts)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped(plant.path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ehservo_plant")
    vr_u, vr_y = [plant.vr(plant.io.u)], [plant.vr(plant.io.y)]
    messages: list[str] = []
    callbacks = _callbacks(messages)
    try:
        slave.instantiate(callbacks=callbacks)
        if plant.starts:
            slave.setReal([plant.vr(n) for n, _ in plant.starts], [v for _, v in plant.starts])
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        fail = None
        for k in range(n):
            y = slave.getReal(vr_y)[0]
            ym = quantize(kf * y + daq.noise_rms * noise[k], daq.adc_bits, daq.adc_range)
            update(ep, es, ym, ts, xe)
            xh = (xe[0], xe[1], xe[2])
            rd = (kf * ref[k, 0], kf * ref[k, 1], kf * ref[k, 2], kf * ref[k, 3])
            uc = step(cp, cs, rd, xh, ts, log)
            if not math.isfinite(uc) or not math.isfinite(y):
                fail = k
                break
            clamped = 0.0
            if uc > u0:
                uc, clamped = u0, 1.0
            elif uc < -u0:
                uc, clamped = -u0, 1.0
            uc = quantize(uc, daq.dac_bits, daq.dac_range)
            if delay > 0:
                ua = queue[head]
                queue[head] = uc
                head = (head + 1) % delay
            else:
                ua = uc
            if predict is not None:
                predict(ep, es, ua, ts)
            out_y[k], out_u[k], out_ym[k], out_clamp[k] = y, uc, ym / kf, clamped
            out_xh[k] = np.array(xh) / kf
            out_log[k] = log[:n_log]
            if k < n - 1:
                slave.setReal(vr_u, [float(ua)])
                slave.doStep(currentCommunicationPoint=float(t[k]), communicationStepSize=ts)
        slave.terminate()
    except Exception as exc:  # fmpy raises on an FMU error status
        if type(exc).__name__ == "FMICallException":
            said = f": {messages[-1]}" if messages else ""
            err = SimulationError(f"simulation: the FMU reported an error ({' '.join(str(exc).split())}){said}")
            err.fmu_message = messages[-1] if messages else ""  # for a caller that tells errors apart
            if "dostep" in str(exc).lower():
                err.step_end = float(t[min(k + 1, n - 1)])  # the end of the step the FMU refused
            raise err from None
        raise
    finally:
        slave.freeInstance()
    if fail is not None:
        err = SimulationError(f"simulation: the loop became non-finite at t = {t[fail]:.6g} s")
        err.time = float(t[fail])  # where it failed (simulate_fmu_batch, the robustness study)
        raise err
    signals = {name: out_log[:, j] for j, name in enumerate(controller.signal_names)}
    signals["clamped"] = out_clamp
    if not daq.is_ideal:
        signals["y_meas"] = out_ym
    for j, name in enumerate(("est_pos", "est_vel", "est_acc")):
        signals[name] = out_xh[:, j]
    signals[plant.io.y] = out_y.copy()
    config = {"plant": plant.to_dict(), "controller": controller.to_dict(), "reference": reference.to_dict()
              if hasattr(reference, "to_dict") else str(reference), "estimator": estimator.to_dict(),
              "daq": daq.to_dict(), "model": model.to_dict(), "duration": duration, "ts": ts, "seed": rng}
    return SimulationResult(t=t, r=ref[:, 0].copy(), y=out_y, u=out_u, e=ref[:, 0] - out_y, signals=signals,
                            config=config, reference=reference)


def simulate_fmu_batch(plant: FmuPlant, controllers, reference, *, duration: float, ts: float, estimator=None,
                       daq=None, model=None, rng: int = 0):
    """The runs of ``controllers`` one after the other (an FMU instance is not thread-safe in
    general): a ``BatchResult`` as ``simulate_batch(..., log=False)`` gives, failed runs NaN."""
    from ehservo.sim.simulation import BatchResult, SimulationError, _grid, _reference_column

    t = _grid(duration, ts)
    b = len(controllers)
    y, u = np.full((b, t.size), np.nan), np.full((b, t.size), np.nan)
    failed, fail_time = np.zeros(b, dtype=bool), np.full(b, np.nan)
    for i, ctrl in enumerate(controllers):
        try:
            res = simulate_fmu_plant(plant, ctrl, reference, duration=duration, ts=ts, estimator=estimator,
                                     daq=daq, model=model, rng=rng)
        except SimulationError as exc:
            failed[i] = True
            fail_time[i] = getattr(exc, "time", t[0])
            continue
        y[i], u[i] = res.y, res.u
    return BatchResult(t=t, r=_reference_column(reference, duration, ts), y=y, u=u, failed=failed,
                       fail_time=fail_time)
