"""The virtual bench's equations in compiled form (docs/equations.md §8; paper Eqs. 2-4).

The right-hand side of ``BenchPlant`` (``model/bench.py``) on the packed parameter array
``BENCH_LAYOUT``, and the limits both integrators share: the projection onto the admissible
set and the crossing of a stop. RK4 (``bench_step``) is in ``model/bench.py``, Dormand-Prince
5(4) in ``model/bench_adaptive.py``; ``model/bench.py`` re-exports the public names.

Equations (every effect can be switched off by a flag of ``BenchParameters``; the
hardware effects of issue 20 below them are off at their default values)::

    amplifier     xv_cmd = clip(Ka u / i_rated, -1, 1)                  (docs/equations.md §8.1; paper Eq. 2)
    spool         xv'' = w_sv^2 (xv_cmd - xv) - 2 xi_sv w_sv xv'       (paper Eq. 3)
                  |xv| <= xv_max (inelastic stop)
    orifices      xv >= 0:  Q1 = Kor xv ssqrt(Ps - P1),  Q2 = -Kor xv ssqrt(P2)
                  xv <  0:  Q1 = Kor xv ssqrt(P1),       Q2 = -Kor xv ssqrt(Ps - P2)
                  ssqrt(dp) = dp / (dp^2 + dp_t^2)^(1/4)   (signed root, laminar near 0)
                  Kor = 2 Ksv i_rated / (ssqrt(Ps - P0) + ssqrt(P0))  -> dQL/dxv = Ksv i_rated
    land leakage  Q1 += Kc (Ps - 2 P1),  Q2 += Kc (Ps - 2 P2)          -> dQL/dPL = -Kc
    leakage       Q1 -= Cip (P1 - P2) + Cep P1,  Q2 -= Cip (P2 - P1) + Cep P2
                  Cip + Cep / 2 = Ctp (Table 1)
    chambers      V1 = V0 + Ap x,  V2 = V0 - Ap x,  V0 = Vt / 2 + V_dead
                  P1' = beta_e / V1 (Q1 - Ap x'),  P2' = beta_e / V2 (Q2 + Ap x')   (docs/equations.md §8.3)
                  0 <= P1, P2 <= Ps (cavitation below, relief above: see below)
    force         mt x'' = Ap (P1 - P2) - Bp x' - F_f(x') - F_L             (paper Eq. 4)
                  F_f(v) = (Fc + (Fs - Fc) exp(-(v / v_s)^2)) tanh(v / v_t)
    end stops     |x| <= stroke (inelastic stop)

Hardware effects (``docs/bench.md``, "Effects of real hardware", for sources and ranges)::

    spool lap e   x_PA = x_BT = max(0, xv - e),  x_AT = x_PB = max(0, -xv - e)     (Merritt 1967, ch. 5)
                  Q1 = Kor (x_PA ssqrt(Ps' - P1) - x_AT ssqrt(P1)),  Q2 = Kor (x_PB ssqrt(Ps' - P2) - x_BT ssqrt(P2))
                  orifices off: Q1 = -Q2 = Ksv i_rated (x_PA - x_AT);  Kor as for e = 0
    friction      F_f(v < 0) = friction_asymmetry * F_f(v) of the formula above
    air           P1' = beta(P1) / V1 (...),  beta(P) = beta_e (1 + R) / (1 + R beta_e / (n p)),
                  p = P + pa,  R = f / (1 - f) (pa / p)^(1/n) exp((p - pa) / beta_e)  (bulk_modulus)
    dead volumes  V2 = Vt / 2 + dead_volume_ratio V_dead - Ap x
    supply droop  tau Ps'' = Ps - supply_drop Q_s / (Ksv i_rated) - Ps',  Q_s = flow of the P edges;
                  Ps' replaces Ps in the P-edge flows and the land leakage (relief stays at Ps)
    spool rate    |xv'| <= spool_rate_limit: xv'' = 0 while xv' is at the limit and xv'' points beyond it,
                  xv' projected onto the limit after every sub-step (a flow-limited pilot stage,
                  docs/bench.md); 0 = no limit

Each is computed only when active (a branch on its packed flag), so that at the
defaults the arithmetic, and every result, is bitwise that of the bench before them.
"""

from __future__ import annotations

import math

from numba import njit

from ehservo.core.layout import Layout

__all__ = ["BENCH_LAYOUT", "bench_rhs", "bench_state", "bench_mech"]


# ---------------------------------------------------------------- packed layout
#: fields of the float64 array of ``BenchPlant.pack`` (read by the compiled code);
#: ``inv_mt``, ``inv_vs`` and ``inv_vt`` hold reciprocals (multiplications are cheaper);
#: ``lambda_max`` is the largest eigenvalue estimate [1/s] for the RK4 step check
BENCH_LAYOUT = Layout(
    "Ps", "beta_e", "Ap", "V0", "inv_mt", "Bp", "Kc", "Cip", "Cep", "K_orifice", "Q_rated", "dp_t",
    "omega_sv", "xi_sv", "g_cmd", "amp_limit", "xv_max", "Fc", "Fs", "inv_vs", "inv_vt", "stroke",
    "f_valve", "f_spool", "f_orifice", "f_leak", "f_friction", "f_stops", "f_plim", "lambda_max",
    # the hardware effects of issue 20 (appended: the indices above are those of benchmarks/cref)
    "V02", "lap", "f_lap", "friction_ratio", "air_ratio", "inv_n", "p_atm", "log_p_atm", "f_air",
    "supply_gain", "inv_tau", "f_supply", "spool_rate", "f_rate",
)
(_PS, _BETA, _AP, _V0, _MT, _BP, _KC, _CIP, _CEP, _KOR, _QR, _DPT, _WSV, _XISV, _GCMD, _AMP, _XVMAX,
 _FC, _FS, _VS, _VT, _STROKE, _F_VALVE, _F_SPOOL, _F_ORIFICE, _F_LEAK, _F_FRICTION, _F_STOPS, _F_PLIM,
 _LMAX, _V02, _LAP, _F_LAP, _FRATIO, _AIR, _INV_N, _PATM, _LOG_PATM, _F_AIR, _SGAIN, _INV_TAU,
 _F_SUPPLY, _SRATE, _F_RATE) = BENCH_LAYOUT.constants()

if BENCH_LAYOUT.size != 44:  # pragma: no cover - a guard for whoever extends the layout
    raise RuntimeError("bench_equations._unpack reads the 44 fields of BENCH_LAYOUT: extend it with the layout")


@njit(cache=True, inline="always")
def _unpack(pp):
    """The packed parameters as a tuple of scalars, read once per call of a kernel.

    The right-hand side then reads registers: with the array, every one of its
    40 evaluations per period reloads about 30 parameters, because the rare
    split sub-step calls a separately compiled function that could write to it.
    """
    return (pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7], pp[8], pp[9], pp[10], pp[11], pp[12], pp[13], pp[14], pp[15], pp[16], pp[17], pp[18], pp[19], pp[20], pp[21], pp[22], pp[23], pp[24], pp[25], pp[26], pp[27], pp[28], pp[29],
            pp[30], pp[31], pp[32], pp[33], pp[34], pp[35], pp[36], pp[37], pp[38], pp[39], pp[40], pp[41],
            pp[42], pp[43])


@njit(cache=True, inline="always")
def _ssqrt(dp, dpt):
    """Signed square root, linear for |dp| << dpt: ``dp / (dp^2 + dpt^2)^(1/4)``."""
    return dp / math.sqrt(math.sqrt(dp * dp + dpt * dpt))


@njit(cache=True)
def _air_bulk_modulus(q, p):
    """Effective bulk modulus [Pa] of oil with entrained air at gauge pressure ``p``.

    ``beta = beta_e (1 + R) / (1 + R beta_e / (n p_abs))`` with the gas-to-liquid
    volume ratio ``R = a (pa / p_abs)^(1/n) exp((p_abs - pa) / beta_e)`` and
    ``a = air_fraction / (1 - air_fraction)`` (``BenchPlant.bulk_modulus``,
    docs/bench.md). ``p_abs`` is floored at ``1e-3 pa`` (pressure limits off).
    """
    beta = q[_BETA]
    pa = q[_PATM]
    pabs = p + pa
    if pabs < 1e-3 * pa:
        pabs = 1e-3 * pa
    r = q[_AIR] * math.exp((q[_LOG_PATM] - math.log(pabs)) * q[_INV_N] + (pabs - pa) / beta)
    return beta * (1.0 + r) / (1.0 + r * beta * q[_INV_N] / pabs)


@njit(cache=True, inline="always")
def spool_acceleration(q, xv, dxv, xcmd):
    """``xv''`` of the spool (paper Eq. 3), held at its stops and its speed limit: the only
    entry of the right-hand side that depends on the command (valve dynamics on)."""
    xvmax = q[_XVMAX]
    w = q[_WSV]
    ddxv = w * w * (xcmd - xv) - 2.0 * q[_XISV] * w * dxv
    if xv >= xvmax and dxv >= 0.0 and ddxv > 0.0:
        ddxv = 0.0
    elif xv <= -xvmax and dxv <= 0.0 and ddxv < 0.0:
        ddxv = 0.0
    if q[_F_RATE] != 0.0:  # flow-limited pilot stage: |xv'| <= spool_rate_limit
        vr = q[_SRATE]
        if dxv >= vr and ddxv > 0.0:
            ddxv = 0.0
        elif dxv <= -vr and ddxv < 0.0:
            ddxv = 0.0
    return ddxv


@njit(cache=True, inline="always")
def _derivs(q, x, v, p1, p2, xv, dxv, psup, xcmd, load):
    """Right-hand side on scalars; ``xcmd`` is the (amplifier-limited) spool command."""
    # supply pressure at the P edges: the droop state, or the ideal Ps
    plim = q[_PS]
    ps = psup if q[_F_SUPPLY] != 0.0 else plim
    # ---- spool (paper Eq. 3 with the spool as state), inelastic stops
    xvmax = q[_XVMAX]
    if q[_F_VALVE] != 0.0:
        ddxv = spool_acceleration(q, xv, dxv, xcmd)
        d_xv = dxv
        xo = xv
    else:
        ddxv = 0.0
        d_xv = 0.0
        xo = xcmd
    if xo > xvmax:
        xo = xvmax
    elif xo < -xvmax:
        xo = -xvmax
    # ---- valve flows into the chambers (docs/equations.md §8.2: four orifices, signed roots)
    if q[_F_LAP] != 0.0:  # lapped edges: x_PA = x_BT = max(0, xv - e), x_AT = x_PB = max(0, -xv - e)
        lap = q[_LAP]
        xa = xo - lap
        if xa < 0.0:
            xa = 0.0
        xb = -xo - lap
        if xb < 0.0:
            xb = 0.0
        if q[_F_ORIFICE] != 0.0:
            kor = q[_KOR]
            dpt = q[_DPT]
            qpa = kor * xa * _ssqrt(ps - p1, dpt)
            qpb = kor * xb * _ssqrt(ps - p2, dpt)
            q1 = qpa - kor * xb * _ssqrt(p1, dpt)
            q2 = qpb - kor * xa * _ssqrt(p2, dpt)
            qs = qpa + qpb
        else:
            qr = q[_QR]
            q1 = qr * (xa - xb)
            q2 = -q1
            qs = qr * (xa + xb)
    elif q[_F_ORIFICE] != 0.0:
        kor = q[_KOR]
        dpt = q[_DPT]
        if xo >= 0.0:
            q1 = kor * xo * _ssqrt(ps - p1, dpt)
            q2 = -kor * xo * _ssqrt(p2, dpt)
            qs = q1
        else:
            q1 = kor * xo * _ssqrt(p1, dpt)
            q2 = -kor * xo * _ssqrt(ps - p2, dpt)
            qs = q2
    else:
        q1 = q[_QR] * xo
        q2 = -q1
        qs = abs(q1)
    # ---- supply pressure: first-order lag to the static droop Ps - drop Q_s / Q_rated
    if q[_F_SUPPLY] != 0.0:
        dps = (plim - q[_SGAIN] * qs - psup) * q[_INV_TAU]
        if q[_F_PLIM] != 0.0 and ((psup >= plim and dps > 0.0) or (psup <= 0.0 and dps < 0.0)):
            dps = 0.0
    else:
        dps = 0.0
    kc = q[_KC]
    q1 += kc * (ps - 2.0 * p1)  # land leakage: dQL/dPL = -Kc (Table 1)
    q2 += kc * (ps - 2.0 * p2)
    if q[_F_LEAK] != 0.0:
        qi = q[_CIP] * (p1 - p2)
        q1 -= qi + q[_CEP] * p1
        q2 += qi - q[_CEP] * p2
    # ---- chambers (docs/equations.md §8.3: P' = beta / V (Q_in - Ap x' - leakage))
    ap = q[_AP]
    v1 = q[_V0] + ap * x
    v2 = q[_V02] - ap * x
    if v1 <= 0.0 or v2 <= 0.0:  # a chamber collapsed (end stops off): no solution
        nan = math.nan
        return nan, nan, nan, nan, nan, nan, nan
    if q[_F_AIR] != 0.0:  # entrained air: bulk modulus of each chamber's pressure
        dp1 = _air_bulk_modulus(q, p1) / v1 * (q1 - ap * v)
        dp2 = _air_bulk_modulus(q, p2) / v2 * (q2 + ap * v)
    else:
        g = q[_BETA] / (v1 * v2)  # one division for beta/V1 = g V2 and beta/V2 = g V1
        dp1 = g * v2 * (q1 - ap * v)
        dp2 = g * v1 * (q2 + ap * v)
    if q[_F_PLIM] != 0.0:
        if (p1 >= plim and dp1 > 0.0) or (p1 <= 0.0 and dp1 < 0.0):
            dp1 = 0.0
        if (p2 >= plim and dp2 > 0.0) or (p2 <= 0.0 and dp2 < 0.0):
            dp2 = 0.0
    # ---- force balance (paper Eq. 4 with friction and load)
    force = ap * (p1 - p2) - q[_BP] * v - load
    if q[_F_FRICTION] != 0.0:
        r = v * q[_VS]  # packed as 1/v_s
        fc = q[_FC]
        # tanh(v / v_t) through exp: 15 % faster in the loop than math.tanh, and
        # exact to 1e-16 absolute (relative 1e-13 for |v| > 1e-3 v_t)
        z = v * q[_VT]  # packed as 1/v_t
        e = math.exp(-2.0 * abs(z))
        th = (1.0 - e) / (1.0 + e)
        if z < 0.0:
            th = -th
        ff = (fc + (q[_FS] - fc) * math.exp(-r * r)) * th
        # retraction: Coulomb and break-away forces times the ratio; the ratio is tested
        # first so that the default (1) skips the sign test of v (mispredicted near rest)
        if q[_FRATIO] != 1.0 and v < 0.0:
            ff *= q[_FRATIO]
        force -= ff
    acc = force * q[_MT]  # packed as 1/mt
    stroke = q[_STROKE]
    if x >= stroke and v >= 0.0 and acc > 0.0:
        acc = 0.0
    elif x <= -stroke and v <= 0.0 and acc < 0.0:
        acc = 0.0
    return v, acc, dp1, dp2, d_xv, ddxv, dps


@njit(cache=True)
def _spool_command(q, u):
    """Amplifier: normalised spool command ``Ka u / i_rated``, limited to +/-1 if on."""
    xc = q[_GCMD] * u
    lim = q[_AMP]
    if xc > lim:
        xc = lim
    elif xc < -lim:
        xc = -lim
    return xc


@njit(cache=True)
def bench_rhs(pp, x, u, load, dx):
    """``dx = f(x, u, load)`` on arrays (the right-hand side RK4 integrates)."""
    q = _unpack(pp)
    xc = _spool_command(q, u)
    d = _derivs(q, x[0], x[1], x[2], x[3], x[4], x[5], x[6], xc, load)
    for i in range(7):
        dx[i] = d[i]
    if pp[_F_VALVE] == 0.0:
        dx[4] = 0.0
        dx[5] = 0.0


@njit(cache=True, inline="always")
def bench_state(x0):
    """The loop's state tuple from an initial-state array (a tuple stays in registers)."""
    return (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6])


@njit(cache=True)
def bench_mech(pp, x, load):
    """Position, velocity and acceleration (force balance) of the bench state tuple."""
    d = _derivs(_unpack(pp), x[0], x[1], x[2], x[3], x[4], x[5], x[6], 0.0, load)
    return (x[0], x[1], d[1])


@njit(cache=True, inline="always")
def _project(q, x0, x1, x2, x3, x4, x5, x6):
    """Projection onto the constraints: inelastic stops, pressures in [0, Ps].

    Comparisons rather than min/max, so that a NaN stays a NaN.
    """
    stroke = q[_STROKE]
    if x0 > stroke:
        x0 = stroke
        if x1 > 0.0:
            x1 = 0.0
    elif x0 < -stroke:
        x0 = -stroke
        if x1 < 0.0:
            x1 = 0.0
    xvmax = q[_XVMAX]
    if x4 > xvmax:
        x4 = xvmax
        if x5 > 0.0:
            x5 = 0.0
    elif x4 < -xvmax:
        x4 = -xvmax
        if x5 < 0.0:
            x5 = 0.0
    if q[_F_RATE] != 0.0:
        vr = q[_SRATE]
        if x5 > vr:
            x5 = vr
        elif x5 < -vr:
            x5 = -vr
    if q[_F_PLIM] != 0.0:
        ps = q[_PS]
        if x2 < 0.0:
            x2 = 0.0
        elif x2 > ps:
            x2 = ps
        if x3 < 0.0:
            x3 = 0.0
        elif x3 > ps:
            x3 = ps
        if x6 < 0.0:  # the supply pressure (constant Ps without droop)
            x6 = 0.0
        elif x6 > ps:
            x6 = ps
    return x0, x1, x2, x3, x4, x5, x6


@njit(cache=True, inline="always")
def _crossing(old, new, lim):
    """Fraction in (0, 1] of a step at which ``old -> new`` reaches ``+/-lim`` from inside, else 2."""
    if new > lim and old < lim:
        return (lim - old) / (new - old)
    if new < -lim and old > -lim:
        return (-lim - old) / (new - old)
    return 2.0
