"""A plain-Python implementation of the closed loop, for checking and benchmarking.

It implements the same equations as the compiled loop of ``ehservo.sim.simulation``
for linear plants with the PID or open-loop controllers, the ideal or
non-ideal data-acquisition path, the actuator-path stage (``ehservo.sim.actuator``)
and full-state feedback, written without numba
and without calling any of the compiled functions, so that a test comparing the
two catches a slip in either. It is slow on purpose (one Python iteration per
sample) and is the "plain Python loop" of ``benchmarks/bench_simulation.py``.
"""

from __future__ import annotations

import numpy as np

from ehservo.control.openloop import OpenLoop
from ehservo.control.pid import PID
from ehservo.sim.actuator import Actuator
from ehservo.sim.daq import Daq
from ehservo.model.linear import LinearPlant

__all__ = ["simulate_python"]


def _quantize(v: float, bits: int, full_scale: float) -> float:
    if bits <= 0:
        return v
    q = 2.0 * full_scale / 2.0**bits
    return float(min(max(np.rint(v / q) * q, -full_scale), full_scale))


def simulate_python(
    plant: LinearPlant,
    controller: PID | OpenLoop,
    ref: np.ndarray,
    *,
    ts: float,
    daq: Daq | None = None,
    noise: np.ndarray | None = None,
    actuator: Actuator | None = None,
) -> dict[str, np.ndarray]:
    """Simulate with a Python loop; ``ref`` is (N, 4) of r, r', r'', r''' [m].

    Returns ``{"y", "u", "clamped", "x"}`` as arrays over the N samples.
    """
    daq = daq or Daq()
    stage = actuator or Actuator()
    p = plant.params
    z_max = stage.integral_limit if stage.integral_limit is not None else p.u0
    z = 0.0
    ad, bd = plant.discretize(ts)
    n = ref.shape[0]
    noise = np.zeros(n) if noise is None else noise
    x = plant.initial_state()
    integral = 0.0
    queue = [0.0] * daq.delay_samples
    out = {"y": np.empty(n), "u": np.empty(n), "clamped": np.empty(n), "x": np.empty((n, x.size))}
    for k in range(n):
        out["x"][k] = x
        y = p.Kf * x[0]
        measured = _quantize(y + daq.noise_rms * noise[k], daq.adc_bits, daq.adc_range)
        if isinstance(controller, PID):
            e1 = p.Kf * (ref[k, 0] - x[0])
            e2 = p.Kf * (ref[k, 1] - x[1])
            u = controller.kp * e1 + controller.ki * integral + controller.kd * e2
            if not ((u > p.u0 and e1 > 0) or (u < -p.u0 and e1 < 0)):
                integral += e1 * ts
        else:
            u = controller.u[min(k, len(controller.u) - 1)]
        u += z
        if stage.deadband > 0:  # u + u_lap sign(u) outside the band, linear inside
            band = stage.band_used
            u = u + stage.deadband * (u / band if abs(u) < band else float(np.sign(u)))
        clamped = abs(u) > p.u0
        u = min(max(u, -p.u0), p.u0)
        if stage.ki > 0:
            error = p.Kf * ref[k, 0] - measured
            if not (clamped and (u > 0) == (error > 0)):
                z = min(max(z + stage.ki * ts * error, -z_max), z_max)
        u = _quantize(u, daq.dac_bits, daq.dac_range)
        if queue:
            queue.append(u)
            applied = queue.pop(0)
        else:
            applied = u
        out["y"][k] = x[0]
        out["u"][k] = u
        out["clamped"][k] = float(clamped)
        x = ad @ x + bd * applied
    return out
