"""The compiled closed loop: one controller period, and the loop over the samples.

One controller period ``ts`` of the loop (all batch members alike)::

    measure   y_meas = Q_adc(Kf x_pos + noise)                (ehservo.sim.daq)
    estimate  xh = [y, y', y'']   (true state, or an estimator fed y_meas)
    control   u = controller(Kf [r, r', r'', r'''], xh)       (ehservo.control)
    stage     u = inverse(u + z), z the integral of Kf r - y_meas  (ehservo.sim.actuator;
              off by default, and then skipped)
    limit     u = Q_dac(clip(u, -u_limit, u_limit)), flag ``clamped``
    delay     the plant receives the command of ``delay_samples`` periods ago
    integrate the plant over [t_k, t_k + ts] with that command held (ZOH):
              exactly for linear plants (x+ = Ad x + Bd u), otherwise by the integrator
              of ``integ`` (ehservo.model.integrator: adaptive DP54 or fixed RK4)

``loop`` is a template: ``ehservo.sim.codegen`` copies its source once per
(plant family, controller) pair into ``_kernels.py``, with the pair's own
compiled functions in place of the placeholders ``plant_state``, ``plant_step``,
``plant_mech`` and ``controller_step`` (``inline="always"``, so the compiler sees
one flat loop; the plant state is a tuple, kept in registers). A run thus neither
executes nor compiles the other components' code; an entry point compiles on its
first call and is cached on disk
(``docs/architecture.md``). The state source stays a run-time choice, through
the generated ``_dispatch.py`` chains.

The loop's own configuration (scale, actuator limit, data acquisition) is one
float64 array with the named layout ``LOOP_LAYOUT``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ehservo.core.layout import Layout
from ehservo.sim._dispatch import EST_FULL, estimator_predict, estimator_update
from ehservo.sim.actuator import deadband_inverse

__all__ = ["LOOP_LAYOUT", "OK", "STOPPED", "TEMPLATE_NAMES", "loop", "quantize"]

#: the loop's configuration array ``cfg``: the feedback scale Kf [V/m], the actuator limit [V],
#: the fields of ``ehservo.sim.daq.Daq`` by name and the actuator-path stage
#: (``ehservo.sim.actuator.Actuator.packed``: dead band and its smoothing band [V], integral
#: gain [1/s] and clamp [V]); and the early stop of an optimizer's candidate (``stop_above``: the
#: error index [m s, or m s^2 with ``stop_itae`` = 1] above which the run stops; inf = never)
LOOP_LAYOUT = Layout("Kf", "u_limit", "delay_samples", "noise_rms", "adc_bits", "adc_range",
                     "dac_bits", "dac_range", "u_lap", "lap_band", "ki", "i_limit", "stop_above", "stop_itae")
(_KF, _ULIM, _DELAY, _NOISE, _ADC_BITS, _ADC_RANGE, _DAC_BITS, _DAC_RANGE,
 _U_LAP, _LAP_BAND, _KI, _I_LIMIT, _STOP, _STOP_ITAE) = LOOP_LAYOUT.constants()

#: the fail index of a run that stayed finite
OK = -1
#: a run stopped early at sample k returns ``STOPPED - k`` (<= STOPPED): its error index
#: (trapezoid of |r - y|, times t for ITAE) exceeded ``stop_above`` at sample k
STOPPED = -2


@njit(cache=True, inline="always")
def quantize(v, bits, full_scale):
    """Round ``v`` to a ``bits``-bit converter over ``+/-full_scale`` (no-op for ``bits <= 0``)."""
    if bits <= 0.0:
        return v
    q = 2.0 * full_scale / 2.0**bits
    v = np.rint(v / q) * q
    if v > full_scale:
        v = full_scale
    elif v < -full_scale:
        v = -full_scale
    return v


# ------------------------------------------------------------------ the template
def _placeholder(*args):  # pragma: no cover - never called: codegen substitutes the pair's kernel
    raise TypeError("loop is a template: ehservo.sim.codegen generates one compiled copy per pair")


plant_state = plant_step = plant_mech = controller_step = _placeholder

#: the placeholders of ``loop`` and what each is replaced by (attributes of the component classes)
TEMPLATE_NAMES = {"plant_state": "state_kernel", "plant_step": "step_kernel", "plant_mech": "mech_kernel",
                  "controller_step": "kernel"}


# The loop body is one function on purpose (about 90 lines): the compiler sees one
# flat loop with the pair's kernels inlined, which is what makes it fast.
def loop(
    pp, x0, cp, cs0, est_code, ep, es0, cfg,
    ref, dist, noise, ts, integ, log_full,
    out_y, out_ym, out_u, out_clamp, out_x, out_xh, out_log,
):
    """Simulate one parameter set; return the failing sample index or ``OK`` (template)."""
    n = ref.shape[0]
    kf = cfg[_KF]
    u0 = cfg[_ULIM]
    delay = int(cfg[_DELAY])
    noise_rms = cfg[_NOISE]
    adc_bits = cfg[_ADC_BITS]
    adc_range = cfg[_ADC_RANGE]
    dac_bits = cfg[_DAC_BITS]
    dac_range = cfg[_DAC_RANGE]
    u_lap = cfg[_U_LAP]
    lap_band = cfg[_LAP_BAND]
    ki = cfg[_KI]
    i_limit = cfg[_I_LIMIT]
    zi = 0.0  # the integral term [V]
    stop = cfg[_STOP]  # the early stop (an optimizer's bound on the error index), inf = never
    stop_itae = cfg[_STOP_ITAE] != 0.0
    index = 0.0
    e_last = 0.0

    x = plant_state(x0)
    nx = len(x)  # a compile-time constant: the loops over the state unroll
    cs = cs0.copy()
    es = es0.copy()
    xe = np.zeros(3)  # what an estimator writes
    log = np.zeros(max(out_log.shape[1], 1))
    queue = np.zeros(max(delay, 1))
    head = 0
    fail = OK
    need_mech = est_code == EST_FULL or log_full  # velocity, acceleration: only when read
    for k in range(n):
        d = dist[k]
        if need_mech:
            mech = plant_mech(pp, x, d)
        else:
            mech = (x[0], 0.0, 0.0)  # state 0 is the position of every plant
        ym = quantize(kf * mech[0] + noise_rms * noise[k], adc_bits, adc_range)
        # the feedback and the reference as tuples: registers, not memory (see the plant state)
        if est_code == EST_FULL:
            xh = (kf * mech[0], kf * mech[1], kf * mech[2])
        else:
            estimator_update(est_code, ep, es, ym, ts, xe)
            xh = (xe[0], xe[1], xe[2])
        rd = (kf * ref[k, 0], kf * ref[k, 1], kf * ref[k, 2], kf * ref[k, 3])
        uc = controller_step(cp, cs, rd, xh, ts, log)
        if not math.isfinite(uc):
            fail = k
            break
        if ki != 0.0:  # the actuator-path stage (ehservo.sim.actuator), off by default
            uc += zi
        if u_lap != 0.0:
            uc = deadband_inverse(uc, u_lap, lap_band)
        clamped = 0.0
        if uc > u0:
            uc = u0
            clamped = 1.0
        elif uc < -u0:
            uc = -u0
            clamped = 1.0
        if ki != 0.0:
            ev = rd[0] - ym
            if clamped == 0.0 or (uc > 0.0) != (ev > 0.0):  # anti-windup: conditional integration
                zi += ki * ts * ev
                if zi > i_limit:
                    zi = i_limit
                elif zi < -i_limit:
                    zi = -i_limit
        uc = quantize(uc, dac_bits, dac_range)
        if delay > 0:
            ua = queue[head]
            queue[head] = uc
            head = (head + 1) % delay
        else:
            ua = uc
        if est_code != EST_FULL:
            estimator_predict(est_code, ep, es, ua, ts)
        out_y[k] = mech[0]
        out_u[k] = uc
        if stop < math.inf:  # the error index so far (the tuning cost's trapezoid rule, t from 0)
            e = abs(ref[k, 0] - mech[0])
            if stop_itae:
                e *= k * ts
            if k > 0:
                index += 0.5 * ts * (e_last + e)
            e_last = e
            if index > stop:
                fail = STOPPED - k
                break
        if log_full:
            out_ym[k] = ym / kf
            out_clamp[k] = clamped
            for j in range(out_x.shape[1]):  # the plant states (a tuple may carry more)
                out_x[k, j] = x[j]
            for j in range(3):
                out_xh[k, j] = xh[j] / kf
            for j in range(out_log.shape[1]):
                out_log[k, j] = log[j]
        if k < n - 1:
            x = plant_step(pp, x, ua, d, ts, integ)
            ok = True
            for j in range(nx):
                if not math.isfinite(x[j]):
                    ok = False
            if not ok:
                fail = k + 1
                break
    if fail != OK:
        for k in range(fail if fail >= 0 else STOPPED - fail + 1, n):
            out_y[k] = np.nan
            out_u[k] = np.nan
    return fail
