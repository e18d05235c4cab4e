"""The bench integrated with error control: Dormand-Prince 5(4) inside each controller period.

The loop's bench kernels (``BenchPlant.kernel_module``, ``ehservo.model.bench_loop``) step
with ``"rk4"`` (``bench.bench_step``: fixed sub-steps, bit for bit the integrator of earlier
versions) or ``"dp54"`` (``dp54_period`` below), one loop per integrator; the loop's state
tuple is ``bench_loop_state``'s.

Method (Dormand & Prince 1980; Hairer, Norsett & Wanner, *Solving ODEs I*, §II.5 and
§II.4 for the step-size control)::

    7 stages, FSAL (the last stage is the first of the next step): 6 right-hand sides
    per step, 5th-order solution, embedded 4th-order one for the error estimate
    err_i = h sum_j e_j k_j,i            (e = b5 - b4, the DOPRI5 coefficients)
    ||err|| = max_i |err_i| / (tol * scale_i)
    scale = (V0 / Ap [m], Q_rated / Ap [m/s], Ps, Ps [Pa], 1, omega_sv [1/s])
    accept if ||err|| <= 1;  h_new = h * min(5, max(0.2, 0.9 ||err||^(-1/5)))
    (no growth right after a rejection)

Why this method for this plant (docs/bench.md, "Integration", gives the measurements):
the stiffness is local and moderate. The fast eigenvalues are the orifice's laminar
region near zero pressure drop with a chamber at its dead volume (1.8e4 1/s, only at a
stop with the valve open), the friction smoothing near zero velocity (5.2e3 1/s) and
the hydraulic mode (0.7-1.2e3 rad/s); most of the time accuracy, not stability, sets
the step, and an explicit 5th-order pair takes it 2-3x longer than RK4 at the same
error. Where a fast eigenvalue is active, the error estimate itself limits the step
to DOPRI5's stability region (|h lambda| < 3.3 on the real axis), so a stiffer plant
(smaller dead volume, higher bulk modulus) runs without a sub-step setting: it only
costs more right-hand sides while it is stiff. A linearly implicit method would need
the 6x6 Jacobian and a factorisation per step, more than the 6 right-hand sides of a
step here.

The period boundaries: the command is held over a period (ZOH) and changes at its
end, so each period restarts the stages at the new command; the step-size proposal
carries over (the 8th entry of the loop's state tuple, which the loop neither logs nor
shows), and so does the last stage, the right-hand side at the period's end: only the
spool's acceleration depends on the command (``spool_acceleration``), so the new first
stage is the old last one with that entry recomputed, bit for bit a fresh evaluation
(not after a projection moved the state, a flushed subnormal, a changed load, or
without valve dynamics), one right-hand side per period fewer (``_period``). The last
steps of a period share the time left equally (no sliver step). Contacts: the piston's and the spool's stops, the spool's
speed limit and the pressure bounds (0 and Ps). A trial step, accepted or not, in which
a state reaches one is redone up to the contact (``_contact``: the earlier of the
chord's and the tangent's estimates, so that the redone step stays short of the kink
the clamped right-hand side has at the limit); a redone step that ends within one
tolerance unit of the limit puts the state on it (``_reached``; at a stop the outward
velocity is lost: inelastic impact), otherwise the next step locates the contact
again. After every step the state is projected onto the admissible set (stops,
pressures in [0, Ps]), and a projection that moved the state restarts the stages.
(Before the pressure bounds were contacts, an open-loop run of full reversing
commands was off by 98.6 um: the steps collapsed onto each bound and the projection
moved the state by the overshoot; now 0.11 um, tests/test_bench_integrator.py.)

State tuples are combined by the small helpers below (``_axpy``, ``_lc*``): a plant
state more means one more line in each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ehservo.model.bench import _flush
from ehservo.model.bench_equations import (
    _AP, _F_PLIM, _F_VALVE, _PS, _QR, _SRATE, _STROKE, _V0, _WSV, _XVMAX,
    _derivs, _project, _spool_command, _unpack, bench_mech, spool_acceleration,
)

__all__ = ["bench_loop_state", "bench_mech", "dp54_period", "loop_period", "replay", "N_STATES"]

#: plant states the helpers combine (the loop's tuple has eleven more: ``bench_loop_state``)
N_STATES = 7
#: memory exponent of the PI step-size controller (Hairer, Norsett & Wanner I, §II.4: 0.04
#: for DOPRI5; it damps the step-size oscillation where stability limits the step)
_BETA = 0.04
#: most steps of one period before the run fails (NaN): a step-size collapse
_MAX_STEPS = 100000

# Dormand-Prince 5(4) (DOPRI5) coefficients
_A21 = 1.0 / 5.0
_A31, _A32 = 3.0 / 40.0, 9.0 / 40.0
_A41, _A42, _A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
_A51, _A52, _A53, _A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
_A61, _A62, _A63, _A64, _A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
_B1, _B3, _B4, _B5, _B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
_E1, _E3, _E4, _E5, _E6, _E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0,
                                22.0 / 525.0, -1.0 / 40.0)


# ------------------------------------------------------------------ tuple arithmetic
@njit(cache=True, inline="always")
def _rhs(q, s, xc, load):
    return _derivs(q, s[0], s[1], s[2], s[3], s[4], s[5], s[6], xc, load)


@njit(cache=True, inline="always")
def _axpy(x, h, d):
    """``x + h d``."""
    return (x[0] + h * d[0], x[1] + h * d[1], x[2] + h * d[2], x[3] + h * d[3], x[4] + h * d[4],
            x[5] + h * d[5], x[6] + h * d[6])


@njit(cache=True, inline="always")
def _lc2(a, k, b, m):
    return (a * k[0] + b * m[0], a * k[1] + b * m[1], a * k[2] + b * m[2], a * k[3] + b * m[3],
            a * k[4] + b * m[4], a * k[5] + b * m[5], a * k[6] + b * m[6])


@njit(cache=True, inline="always")
def _lc3(a, k, b, m, c, n):
    return _axpy(_lc2(a, k, b, m), c, n)


@njit(cache=True, inline="always")
def _lc4(a, k, b, m, c, n, d, o):
    return _axpy(_lc3(a, k, b, m, c, n), d, o)


@njit(cache=True, inline="always")
def _lc5(a, k, b, m, c, n, d, o, e, p):
    return _axpy(_lc4(a, k, b, m, c, n, d, o), e, p)


@njit(cache=True, inline="always")
def _lc6(a, k, b, m, c, n, d, o, e, p, f, r):
    return _axpy(_lc5(a, k, b, m, c, n, d, o, e, p), f, r)


@njit(cache=True, inline="always")
def _norm(err, w):
    """``max_i |err_i| w_i`` (NaN if any entry is NaN)."""
    m = 0.0
    for i in range(N_STATES):
        v = abs(err[i]) * w[i]
        if not v <= m:
            m = v
    return m


@njit(cache=True, inline="always")
def _moved(a, b):
    """True if the tuples differ (a projection or an impact moved the state)."""
    for i in range(N_STATES):
        if a[i] != b[i]:
            return True
    return False


@njit(cache=True, inline="always")
def _contact(old, new, d0, h, lim):
    """Fraction in (0, 1] of a step of length ``h`` at which ``old -> new`` reaches ``+/-lim`` from
    inside, else 2: the earlier of the chord's and the tangent's (``d0``, the derivative at
    ``old``) estimates.

    A state converging onto a limit (a pressure onto Ps in the orifice's laminar region)
    is concave there and the chord locates the contact late, a state accelerating into it
    convex and the tangent late; the earlier estimate keeps the step redone up to the
    contact short of the kink that the clamped right-hand side has at the limit, so that
    the redone step is smooth and its error estimate passes.
    """
    th = 2.0
    if new > lim and old < lim:
        th = (lim - old) / (new - old)
        if d0 > 0.0:
            th = min(th, (lim - old) / (h * d0))
    elif new < -lim and old > -lim:
        th = (-lim - old) / (new - old)
        if d0 < 0.0:
            th = min(th, (-lim - old) / (h * d0))
    return th


@njit(cache=True, inline="always")
def _reached(v, lim, up, wi):
    """True if ``v`` is at most one tolerance unit (``1 / wi``) inside ``+lim`` (``up``) or ``-lim``.

    A step redone up to a contact located by linear interpolation ends near the limit, not
    on it; within the tolerance the state is put on the limit, otherwise the integration
    goes on and the next step locates the contact again (a secant iteration).
    """
    if up:
        return v * wi >= lim * wi - 1.0
    return v * wi <= 1.0 - lim * wi


@njit(cache=True, inline="always")
def _weights(q, tol):
    """``1 / (tol * scale_i)`` of the error norm (see the module docstring)."""
    ap = q[_AP]
    ps = q[_PS]
    w = q[_WSV] if q[_F_VALVE] != 0.0 else 1.0
    return (ap / (tol * q[_V0]), ap / (tol * q[_QR]), 1.0 / (tol * ps), 1.0 / (tol * ps), 1.0 / tol,
            1.0 / (tol * w), 1.0 / (tol * ps))


# ------------------------------------------------------------------ one period
@njit(cache=True)
def dp54_period(pp, x, h, lerr, u, load, ts, tol, beta=_BETA):
    """The bench state ``x`` (tuple) advanced over ``ts`` with ``u`` and ``load`` held.

    ``h`` is the step-size proposal (<= 0: none yet), ``lerr`` the log of the last
    accepted error norm (the PI controller's memory; 0 at the start), ``beta`` the
    controller's memory exponent. Returns ``(state, h_next, lerr_next, right-hand sides,
    rejected steps)``; the state is NaN if the step size collapsed.
    """
    nan = math.nan
    out = _period(pp, x, h, lerr, u, load, ts, tol, beta, (nan, nan, nan, nan, nan, nan, nan), nan, False)
    return out[0], out[1], out[2], out[3], out[4]


@njit(cache=True)
def _period(pp, x, h, lerr, u, load, ts, tol, beta, k_end, load_end, fsal):
    """``dp54_period`` carrying the derivative at the period's end into the next period.

    ``k_end`` is the right-hand side at ``x`` with the previous period's command and load
    ``load_end``, valid if ``fsal``: the first stage of this period is then ``k_end`` with the
    spool's acceleration recomputed at the new command (``spool_acceleration``: the only
    entry that depends on it), the same bits as a fresh evaluation, one right-hand side
    fewer (valve dynamics on, the same load). Returns ``dp54_period``'s tuple and
    ``(k_end, fsal)`` of the new state.
    """
    alpha = 0.2 - 0.75 * beta
    q = _unpack(pp)
    xc = _spool_command(q, u)
    x0, x1, x2, x3, x4, x5, x6 = x
    if q[_F_VALVE] == 0.0:  # proportional valve: the spool follows the command
        x4 = xc
        x5 = 0.0
    s = (x0, x1, x2, x3, x4, x5, x6)
    w = _weights(q, tol)
    stroke = q[_STROKE]
    xvmax = q[_XVMAX]
    vr = q[_SRATE]  # inf without a spool rate limit
    # pressure bounds [0, Ps] as contacts (a chamber cavitating or at the relief pressure):
    # |P - Ps/2| reaching Ps/2; off (never crossed) without pressure limits
    half = 0.5 * q[_PS] if q[_F_PLIM] != 0.0 else math.inf
    if not h > 0.0:
        h = 0.25 * ts
    if fsal and load == load_end and q[_F_VALVE] != 0.0:
        k1 = (k_end[0], k_end[1], k_end[2], k_end[3], k_end[4], spool_acceleration(q, x4, x5, xc), k_end[6])
        nf = 0
    else:
        k1 = _rhs(q, s, xc, load)
        nf = 1
    nrej = 0
    t = 0.0
    split = False  # redoing an accepted step up to a contact
    hsplit = 0.0
    hit_p = False
    hit_v = False
    hit_r = False
    hit_1 = False
    hit_2 = False
    hit_6 = False
    up_p = False
    up_v = False
    up_1 = False
    up_2 = False
    up_6 = False
    grow = True
    done = False
    k7 = k1
    for _ in range(_MAX_STEPS):
        rem = ts - t
        if split:
            hs = hsplit
            last = False
        elif h >= rem:
            hs = rem
            last = True
        else:  # the steps left in the period share its rest equally
            hs = rem / math.ceil(rem / h)
            last = False
        k2 = _rhs(q, _axpy(s, hs * _A21, k1), xc, load)
        k3 = _rhs(q, _axpy(s, hs, _lc2(_A31, k1, _A32, k2)), xc, load)
        k4 = _rhs(q, _axpy(s, hs, _lc3(_A41, k1, _A42, k2, _A43, k3)), xc, load)
        k5 = _rhs(q, _axpy(s, hs, _lc4(_A51, k1, _A52, k2, _A53, k3, _A54, k4)), xc, load)
        k6 = _rhs(q, _axpy(s, hs, _lc5(_A61, k1, _A62, k2, _A63, k3, _A64, k4, _A65, k5)), xc, load)
        y = _axpy(s, hs, _lc5(_B1, k1, _B3, k3, _B4, k4, _B5, k5, _B6, k6))
        k7 = _rhs(q, y, xc, load)
        nf += 6
        en = hs * _norm(_lc6(_E1, k1, _E3, k3, _E4, k4, _E5, k5, _E6, k6, _E7, k7), w)
        if not split:  # a contact inside the trial step (accepted or not): redo it up to the contact
            tp = _contact(s[0], y[0], k1[0], hs, stroke)
            tv = _contact(s[4], y[4], k1[4], hs, xvmax)
            tr = _contact(s[5], y[5], k1[5], hs, vr)
            t1 = _contact(s[2] - half, y[2] - half, k1[2], hs, half)
            t2 = _contact(s[3] - half, y[3] - half, k1[3], hs, half)
            t6 = _contact(s[6] - half, y[6] - half, k1[6], hs, half)
            theta = min(min(min(tp, tv), tr), min(min(t1, t2), t6))
            if theta <= 1.0:
                split = True
                hsplit = theta * hs
                hit_p = tp == theta
                hit_v = tv == theta
                hit_r = tr == theta and not hit_v
                hit_1 = t1 == theta
                hit_2 = t2 == theta
                hit_6 = t6 == theta
                up_p = y[0] > 0.0
                up_v = y[4] > 0.0 if hit_v else y[5] > 0.0
                up_1 = y[2] > half
                up_2 = y[3] > half
                up_6 = y[6] > half
                # the proposal after the contact: the trial's length (a trial that failed its
                # error test across the contact failed on the kink there: counted as rejected)
                h = hs
                if not en <= 1.0:
                    nrej += 1
                continue
        if not en <= 1.0:  # rejected (or NaN: the step shrinks until h underflows)
            nrej += 1
            split = False
            fac = 0.2 if en != en else max(0.2, 0.9 * math.exp(-0.2 * math.log(en)))
            h = hs * fac
            grow = False
            if not h > 1e-14 * ts:
                break
            continue
        # accepted
        t += hs
        z = _project(q, y[0], y[1], y[2], y[3], y[4], y[5], y[6])
        if split:  # at the contact (if the step reached it within its tolerance): on the limit, exactly
            z0, z1, z2, z3, z4, z5, z6 = z
            if hit_p and _reached(z0, stroke, up_p, w[0]):  # the impact: outward velocity lost
                z0 = stroke if up_p else -stroke
                z1 = 0.0
            if hit_v and _reached(z4, xvmax, up_v, w[4]):
                z4 = xvmax if up_v else -xvmax
                z5 = 0.0
            elif hit_r and _reached(z5, vr, up_v, w[5]):  # the spool at its speed limit
                z5 = vr if up_v else -vr
            # a pressure on its bound (its derivative is then held there, bench_equations._derivs)
            if hit_1 and _reached(z2 - half, half, up_1, w[2]):
                z2 = 2.0 * half if up_1 else 0.0
            if hit_2 and _reached(z3 - half, half, up_2, w[3]):
                z3 = 2.0 * half if up_2 else 0.0
            if hit_6 and _reached(z6 - half, half, up_6, w[6]):
                z6 = 2.0 * half if up_6 else 0.0
            z = (z0, z1, z2, z3, z4, z5, z6)
            split = False
        else:
            le = math.log(max(en, 1e-4))
            fac = min(5.0, max(0.2, 0.9 * math.exp(beta * lerr - alpha * le)))
            lerr = le
            if not grow and fac > 1.0:
                fac = 1.0
            h = hs * fac
            grow = True
        if last:
            s = z
            fsal = not _moved(z, y)  # k7 is the derivative at the period's end
            done = True
            break
        if _moved(z, y):  # the state was moved: the last stage is not its derivative
            k1 = _rhs(q, z, xc, load)
            nf += 1
        else:
            k1 = k7
        s = z
    if not (done and h > 1e-14 * ts):
        nan = math.nan
        return (nan, nan, nan, nan, nan, nan, nan), 0.0, 0.0, nf, nrej, k1, load, False
    f = (_flush(s[0]), _flush(s[1]), _flush(s[2]), _flush(s[3]), _flush(s[4]), _flush(s[5]), _flush(s[6]))
    return f, h, lerr, nf, nrej, k7, load, fsal and not _moved(f, s)


# ------------------------------------------------------------------ the loop's kernels
@njit(cache=True, inline="always")
def bench_loop_state(x0):
    """The loop's state tuple (18 entries): the 7 bench states, the step-size proposal (0:
    none yet), the step-size controller's memory, the right-hand side at the state, the load
    it was evaluated with, and 1 if it is valid (``_period``; 0 at the start)."""
    return (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, inline="always")
def loop_period(pp, x, u, load, ts, tol):
    """One period of the loop's state tuple (``bench_loop_state``) by ``_period``."""
    s, h, lerr, _, _, k, ld, ok = _period(pp, (x[0], x[1], x[2], x[3], x[4], x[5], x[6]), x[7], x[8], u, load,
                                          ts, tol, _BETA, (x[9], x[10], x[11], x[12], x[13], x[14], x[15]),
                                          x[16], x[17] != 0.0)
    return (s[0], s[1], s[2], s[3], s[4], s[5], s[6], h, lerr, k[0], k[1], k[2], k[3], k[4], k[5], k[6], ld,
            1.0 if ok else 0.0)


@njit(cache=True)
def _replay(pp, x0, u, load, ts, tol, beta, out_x, counts):
    s = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6])
    h = 0.0
    lerr = 0.0
    nf = 0
    nrej = 0
    nan = math.nan
    k_end = (nan, nan, nan, nan, nan, nan, nan)
    load_end = nan
    fsal = False
    for j in range(N_STATES):
        out_x[0, j] = s[j]
    for k in range(u.shape[0]):
        s, h, lerr, f, r, k_end, load_end, fsal = _period(pp, s, h, lerr, u[k], load[k], ts, tol, beta, k_end,
                                                          load_end, fsal)
        nf += f
        nrej += r
        for j in range(N_STATES):
            out_x[k + 1, j] = s[j]
    counts[0] = nf
    counts[1] = nrej


def replay(pp: np.ndarray, x0: np.ndarray, u: np.ndarray, load: np.ndarray, ts: float,
           tol: float, *, beta: float = _BETA) -> tuple[np.ndarray, int, int]:
    """The bench over the held commands ``u[k]`` and loads ``load[k]``, as the loop steps it.

    Returns the states ``(len(u) + 1, 7)`` from ``x0``, the number of right-hand
    sides and of rejected steps: the counters of a closed-loop run, replayed
    from its applied commands (the same arithmetic, hence the same bits).
    """
    u = np.ascontiguousarray(u, dtype=np.float64)
    load = np.ascontiguousarray(np.broadcast_to(np.asarray(load, dtype=np.float64), u.shape))
    out = np.empty((u.size + 1, N_STATES))
    counts = np.zeros(2, dtype=np.int64)
    _replay(np.ascontiguousarray(pp, dtype=np.float64), np.ascontiguousarray(x0, dtype=np.float64), u, load,
            float(ts), float(tol), float(beta), out, counts)
    return out, int(counts[0]), int(counts[1])
