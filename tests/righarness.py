"""ehservo's controller and state source in closed loop with the independent rig (tests/rigplant.py).

The controller side is ehservo's: the compiled controller step and estimator
kernels (called from Python, as ``ehservo.export.fmu_plant.simulate_fmu_plant``
does around an FMU), the actuator-path stage (``ehservo.sim.actuator``: integral
action, dead-band inverse) and the DAQ (noise, 12-bit ADC and DAC, computation
delay) as ``ehservo.sim.loop`` applies them, one Python iteration per controller
period. The plant side is the rig's own: ``rigplant._rhs`` integrated by
``scipy.integrate.solve_ivp`` over each period with the command held, started at
the rig's rest state. Nothing of the bench is used, so a run here is a "rig
experiment" to set against ehservo's prediction on the identified bench model.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

import rigplant

__all__ = ["RigRun", "run_on_rig"]


@dataclass(frozen=True)
class RigRun:
    """A closed-loop run on the rig: time, reference, true position, command (SI)."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray

    @property
    def iae(self) -> float:
        """``int |r - y| dt`` (trapezoid) [m s], as ``ehservo.analysis.metrics.iae``."""
        e = np.abs(self.r - self.y)
        return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(self.t)))


def _kernel(obj, attr: str):
    name = getattr(type(obj), attr, "")
    return getattr(importlib.import_module(type(obj).__module__), name) if name else None


def run_on_rig(spec, *, truth: rigplant.RigTruth = rigplant.RigTruth(), seed: int = 0) -> RigRun:
    """Run the controller of ``spec`` (an ``ehservo.sim.config.RunSpec``) on the rig.

    ``spec``'s controller, estimator, DAQ, actuator stage, reference, duration and
    period are used; its controller and estimator are designed on ``spec.model`` (or
    the nominal parameters of ``spec.plant``: the identified model), as in ehservo's
    loop. ``seed`` draws the sensor noise (``numpy.random.Generator``).
    """
    from ehservo.sim.actuator import Actuator, deadband_inverse
    from ehservo.sim.loop import quantize
    from ehservo.sim.simulation import default_daq, default_estimator, time_grid

    model = spec.model or spec.plant.params
    estimator = spec.estimator or default_estimator(spec.plant)
    daq = spec.daq or default_daq(spec.plant)
    stage = spec.actuator or Actuator()
    controller, ts = spec.controller, spec.ts
    t = time_grid(spec.duration, ts)
    n = t.size
    ref = np.asarray(spec.reference.evaluate(t), dtype=np.float64)
    noise = np.random.default_rng(seed).standard_normal(n) if daq.noise_rms > 0 else np.zeros(n)
    step = _kernel(controller, "kernel")
    update, predict = _kernel(estimator, "update_kernel"), _kernel(estimator, "predict_kernel")
    cp = np.ascontiguousarray(controller.pack(model, ts), dtype=np.float64)
    cs = np.array(np.atleast_1d(controller.initial_state(model)) if controller.n_state else np.zeros(1),
                  dtype=np.float64)
    ep = np.ascontiguousarray(np.atleast_1d(estimator.pack(model, ts)), dtype=np.float64)
    es = np.array(estimator.initial_state(), dtype=np.float64)
    packed = stage.packed(model.u0)
    u_lap, band, ki, i_limit = packed["u_lap"], packed["lap_band"], packed["ki"], packed["i_limit"]
    kf, u0 = model.Kf, model.u0
    delay = daq.delay_samples
    queue = [0.0] * max(delay, 1)
    head = 0
    log = np.zeros(max(len(controller.signal_names), 1))
    xe = np.zeros(3)
    zi = 0.0
    p10, p20 = rigplant.rest_pressures(truth)
    state = np.array([0.0, 0.0, p10, p20, 0.0, 0.0])
    y, u = np.empty(n), np.empty(n)
    for k in range(n):
        ym = quantize(truth.Kf * state[0] + daq.noise_rms * noise[k], daq.adc_bits, daq.adc_range)
        if update is None:  # the true state: the rig offers only its position
            raise ValueError("run_on_rig: the rig gives only its position; use the fd, observer or levant estimator")
        update(ep, es, ym, ts, xe)
        rd = (kf * ref[k, 0], kf * ref[k, 1], kf * ref[k, 2], kf * ref[k, 3])
        uc = step(cp, cs, rd, (xe[0], xe[1], xe[2]), ts, log)
        if not math.isfinite(uc):
            raise FloatingPointError(f"run_on_rig: non-finite command at t = {t[k]:g} s")
        if ki != 0.0:
            uc += zi
        if u_lap != 0.0:
            uc = deadband_inverse(uc, u_lap, band)
        clamped = abs(uc) > u0
        uc = min(max(uc, -u0), u0)
        if ki != 0.0:
            ev = rd[0] - ym
            if not clamped or (uc > 0.0) != (ev > 0.0):
                zi = min(max(zi + ki * ts * ev, -i_limit), i_limit)
        uc = quantize(uc, daq.dac_bits, daq.dac_range)
        if delay > 0:
            ua = queue[head]
            queue[head] = uc
            head = (head + 1) % delay
        else:
            ua = uc
        if predict is not None:
            predict(ep, es, ua, ts)
        y[k], u[k] = state[0], uc
        if k < n - 1:
            sol = solve_ivp(rigplant._rhs(truth, truth.Ka * ua), (0.0, ts), state, method="RK45", rtol=1e-6,
                            atol=[1e-9, 1e-7, 1.0, 1.0, 1e-7, 1e-5], first_step=ts / 4)
            state = sol.y[:, -1]
            state[2] = min(max(state[2], 0.0), truth.Ps)
            state[3] = min(max(state[3], 0.0), truth.Ps)
    return RigRun(t=t, r=ref[:, 0].copy(), y=y, u=u)
