"""Bench effects of real hardware (issue 20): lap, friction asymmetry, air, dead volumes, droop.

Each effect against an independent computation (hand formulas of the edges and of the
friction, the mixture volume law, closed forms, brentq / fsolve of static balances,
solve_ivp), and every effect off at its default bitwise.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

from ehservo.model.bench import BenchParameters, BenchPlant, bench_rhs
from ehservo.model.bench_parameters import NEUTRAL_EFFECTS
from ehservo.model.parameters import SystemParameters
from ehservo.control import PID
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import FullState
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate

P = SystemParameters()
QR = P.Ksv * BenchParameters().rated_current  # rated flow [m^3/s]


def ssqrt(dp, dpt=1e5):
    return dp / (dp * dp + dpt * dpt) ** 0.25


def kor(bench: BenchParameters) -> float:
    """Kor of the critical-centre valve at its land-leakage rest pressure (docs/bench.md)."""
    f = bench.external_leakage_fraction
    cep = 2 * f * P.Ctp if bench.leakage else 0.0
    p0 = P.Kc * P.Ps / (2 * P.Kc + cep)
    dpt = bench.transition_pressure
    return 2 * QR / (ssqrt(P.Ps - p0, dpt) + ssqrt(p0, dpt))


def chamber_flows(plant: BenchPlant, x, u=0.0):
    """(Q1, Q2) into the chambers recovered from the compiled P1', P2' (no air, no limits)."""
    dx = plant.derivatives(x, u)
    v01 = P.Vt / 2 + plant.bench.dead_volume
    v02 = P.Vt / 2 + plant.bench.dead_volume * plant.bench.dead_volume_ratio
    v1, v2 = v01 + P.Ap * x[0], v02 - P.Ap * x[0]
    return dx[2] * v1 / P.beta_e + P.Ap * x[1], dx[3] * v2 / P.beta_e - P.Ap * x[1]


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize("changes, match", [
    (dict(spool_lap=1.0), r"spool_lap: must be in \(-1, 1\)"),
    (dict(spool_lap=-1.0), r"spool_lap: must be in \(-1, 1\)"),
    (dict(spool_lap=math.nan), "spool_lap: must be finite"),
    (dict(friction_asymmetry=0.0), "friction_asymmetry: must be > 0"),
    (dict(air_fraction=0.5), r"air_fraction: must be in \[0, 0.5\)"),
    (dict(air_fraction=-1e-3), r"air_fraction: must be in \[0, 0.5\)"),
    (dict(polytropic_index=1.5), r"polytropic_index: must be in \[1, 1.4\]"),
    (dict(polytropic_index=0.9), r"polytropic_index: must be in \[1, 1.4\]"),
    (dict(atmospheric_pressure=0.0), "atmospheric_pressure: must be > 0"),
    (dict(dead_volume_ratio=-2.0), "dead_volume_ratio: must be > 0"),
    (dict(supply_drop=-1.0), "supply_drop: must be >= 0"),
    (dict(supply_time_constant=0.0), "supply_time_constant: must be > 0"),
    (dict(spool_lap="0.1"), "spool_lap: must be a real number"),
    (dict(spool_rate_limit=-1.0), "spool_rate_limit: must be >= 0"),
    (dict(spool_rate_limit=math.inf), "spool_rate_limit: must be finite"),
])
def test_invalid_effect_parameters_name_the_field_and_the_rule(changes, match):
    with pytest.raises(ValueError, match=match):
        BenchParameters(**changes)


def test_from_dict_round_trip_with_the_new_fields():
    bp = BenchParameters(spool_lap=-0.02, friction_asymmetry=1.7, air_fraction=0.01, polytropic_index=1.3,
                         atmospheric_pressure=1e5, dead_volume_ratio=2.5, supply_drop=3e5,
                         supply_time_constant=0.02)
    back = BenchParameters.from_dict(bp.to_dict())
    assert back == bp and back.to_dict()["spool_lap"] == -0.02
    plant = BenchPlant(P, bp)
    assert BenchPlant.from_dict(plant.to_dict()) == plant
    assert set(NEUTRAL_EFFECTS) <= set(bp.to_dict())


def test_neutral_effects_are_bitwise_the_default_bench():
    """Effect fields at their neutral values, with the parameters they gate set to other
    values, give the same run bit for bit; P_supply stays exactly Ps."""
    neutral = BenchParameters(**NEUTRAL_EFFECTS, polytropic_index=1.4, atmospheric_pressure=9.0e4,
                              supply_time_constant=0.5)
    runs = [simulate(BenchPlant(P, b), PID(kp=5.0), Step(final=0.02, at=0.05), duration=0.4)
            for b in (BenchParameters(), neutral)]
    np.testing.assert_array_equal(runs[0].y, runs[1].y)
    np.testing.assert_array_equal(runs[0].u, runs[1].u)
    for name in BenchPlant.state_names:
        np.testing.assert_array_equal(runs[0].signals[name], runs[1].signals[name])
    assert np.all(runs[0].signals["P_supply"] == P.Ps)
    explicit = BenchParameters(**NEUTRAL_EFFECTS, polytropic_index=1.0, atmospheric_pressure=101325.0,
                               supply_time_constant=0.01)
    np.testing.assert_array_equal(BenchPlant().pack(P, 0.0), BenchPlant(P, explicit).pack(P, 0.0))


# --------------------------------------------------------------------------- spool lap
@settings(max_examples=150, deadline=None)
@given(lap=st.floats(-0.3, 0.3), xv=st.floats(-1.1, 1.1), p1=st.floats(0.0, 5e6), p2=st.floats(0.0, 5e6),
       pos=st.floats(-0.09, 0.09), vel=st.floats(-0.2, 0.2), orifice=st.booleans())
def test_lapped_edges_match_the_four_edge_formula(lap, xv, p1, p2, pos, vel, orifice):
    """Q1, Q2 from derivatives() vs the four metering edges written out by hand."""
    bp = BenchParameters(spool_lap=lap, orifice=orifice, leakage=False, pressure_limits=False)
    plant = BenchPlant(P, bp)
    q1, q2 = chamber_flows(plant, np.array([pos, vel, p1, p2, xv, 0.0, P.Ps]))
    x_pa = x_bt = max(0.0, xv - lap)
    x_at = x_pb = max(0.0, -xv - lap)
    if orifice:
        k = kor(bp)
        w1 = k * (x_pa * ssqrt(P.Ps - p1) - x_at * ssqrt(p1))
        w2 = k * (x_pb * ssqrt(P.Ps - p2) - x_bt * ssqrt(p2))
    else:
        w1 = QR * (x_pa - x_at)
        w2 = QR * (x_pb - x_bt)
    w1 += P.Kc * (P.Ps - 2 * p1)
    w2 += P.Kc * (P.Ps - 2 * p2)
    scale = QR * 1e-9
    assert q1 == pytest.approx(w1, rel=1e-9, abs=scale) and q2 == pytest.approx(w2, rel=1e-9, abs=scale)


@settings(max_examples=60, deadline=None)
@given(lap=st.floats(0.005, 0.5), frac=st.floats(-0.999, 0.999), p1=st.floats(0.0, 5e6),
       p2=st.floats(0.0, 5e6), orifice=st.booleans())
def test_overlap_is_a_dead_band_with_zero_valve_flow(lap, frac, p1, p2, orifice):
    plant = BenchPlant(P, BenchParameters(spool_lap=lap, orifice=orifice, leakage=False))
    q1, q2 = chamber_flows(plant, np.array([0.0, 0.0, p1, p2, frac * lap, 0.0, P.Ps]))
    # only the land leakage (Table 1's Kc) is left inside the dead band
    assert q1 == pytest.approx(P.Kc * (P.Ps - 2 * p1), rel=1e-9, abs=1e-18)
    assert q2 == pytest.approx(P.Kc * (P.Ps - 2 * p2), rel=1e-9, abs=1e-18)


def test_underlap_rest_state_is_the_open_centre_balance():
    """All four edges open by -e at the centre: P0 from brentq of the chamber balance here."""
    e = -0.05
    plant = BenchPlant(P, BenchParameters(spool_lap=e))
    bp = plant.bench
    cep = 2 * bp.external_leakage_fraction * P.Ctp
    k = kor(bp)
    p0 = brentq(lambda p: k * -e * (ssqrt(P.Ps - p) - ssqrt(p)) + P.Kc * (P.Ps - 2 * p) - cep * p, 0.0, P.Ps,
                xtol=1e-6)
    x = plant.initial_state(0.02)
    assert x[2] == x[3] == pytest.approx(p0, rel=1e-9)
    dx = plant.derivatives(x, 0.0)
    assert np.all(np.abs(dx[2:4]) < 1e-3) and dx[1] == 0.0 and dx[6] == 0.0
    # an overlap leaves the closed-centre rest pressure of the land leakage
    assert BenchPlant(P, BenchParameters(spool_lap=0.1)).rest_pressure == BenchPlant().rest_pressure


# --------------------------------------------------------------------------- friction
@settings(max_examples=100, deadline=None)
@given(ratio=st.floats(0.2, 5.0), v=st.floats(-0.3, 0.3).filter(lambda v: v != 0.0),
       dp=st.floats(-1e6, 1e6))
def test_direction_dependent_friction_matches_the_hand_formula(ratio, v, dp):
    plant = BenchPlant(P, BenchParameters(friction_asymmetry=ratio))
    b = plant.bench
    x = np.array([0.0, v, 2e6 + dp / 2, 2e6 - dp / 2, 0.0, 0.0, P.Ps])
    scale = 1.0 if v > 0 else ratio  # retraction forces = ratio x extension forces
    fc, fs = scale * b.coulomb_force, scale * b.static_force
    ff = (fc + (fs - fc) * math.exp(-(v / b.stribeck_velocity) ** 2)) * math.tanh(v / b.smoothing_velocity)
    want = (P.Ap * (x[2] - x[3]) - P.Bp * v - ff) / P.mt
    assert plant.acceleration(x) == pytest.approx(want, rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------- entrained air
def mixture_volume(p_abs, f, n, pa, beta):
    """Volume of 1 m^3 (at pa) of oil with an air volume fraction f: liquid of constant bulk
    modulus, V_l = (1 - f) exp(-(p - pa)/beta), plus polytropic gas, V_g = f (pa/p)^(1/n)."""
    return (1 - f) * np.exp(-(p_abs - pa) / beta) + f * (pa / p_abs) ** (1 / n)


@settings(max_examples=80, deadline=None)
@given(f=st.floats(1e-4, 0.3), n=st.floats(1.0, 1.4), pg=st.floats(0.0, 5e6))
def test_air_bulk_modulus_is_minus_v_dp_dv_of_the_mixture_volume(f, n, pg):
    pa = 101325.0
    plant = BenchPlant(P, BenchParameters(air_fraction=f, polytropic_index=n, orifice=False, leakage=False,
                                          pressure_limits=False))
    p = pg + pa
    h = 1e-4 * p
    dv = (mixture_volume(p + h, f, n, pa, P.beta_e) - mixture_volume(p - h, f, n, pa, P.beta_e)) / (2 * h)
    want = -mixture_volume(p, f, n, pa, P.beta_e) / dv
    assert plant.bulk_modulus(pg) == pytest.approx(want, rel=1e-6)
    # the compiled chambers use it: P1' = beta(P1) / V1 (Q1 - Ap x') with Q1 = Kc (Ps - 2 P1) here
    x = np.array([0.01, 0.05, pg, 1e6, 0.0, 0.0, P.Ps])
    dx = plant.derivatives(x, 0.0)
    v1 = P.Vt / 2 + plant.bench.dead_volume + P.Ap * x[0]
    assert dx[2] == pytest.approx(want / v1 * (P.Kc * (P.Ps - 2 * pg) - P.Ap * x[1]), rel=1e-6)
    assert plant.bulk_modulus(pg) <= P.beta_e


def test_air_bulk_modulus_tends_to_the_liquid_value_at_high_pressure():
    plant = BenchPlant(P, BenchParameters(air_fraction=0.01))
    gaps = [1 - plant.bulk_modulus(p) / P.beta_e for p in (1e6, 1e7, 1e8)]
    assert gaps[0] > gaps[1] > gaps[2] > 0 and gaps[2] < 1e-4
    assert BenchPlant().bulk_modulus(3e6) == P.beta_e
    # less stiff with air: the hydraulic and orifice eigenvalues of stiffness() drop
    s0, s1 = BenchPlant().stiffness(), plant.stiffness()
    assert s1["hydraulic"] < s0["hydraulic"] and s1["orifice"] < s0["orifice"]


# --------------------------------------------------------------------------- dead volumes
def numeric_jacobian(plant, x0):
    scale = np.array([1e-6, 1e-5, 1e2, 1e2, 1e-6, 1e-3, 1e2])
    jac = np.zeros((7, 7))
    for j in range(7):
        d = np.zeros(7)
        d[j] = scale[j]
        jac[:, j] = (plant.derivatives(x0 + d, 0.0) - plant.derivatives(x0 - d, 0.0)) / (2 * scale[j])
    return jac


def hydraulic_omega(plant, x0, near):
    from scipy.linalg import eigvals

    eigs = eigvals(numeric_jacobian(plant, x0))
    cplx = eigs[eigs.imag > 0]
    return float(np.abs(cplx[np.argmin(np.abs(np.abs(cplx) - near))]))


@pytest.mark.parametrize("ratio", [0.25, 1.0, 4.0])
def test_unequal_dead_volumes_give_the_two_volume_hydraulic_frequency(ratio):
    vd = 2e-5
    plant = BenchPlant(P, BenchParameters.linear(dead_volume=vd, dead_volume_ratio=ratio, leakage=True))
    v1, v2 = P.Vt / 2 + vd, P.Vt / 2 + ratio * vd
    want = math.sqrt(P.beta_e * P.Ap**2 / P.mt * (1 / v1 + 1 / v2))
    got = hydraulic_omega(plant, plant.initial_state(), want)
    assert got == pytest.approx(want, rel=5e-4)  # the leakage damping shifts |lambda| by ~xi^2
    assert plant.linear_equivalent().params.omega_h == pytest.approx(want, rel=1e-12)
    # stiffness(): the worse stroke end, chamber 1 or 2 at its dead volume
    ends = []
    for pos in (-P.stroke, P.stroke):
        vv1, vv2 = P.Vt / 2 + vd + P.Ap * pos, P.Vt / 2 + ratio * vd - P.Ap * pos
        ends.append(math.sqrt(P.beta_e * P.Ap**2 / P.mt * (1 / vv1 + 1 / vv2)))
    assert plant.stiffness()["hydraulic"] == pytest.approx(max(ends), rel=1e-12)


# --------------------------------------------------------------------------- supply droop
def test_supply_pressure_under_a_held_opening_is_the_static_balance():
    """Proportional valve held at 10 % opening: (v, P1, P2, P_supply) after 0.6 s vs fsolve of
    the flow, force and droop balances written here."""
    drop, xv = 1.5e6, 0.1
    bp = BenchParameters(supply_drop=drop, supply_time_constant=0.01, valve_dynamics=False, friction=False)
    plant = BenchPlant(P, bp)
    k = kor(bp)
    f = bp.external_leakage_fraction
    cip, cep = (1 - f) * P.Ctp, 2 * f * P.Ctp
    u = xv * bp.rated_current / P.Ka

    def balance(z):
        v, p1, p2, ps = z[0] * 0.1, z[1] * 1e6, z[2] * 1e6, z[3] * 1e6
        q1 = k * xv * ssqrt(ps - p1) + P.Kc * (ps - 2 * p1) - cip * (p1 - p2) - cep * p1
        q2 = -k * xv * ssqrt(p2) + P.Kc * (ps - 2 * p2) + cip * (p1 - p2) - cep * p2
        return [(q1 - P.Ap * v) / QR, (q2 + P.Ap * v) / QR, (P.Ap * (p1 - p2) - P.Bp * v) / 1e3,
                (ps - (P.Ps - drop / QR * k * xv * ssqrt(ps - p1))) / 1e6]

    z = fsolve(balance, [0.2, 4.0, 0.5, 4.8], xtol=1e-13)
    x = plant.initial_state(-0.09)
    assert x[6] == P.Ps
    for _ in range(600):  # the slowest mode (mt / Bp = 62 ms) settles
        x = plant.step(x, u, 1e-3)
    assert x[6] == pytest.approx(z[3] * 1e6, rel=1e-8)
    assert x[1] == pytest.approx(z[0] * 0.1, rel=1e-7)
    assert x[2] == pytest.approx(z[1] * 1e6, rel=1e-7) and x[3] == pytest.approx(z[2] * 1e6, rel=1e-7)
    assert P.Ps - x[6] > 0.05 * drop  # it droops


def test_supply_lag_time_constant_from_a_step_response():
    """Linear flow: Q_s = Q_rated |xv| does not depend on P_supply, so after a step of the
    opening P_supply = Ps - drop |xv| (1 - exp(-t / tau)); tau from the log-linear fit."""
    tau, drop, xv = 0.02, 1e6, 0.5
    bp = BenchParameters(supply_drop=drop, supply_time_constant=tau, valve_dynamics=False, orifice=False,
                         friction=False)
    plant = BenchPlant(P, bp)
    x = plant.initial_state(-0.09)
    t, ps = [0.0], [x[6]]
    for k in range(60):
        x = plant.step(x, xv * bp.rated_current / P.Ka, 1e-3)
        t.append((k + 1) * 1e-3)
        ps.append(x[6])
    gap = np.array(ps) - (P.Ps - drop * xv)
    slope = np.polyfit(np.array(t), np.log(gap), 1)[0]
    assert -1 / slope == pytest.approx(tau, rel=1e-6)
    assert gap[0] == pytest.approx(drop * xv, rel=1e-12)


def test_underlap_with_droop_rest_state_is_the_nested_balance():
    e, drop = -0.05, 2e6
    plant = BenchPlant(P, BenchParameters(spool_lap=e, supply_drop=drop))
    p0, ps0 = plant.rest_state
    x = plant.initial_state()
    assert (x[2], x[6]) == (p0, ps0) and ps0 < P.Ps
    dx = plant.derivatives(x, 0.0)
    assert abs(dx[6]) < 1e-2 and np.all(np.abs(dx[2:4]) < 1e-2)
    # the droop law by hand at that state: Ps0 = Ps - drop Q_s / Q_rated, Q_s = 2 Kor (-e) ssqrt(Ps0 - P0)
    assert ps0 == pytest.approx(P.Ps - drop / QR * 2 * kor(plant.bench) * -e * ssqrt(ps0 - p0), rel=1e-9)


# --------------------------------------------------------------------------- spool and stiffness
def _rate_limited_spool(w, xi, vr, xc, t_end):
    """The spool ODE with a speed limit by event location (scipy), written here.

    Free: xv'' = w^2 (xc - xv) - 2 xi w xv'. On the limit (xv' = vr, the free
    acceleration still pushing outward) xv' = vr held, until the free acceleration
    turns inward, i.e. w^2 (xc - xv) - 2 xi w vr = 0: the hold ends at
    xv = xc - 2 xi vr / w exactly.
    """
    def free(_t, z):
        return [z[1], w * w * (xc - z[0]) - 2 * xi * w * z[1]]

    def hit(_t, z):
        return z[1] - vr
    hit.terminal, hit.direction = True, 1
    out_t, out_x = [], []
    a = solve_ivp(free, (0.0, t_end), [0.0, 0.0], events=hit, rtol=1e-12, atol=1e-14, dense_output=True)
    t_hit = a.t_events[0][0]
    xv_hit = a.y_events[0][0][0]
    t_leave = t_hit + (xc - 2 * xi * vr / w - xv_hit) / vr
    b = solve_ivp(free, (t_leave, t_end), [xc - 2 * xi * vr / w, vr], rtol=1e-12, atol=1e-14,
                  dense_output=True)

    def xv(t):
        if t <= t_hit:
            return a.sol(t)[0]
        if t <= t_leave:
            return xv_hit + vr * (t - t_hit)
        return b.sol(t)[0]
    return xv, t_hit, t_leave


@pytest.mark.parametrize("vr", [8.0, 20.0, 60.0])
def test_spool_rate_limit_matches_the_event_located_hybrid_ode(vr):
    """A full command from rest: the spool accelerates, moves at exactly ``vr`` rated
    openings per s, and leaves the limit where the free acceleration turns inward."""
    bp = BenchParameters(spool_rate_limit=vr, spool_limit=False)
    plant = BenchPlant(P, bp)
    w, xi = P.omega_sv, P.xi_sv
    ts, n = 1e-3, int(0.25 * vr ** -1 / 1e-3) + 60
    xv_ref, t_hit, t_leave = _rate_limited_spool(w, xi, vr, 1.0, n * ts)
    x = plant.initial_state()
    speeds = []
    for k in range(n):
        x = plant.step(x, P.u0, ts)
        speeds.append(x[5])
        assert x[4] == pytest.approx(xv_ref((k + 1) * ts), abs=5e-5), k  # measured 2.3-3.0e-5
    assert max(speeds) <= vr  # projected onto the limit, never above it
    on_limit = [s for k, s in enumerate(speeds) if t_hit + 2e-3 < (k + 1) * ts < t_leave - 2e-3]
    assert len(on_limit) > 3 and all(s == vr for s in on_limit)
    assert t_leave > 0.9 / vr  # the limit, not the second-order dynamics, sets the stroke time


def test_spool_rate_limit_off_by_default_and_above_the_free_speed_changes_nothing():
    free = BenchPlant(P, BenchParameters())
    loose = BenchPlant(P, BenchParameters(spool_rate_limit=1e4))
    x, y = free.initial_state(), loose.initial_state()
    for _ in range(50):
        x, y = free.step(x, 3.0, 1e-3), loose.step(y, 3.0, 1e-3)
    np.testing.assert_array_equal(x, y)


def test_slower_better_damped_spool_is_accepted_and_its_fast_pole_bounds_the_step():
    params = P.replace(omega_sv=300.0, xi_sv=1.6)
    plant = BenchPlant(params, BenchParameters())
    fast = np.max(np.abs(np.roots([1.0, 2 * 1.6 * 300.0, 300.0**2])))
    assert plant.stiffness()["valve"] == pytest.approx(fast, rel=1e-12)
    x = plant.initial_state()
    for _ in range(50):
        x = plant.step(x, 1.0, 1e-3)
    assert np.all(np.isfinite(x)) and 0 < x[4] < 1


def test_stiffness_of_the_effects():
    base = BenchPlant().stiffness()
    lagged = BenchPlant(P, BenchParameters(supply_drop=1e6, supply_time_constant=0.01)).stiffness()
    assert lagged["supply"] >= 1 / 0.01 and base["supply"] == 0.0
    asym = BenchPlant(P, BenchParameters(friction_asymmetry=2.0)).stiffness()
    assert asym["friction"] == pytest.approx(2 * base["friction"], rel=1e-12)
    small = BenchPlant(P, BenchParameters(dead_volume_ratio=0.5)).stiffness()
    assert small["orifice"] == pytest.approx(2 * base["orifice"], rel=1e-12)
    under = BenchPlant(P, BenchParameters(spool_lap=-0.2)).stiffness()
    assert under["orifice"] == pytest.approx(base["orifice"] * 1.3 / 1.1, rel=1e-12)


# --------------------------------------------------------------------------- all on vs solve_ivp
def test_open_loop_replay_with_every_effect_on_agrees_with_solve_ivp():
    bp = BenchParameters(spool_lap=0.03, friction_asymmetry=1.6, air_fraction=0.005, polytropic_index=1.2,
                         dead_volume_ratio=2.0, supply_drop=8e5, supply_time_constant=0.01)
    plant = BenchPlant(P, bp)
    ts, n = 1e-3, 300
    t = np.arange(n + 1) * ts
    u = 2.0 * np.sin(2 * np.pi * 5.0 * t[:-1]) + 0.5
    x = plant.initial_state(-0.02)
    rk4 = [x]
    for k in range(n):
        x = plant.step(x, u[k], ts)
        rk4.append(x)
    rk4 = np.array(rk4)
    assert np.all(rk4[:, 2:4] > 0) and np.all(rk4[:, 2:4] < P.Ps) and np.all(np.abs(rk4[:, 0]) < 0.09)
    assert np.ptp(rk4[:, 6]) > 1e4  # the droop acts
    pp = plant.pack(P, 0.0)
    dx = np.empty(7)
    atol = np.array([1e-12, 1e-10, 1e-3, 1e-3, 1e-10, 1e-8, 1e-3])
    y = rk4[0].copy()
    ivp = [y]
    for k in range(n):
        def f(_t, z, uk=float(u[k])):
            bench_rhs(pp, z, uk, 0.0, dx)
            return dx.copy()

        sol = solve_ivp(f, (t[k], t[k + 1]), y, method="Radau", rtol=1e-9, atol=atol)
        assert sol.success, sol.message
        y = sol.y[:, -1]
        ivp.append(y)
    ivp = np.array(ivp)
    assert np.max(np.abs(ivp[:, 0] - rk4[:, 0])) < 1e-6
    assert np.max(np.abs(ivp[:, 6] - rk4[:, 6])) < 1e-4 * P.Ps


def test_every_effect_on_in_a_closed_loop_run_stays_finite_and_reports_p_supply():
    bp = BenchParameters(spool_lap=-0.02, friction_asymmetry=0.7, air_fraction=0.01, dead_volume_ratio=3.0,
                         supply_drop=1e6)
    res = simulate(BenchPlant(P, bp), PID(kp=5.0), Step(final=0.02, at=0.05), duration=0.5,
                   estimator=FullState(), daq=Daq())
    assert np.all(np.isfinite(res.y)) and abs(res.y[-1] - 0.02) < 2e-3
    assert "P_supply" in res.signals and np.min(res.signals["P_supply"]) < P.Ps
