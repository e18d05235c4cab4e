"""The virtual bench (issue 3): equations, linearisation, convergence, limits, CLI."""

import csv
import json
import math

import control
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.model.bench import BENCH_FLAGS, BenchParameters, BenchPlant, bench_rhs
from ehservo.cli import app
from ehservo.core.atomic import MARKER
from ehservo.sim.timeseries import split_header
from ehservo.control import CONTROLLERS, PID
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import FullState, Observer
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.model.registry import PLANTS, plant_from_dict
from ehservo.sim.signals import Step
from ehservo.sim.simulation import SimulationError, simulate

P = SystemParameters()
NAMES = BenchPlant.state_names


def states(res):
    """The plant states of a run as an (N, 7) array."""
    return np.column_stack([res.signals[n] for n in NAMES])


# --------------------------------------------------------------------------- reference RHS
def reference_rhs(plant: BenchPlant, x, u, load):
    """The bench equations written out again from the docs, in plain Python.

    Independent of ``ehservo.model.bench`` except for the documented derived values
    (V0, rest pressure, Kor), which are recomputed here from their formulas.
    """
    p, b = plant.params, plant.bench
    pos, vel, p1, p2, xv, dxv = (float(v) for v in x[:6])  # x[6]: P_supply, Ps without droop
    dpt = b.transition_pressure

    def ssqrt(dp):
        return dp / (dp * dp + dpt * dpt) ** 0.25

    f = b.external_leakage_fraction
    cip, cep = ((1 - f) * p.Ctp, 2 * f * p.Ctp) if b.leakage else (0.0, 0.0)
    p0 = p.Kc * p.Ps / (2 * p.Kc + cep)
    kor = 2 * p.Ksv * b.rated_current / (ssqrt(p.Ps - p0) + ssqrt(p0))
    xcmd = p.Ka * u / b.rated_current
    if b.amplifier_limit:
        xcmd = float(np.clip(xcmd, -1.0, 1.0))
    xmax = b.spool_max if b.spool_limit else math.inf
    if b.valve_dynamics:
        ddxv = p.omega_sv**2 * (xcmd - xv) - 2 * p.xi_sv * p.omega_sv * dxv
        if (xv >= xmax and dxv >= 0 and ddxv > 0) or (xv <= -xmax and dxv <= 0 and ddxv < 0):
            ddxv = 0.0
        opening, dxv_out = xv, dxv
    else:
        ddxv, dxv_out, opening = 0.0, 0.0, xcmd
    opening = float(np.clip(opening, -xmax, xmax))
    if b.orifice:
        if opening >= 0:
            q1, q2 = kor * opening * ssqrt(p.Ps - p1), -kor * opening * ssqrt(p2)
        else:
            q1, q2 = kor * opening * ssqrt(p1), -kor * opening * ssqrt(p.Ps - p2)
    else:
        q1 = p.Ksv * b.rated_current * opening
        q2 = -q1
    q1 += p.Kc * (p.Ps - 2 * p1) - cip * (p1 - p2) - cep * p1
    q2 += p.Kc * (p.Ps - 2 * p2) - cip * (p2 - p1) - cep * p2
    v0 = p.Vt / 2 + b.dead_volume
    dp1 = p.beta_e / (v0 + p.Ap * pos) * (q1 - p.Ap * vel)
    dp2 = p.beta_e / (v0 - p.Ap * pos) * (q2 + p.Ap * vel)
    if b.pressure_limits:
        if (p1 >= p.Ps and dp1 > 0) or (p1 <= 0 and dp1 < 0):
            dp1 = 0.0
        if (p2 >= p.Ps and dp2 > 0) or (p2 <= 0 and dp2 < 0):
            dp2 = 0.0
    force = p.Ap * (p1 - p2) - p.Bp * vel - load
    if b.friction:
        fc, fs = b.coulomb_force, b.static_force
        force -= (fc + (fs - fc) * math.exp(-((vel / b.stribeck_velocity) ** 2))) * math.tanh(
            vel / b.smoothing_velocity)
    acc = force / p.mt
    stroke = p.stroke if b.end_stops else math.inf
    if (pos >= stroke and vel >= 0 and acc > 0) or (pos <= -stroke and vel <= 0 and acc < 0):
        acc = 0.0
    return np.array([vel, acc, dp1, dp2, dxv_out, ddxv, 0.0])


@settings(max_examples=200, deadline=None)
@given(
    flags=st.lists(st.booleans(), min_size=len(BENCH_FLAGS), max_size=len(BENCH_FLAGS)),
    pos=st.floats(-0.1, 0.1), vel=st.floats(-0.3, 0.3), p1=st.floats(0.0, 5e6), p2=st.floats(0.0, 5e6),
    xv=st.floats(-1.1, 1.1), dxv=st.floats(-500.0, 500.0), u=st.floats(-12.0, 12.0),
    load=st.floats(-5e3, 5e3),
)
def test_compiled_rhs_equals_reference_equations(flags, pos, vel, p1, p2, xv, dxv, u, load):
    plant = BenchPlant(P, BenchParameters(**dict(zip(BENCH_FLAGS, flags))))
    x = np.array([pos, vel, p1, p2, xv, dxv, P.Ps])
    got = plant.derivatives(x, u, load)
    want = reference_rhs(plant, x, u, load)
    # absolute floors far below each term's size (pressure rates reach 1e10 Pa/s)
    tol = 1e-9 * np.abs(want) + np.array([1e-12, 1e-9, 1e-2, 1e-2, 1e-12, 1e-6, 0.0])
    assert np.all(np.abs(got - want) <= tol), (got, want)


def test_stops_and_bounds_hold_the_state_in_the_reference_rhs():
    """At a stop with an outward force the acceleration is 0; pressures at a bound do not leave it."""
    plant = BenchPlant()
    x = np.array([P.stroke, 0.0, P.Ps, 0.0, 0.0, 0.0, P.Ps])  # pushed outwards at the upper stop
    dx = plant.derivatives(x, 10.0)
    assert dx[1] == 0.0 and dx[2] <= 0.0 and dx[3] >= 0.0
    assert plant.acceleration(x) == 0.0
    free = plant.replace(end_stops=False).derivatives(x, 10.0)
    assert free[1] == pytest.approx(P.Ap * P.Ps / P.mt, rel=1e-6)  # Ap Ps / mt with v = 0


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    "changes, match",
    [
        ({"dead_volume": 0.0}, "dead_volume: must be > 0"),
        ({"rated_current": -0.04}, "rated_current: must be > 0"),
        ({"spool_max": math.nan}, "spool_max: must be finite"),
        ({"coulomb_force": -1.0}, "coulomb_force: must be >= 0"),
        ({"static_force": 50.0}, "static_force: must be >= coulomb_force"),
        ({"external_leakage_fraction": 1.5}, r"external_leakage_fraction: must be in \[0, 1\]"),
        ({"friction": 1}, "friction: must be true or false"),
        ({"transition_pressure": math.inf}, "transition_pressure: must be finite"),
    ],
)
def test_invalid_bench_parameters_name_field_and_rule(changes, match):
    with pytest.raises(ValueError, match=match):
        BenchParameters(**changes)


def test_initial_state_outside_the_stroke_is_rejected():
    with pytest.raises(ValueError, match="position: must be within"):
        BenchPlant().initial_state(0.2)


def test_to_dict_round_trips_through_json_and_the_registry():
    plant = BenchPlant(P.replace(mt=30.0), BenchParameters(friction=False, dead_volume=3e-5, coulomb_force=80.0))
    data = json.loads(json.dumps(plant.to_dict()))
    assert PLANTS["bench"] is BenchPlant
    again = plant_from_dict(data)
    assert again == plant
    with pytest.raises(ValueError, match="unknown key"):
        plant_from_dict({**data, "bench": {**data["bench"], "stiction": 1.0}})


def test_rest_state_is_an_equilibrium_and_matches_the_leakage_balance():
    """P0 from Kc (Ps - 2 P0) = Cep P0, solved here by brentq; the RHS vanishes there."""
    plant = BenchPlant()
    cep = 2 * plant.bench.external_leakage_fraction * P.Ctp
    p0 = brentq(lambda p: P.Kc * (P.Ps - 2 * p) - cep * p, 0.0, P.Ps, xtol=1e-9, rtol=1e-15)
    x = plant.initial_state(0.03)
    assert x[2] == x[3] == pytest.approx(p0, rel=1e-12)
    np.testing.assert_allclose(plant.derivatives(x, 0.0), 0.0, atol=1e-6)


# --------------------------------------------------------------------------- linearisation
def numeric_jacobian(plant: BenchPlant, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the compiled RHS in x and in u (scaled steps per state)."""
    scale = np.array([1e-6, 1e-5, 1e2, 1e2, 1e-6, 1e-3, 1e2])
    n = x0.size
    jac = np.zeros((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = scale[j]
        jac[:, j] = (plant.derivatives(x0 + d, 0.0) - plant.derivatives(x0 - d, 0.0)) / (2 * scale[j])
    du = 1e-4
    b = (plant.derivatives(x0, du) - plant.derivatives(x0, -du)) / (2 * du)
    return jac, b


def hydraulic_pair(eigs: np.ndarray, near: float) -> tuple[float, float]:
    """(omega, xi) of the complex pair whose |lambda| is closest to ``near``."""
    cplx = eigs[eigs.imag > 0]
    lam = cplx[np.argmin(np.abs(np.abs(cplx) - near))]
    return abs(lam), -lam.real / abs(lam)


def paper_eq5(params: SystemParameters, kce: float) -> control.TransferFunction:
    """x_pos / u of the paper's Eq. (5) (K = 0, no F_L) behind amplifier and valve (Eq. 2-3).

    The full third-order denominator, without the omega_h / xi_h approximation:
    (mt Vt / 4 beta Ap^2) s^3 + (mt Kce / Ap^2 + Bp Vt / 4 beta Ap^2) s^2 + (1 + Bp Kce / Ap^2) s
    """
    p = params
    k = 4 * p.beta_e * p.Ap**2
    cyl = control.tf([p.Ksv / p.Ap], [p.mt * p.Vt / k, p.mt * kce / p.Ap**2 + p.Bp * p.Vt / k,
                                      1 + p.Bp * kce / p.Ap**2, 0.0])
    valve = control.tf([1.0], [1 / p.omega_sv**2, 2 * p.xi_sv / p.omega_sv, 1.0])
    return p.Ka * valve * cyl


@pytest.mark.parametrize("orifice", [False, True])
def test_linearisation_identifies_omega_h_and_xi_h_of_table1(orifice):
    """Tiny dead volume: the mid-stroke Jacobian's pair is Table 1's omega_h, xi_h within 2 %,
    and the exact roots of the paper's Eq. (5) denominator to 1e-5."""
    plant = BenchPlant(P, BenchParameters.linear(dead_volume=1e-9, orifice=orifice, leakage=True))
    jac, _ = numeric_jacobian(plant, plant.initial_state())
    w, xi = hydraulic_pair(np.linalg.eigvals(jac), P.omega_h)
    assert w == pytest.approx(748.33, rel=0.02) and xi == pytest.approx(0.01518, rel=0.02)
    assert w == pytest.approx(P.omega_h, rel=2e-4)  # Table 1's formula drops Kce Bp / Ap^2 ~ 2e-4
    exact = paper_eq5(P.replace(Vt=P.Vt + 2e-9), P.Kce).poles()
    w5, xi5 = hydraulic_pair(exact, P.omega_h)
    assert w == pytest.approx(w5, rel=1e-5) and xi == pytest.approx(xi5, rel=1e-4)


def test_linearisation_with_dead_volume_is_the_paper_model_with_vt_plus_dead_volume():
    """Default dead volume: the Jacobian's u -> x_pos response equals Eq. (5) with Vt + 2 V_dead,
    and Linear5Plant(Vt + 2 V_dead) (the omega_h / xi_h form of docs/equations.md §2) within 1 %."""
    plant = BenchPlant(P, BenchParameters.linear(orifice=True, leakage=True))
    jac, b = numeric_jacobian(plant, plant.initial_state())
    c = np.zeros((1, 7))
    c[0, 0] = 1.0
    bench_sys = control.ss(jac, b.reshape(7, 1), c, 0.0)
    vt = P.Vt + 2 * plant.bench.dead_volume
    w = np.logspace(0, 4, 80)
    got = bench_sys.frequency_response(w).frdata.ravel()
    exact = paper_eq5(P.replace(Vt=vt), P.Kce).frequency_response(w).frdata.ravel()
    np.testing.assert_allclose(got, exact, rtol=1e-4)
    lin = Linear5Plant(P.replace(Vt=vt)).to_control("position").frequency_response(w).frdata.ravel()
    np.testing.assert_allclose(got, lin, rtol=1e-2)
    w_h, xi_h = hydraulic_pair(np.linalg.eigvals(jac), P.omega_h)
    assert w_h == pytest.approx(math.sqrt(4 * P.beta_e * P.Ap**2 / (P.mt * vt)), rel=2e-4)
    assert xi_h == pytest.approx(P.replace(Vt=vt).xi_h, rel=2e-3)


@pytest.mark.parametrize("valve", [True, False])
def test_small_step_on_the_bench_matches_the_linear_model(valve):
    """Friction, saturation, noise and quantisation off; orifices and leakage on; 1 mm step."""
    bench = BenchPlant(P, BenchParameters.linear(orifice=True, leakage=True, valve_dynamics=valve))
    lin = (Linear5Plant if valve else Linear3Plant)(bench.linear_parameters())
    ref = Step(final=0.001, at=0.01)
    ctrl = PID(kp=5.0)
    yb = simulate(bench, ctrl, ref, duration=1.0, estimator=FullState(), daq=Daq()).y
    yl = simulate(lin, ctrl, ref, duration=1.0).y
    assert np.max(np.abs(yb - yl)) < 0.01 * np.max(np.abs(yl))


def test_linear_equivalent_is_the_documented_model():
    plant = BenchPlant()
    lin = plant.linear_equivalent()
    assert isinstance(lin, Linear5Plant)
    assert lin.params.Vt == pytest.approx(P.Vt + 2 * plant.bench.dead_volume)
    assert isinstance(plant.replace(valve_dynamics=False).linear_equivalent(), Linear3Plant)


# --------------------------------------------------------------------------- steady flow
def test_steady_velocity_matches_orifice_and_friction_balance():
    """Constant command, mid-stroke: the velocity solves Q = Ap v through both orifices
    with Ap (P1 - P2) = Bp v + F_f(v) + F_L (fsolve on the documented equations)."""
    plant = BenchPlant()
    b = plant.bench
    u, load = 6.0, 800.0
    x = plant.initial_state(-0.09)
    for _ in range(120):  # 120 ms: settles well before the stop
        x = plant.step(x, u, 1e-3, load=load)
    assert -0.09 < x[0] < 0.09 and abs(x[4] - P.Ka * u / b.rated_current) < 1e-9

    dpt = b.transition_pressure
    ssqrt = lambda dp: dp / (dp * dp + dpt * dpt) ** 0.25  # noqa: E731
    kor = plant.orifice_coefficient
    xv = P.Ka * u / b.rated_current
    cip, cep = plant.leakage_coefficients

    def residual(z):
        v, p1, p2 = z[0], z[1] * 1e6, z[2] * 1e6
        q1 = kor * xv * ssqrt(P.Ps - p1) + P.Kc * (P.Ps - 2 * p1) - cip * (p1 - p2) - cep * p1
        q2 = -kor * xv * ssqrt(p2) + P.Kc * (P.Ps - 2 * p2) - cip * (p2 - p1) - cep * p2
        fr = (b.coulomb_force + (b.static_force - b.coulomb_force) * math.exp(-(v / b.stribeck_velocity) ** 2)) \
            * math.tanh(v / b.smoothing_velocity)
        # slowly varying volumes: compressibility flow beta/V P' is negligible at constant v
        return [(q1 - P.Ap * v) / 1e-4, (q2 + P.Ap * v) / 1e-4,
                (P.Ap * (p1 - p2) - P.Bp * v - fr - load) / 1e3]

    v, p1, p2 = fsolve(residual, [0.1, 3.0, 2.0], xtol=1e-13)
    assert x[1] == pytest.approx(v, rel=1e-3)
    assert x[2] == pytest.approx(p1 * 1e6, rel=2e-3) and x[3] == pytest.approx(p2 * 1e6, rel=2e-3)


def test_amplifier_limit_caps_the_flow():
    model = P.replace(u0=20.0)  # lets the loop pass 20 V to the amplifier
    plant = BenchPlant(model)
    x = plant.initial_state(-0.09)
    y = x.copy()
    for _ in range(80):
        x = plant.step(x, 10.0, 1e-3)
        y = plant.step(y, 20.0, 1e-3)
    assert y[1] == pytest.approx(x[1], rel=1e-12)  # both at the rated current
    z = plant.replace(amplifier_limit=False, spool_limit=False).initial_state(-0.09)
    for _ in range(80):
        z = plant.replace(amplifier_limit=False, spool_limit=False).step(z, 20.0, 1e-3)
    assert z[1] > 1.5 * x[1]


def test_spool_limit_stops_the_valve_overshoot():
    """Free spool: peak of a second-order step 1 + exp(-pi xi / sqrt(1 - xi^2)); limited: spool_max."""
    free = BenchPlant(P, BenchParameters(spool_limit=False))
    limited = BenchPlant(P, BenchParameters(spool_max=1.05))
    peaks = []
    for plant in (free, limited):
        x = plant.initial_state(-0.05)
        peak = 0.0
        for _ in range(400):
            x = plant.step(x, 10.0, 1e-4, substeps=4)
            peak = max(peak, x[4])
        peaks.append(peak)
    xi = P.xi_sv
    assert peaks[0] == pytest.approx(1 + math.exp(-math.pi * xi / math.sqrt(1 - xi * xi)), rel=2e-3)
    assert 1.045 < peaks[1] <= 1.05  # touches the stop and bounces off (command 1 < 1.05)


# --------------------------------------------------------------------------- convergence
def _project(plant, x):
    p, b = plant.params, plant.bench
    x = x.copy()
    for i, j, lim in ((0, 1, p.stroke), (4, 5, b.spool_max)):
        if x[i] > lim:
            x[i], x[j] = lim, min(x[j], 0.0)
        elif x[i] < -lim:
            x[i], x[j] = -lim, max(x[j], 0.0)
    x[2:4] = np.clip(x[2:4], 0.0, p.Ps)
    return x


def integrate_with_solve_ivp(plant, x0, u_seq, t, load=0.0):
    """Radau, rtol 1e-9, on the compiled RHS with u held per period; the stops and the
    pressure bounds are events (terminal) at which the state is projected (inelastic)."""
    pp = plant.pack(plant.params, 0.0)
    p, b = plant.params, plant.bench

    def event(i, lim, sign):
        def g(_t, y):
            return sign * (y[i] - lim)
        g.terminal, g.direction = True, 1
        return g

    tiny = 1e-12
    events = [event(0, p.stroke + tiny, 1), event(0, -p.stroke - tiny, -1),
              event(4, b.spool_max + tiny, 1), event(4, -b.spool_max - tiny, -1),
              event(2, p.Ps + 1e-6, 1), event(2, -1e-6, -1), event(3, p.Ps + 1e-6, 1), event(3, -1e-6, -1)]
    atol = np.array([1e-12, 1e-10, 1e-3, 1e-3, 1e-10, 1e-8, 1e-3])
    x = np.array(x0, dtype=float)
    out = [x.copy()]
    dx = np.empty(7)
    n_events = 0
    for k in range(t.size - 1):
        u = float(u_seq[k])

        def f(_t, y):
            bench_rhs(pp, y, u, load, dx)
            return dx.copy()

        start = t[k]
        while True:
            sol = solve_ivp(f, (start, t[k + 1]), x, method="Radau", rtol=1e-9, atol=atol, events=events)
            assert sol.status >= 0, sol.message
            x = _project(plant, sol.y[:, -1])
            if sol.status != 1 or t[k + 1] - sol.t[-1] < 1e-12:
                break
            n_events += 1
            start = sol.t[-1]
        out.append(x.copy())
    return np.array(out), n_events


@pytest.mark.parametrize(
    "ref, load, constrained",
    [
        (Step(final=0.02, at=0.1), 500.0, False),  # smooth: orifices, friction, leakage, load
        (Step(final=0.12, at=0.1), 0.0, True),  # beyond the stroke: amplifier, spool and end stops
    ],
)
def test_rk4_bench_run_agrees_with_solve_ivp_within_1um(ref, load, constrained):
    plant = BenchPlant()
    res = simulate(plant, PID(kp=5.0), ref, duration=2.0, estimator=FullState(), daq=Daq(), load=load)
    x = states(res)
    ivp, n_events = integrate_with_solve_ivp(plant, x[0], res.u, res.t, load=load)
    assert (n_events >= 2) is constrained  # spool and end stop reached
    if constrained:
        assert np.max(x[:, 0]) == P.stroke and np.max(np.abs(x[:, 4])) <= plant.bench.spool_max
    assert np.max(np.abs(ivp[:, 0] - x[:, 0])) < 1e-6


# --------------------------------------------------------------------------- limits
command_sequences = st.lists(
    st.tuples(st.floats(-10.0, 10.0), st.integers(1, 150), st.floats(-4e3, 4e3)), min_size=1, max_size=8)


@settings(max_examples=60, deadline=None)
@given(segments=command_sequences, start=st.floats(-0.1, 0.1))
def test_random_commands_keep_pressures_and_position_within_limits(segments, start):
    plant = BenchPlant()
    u = np.concatenate([np.full(n, v) for v, n, _ in segments])
    load = np.concatenate([np.full(n, f) for _, n, f in segments])
    x = plant.initial_state(start)
    for k in range(u.size):
        x = plant.step(x, u[k], 1e-3, load=load[k])
        assert np.all(np.isfinite(x))
        assert 0.0 <= x[2] <= P.Ps and 0.0 <= x[3] <= P.Ps
        assert abs(x[0]) <= P.stroke and abs(x[4]) <= plant.bench.spool_max


def test_without_pressure_limits_a_hard_stop_drives_pressure_outside_0_ps():
    """The limits do something: the same slam into the end stop over-pressures the chamber."""
    outside = []
    for limits in (True, False):
        plant = BenchPlant().replace(pressure_limits=limits)
        x = plant.initial_state(0.06)
        lo, hi = math.inf, -math.inf
        for k in range(400):
            x = plant.step(x, 10.0 if k < 150 else -10.0, 1e-3)
            lo, hi = min(lo, x[2], x[3]), max(hi, x[2], x[3])
        outside.append(lo < 0.0 or hi > P.Ps)
    assert outside == [False, True]


def test_load_force_is_held_by_the_pressure_difference():
    """Friction off, PID holding position: Ap (P1 - P2) -> F_L (force balance at rest)."""
    plant = BenchPlant().replace(friction=False)
    res = simulate(plant, PID(kp=5.0, ki=2.0), Step(final=0.01, at=0.05), duration=3.0,
                   estimator=FullState(), daq=Daq(), load=lambda t: np.where(t > 1.0, 1500.0, 0.0))
    dp = res.signals["P1"][-1] - res.signals["P2"][-1]
    assert P.Ap * dp == pytest.approx(1500.0, rel=1e-3)
    assert res.y[-1] == pytest.approx(0.01, abs=5e-4)
    assert P.Ap * (res.signals["P1"][900] - res.signals["P2"][900]) == pytest.approx(0.0, abs=5.0)


@pytest.mark.parametrize(
    "plant, kwargs",
    [
        (BenchPlant(), {"ts": 2e-2, "substeps": 1}),  # RK4 unstable: far too few sub-steps
        (BenchPlant().replace(end_stops=False), {}),  # runs past the stroke: a chamber collapses
    ],
)
def test_non_finite_integration_raises_simulation_error(plant, kwargs):
    ref = Step(final=-0.14, at=0.0)
    with pytest.raises(SimulationError, match="non-finite at t = "):
        simulate(plant, PID(kp=20.0), ref, duration=2.0, estimator=FullState(), **kwargs)


# --------------------------------------------------------------------------- loop and CLI
def test_full_state_on_the_bench_is_position_velocity_and_force_balance_acceleration():
    """What ``_plant_mech`` hands to full-state feedback, along a real trajectory."""
    plant = BenchPlant()
    res = simulate(plant, PID(kp=8.0), Step(final=0.03, at=0.01), duration=0.3, estimator=FullState(),
                   load=300.0)
    x = states(res)
    acc = np.array([plant.acceleration(s, load=300.0) for s in x])
    want = np.array([reference_rhs(plant, s, 0.0, 300.0)[1] for s in x])
    np.testing.assert_allclose(acc, want, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(want)) > 10.0
    np.testing.assert_allclose(res.y, x[:, 0])


def test_bench_defaults_are_observer_bench_daq_and_ten_substeps():
    plant = BenchPlant()
    assert plant.default_substeps == 10
    assert default_daq(plant) == Daq.bench()
    assert default_estimator(plant) == Observer(order=3)
    assert plant.stiffness()["h_lambda_max"] < 2.78  # RK4's real-axis stability limit


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header = [split_header(cell)[0] for cell in rows[0]]  # 'x_pos [m]' -> 'x_pos'
    return header, np.array(rows[1:], dtype=float)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_cli_simulate_bench_with_every_controller(name, tmp_path):
    out = tmp_path / name
    result = CliRunner().invoke(
        app, ["simulate", "--plant", "bench", "--controller", name, "--duration", "1s",
              "--reference", "step:final=20mm,at=0.2s", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == {"timeseries.csv", "metrics.json", "run.json", "response.png",
                                               MARKER}
    header, data = _read_csv(out / "timeseries.csv")
    for col in ("y", "y_meas", "est_pos", "est_vel", "est_acc", "x_pos", "P1", "P2", "spool_pos"):
        assert col in header
    col = {c: data[:, i] for i, c in enumerate(header)}
    assert np.all(np.isfinite(data))
    assert np.all((col["P1"] >= 0) & (col["P1"] <= P.Ps) & (col["P2"] >= 0) & (col["P2"] <= P.Ps))
    assert np.all(np.abs(col["x_pos"]) <= P.stroke)
    # true and measured position differ by quantisation and noise only (12 bit on +/-5 V at 50 V/m)
    assert np.max(np.abs(col["y_meas"] - col["y"])) < 0.5e-3


def test_cli_config_repeats_a_bench_run_with_its_options(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    runner = CliRunner()
    r1 = runner.invoke(app, ["simulate", "--plant", "bench", "--duration", "0.5s", "--out", str(first)])
    assert r1.exit_code == 0, r1.output
    run = json.loads((first / "run.json").read_text())
    run["plant"]["bench"]["coulomb_force"] = 200.0
    run["plant"]["bench"]["static_force"] = 260.0
    (first / "run.json").write_text(json.dumps(run))
    r2 = runner.invoke(app, ["simulate", "--config", str(first / "run.json"), "--out", str(second)])
    assert r2.exit_code == 0, r2.output
    again = json.loads((second / "run.json").read_text())
    assert again["plant"] == run["plant"] and again["estimator"] == run["estimator"]
    assert again["daq"] == Daq.bench().to_dict()
