"""Linear plants (docs/equations.md §3) against python-control and closed forms."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from ehservo.control.openloop import OpenLoop
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.model.registry import make_plant, plant_from_dict
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate

P = SystemParameters()


def spec_tf3(p):
    # Uf(s)/u(s) = Kv / (s (s^2/wh^2 + 2 xi_h s/wh + 1))            (docs/equations.md §3.2)
    return control.tf([p.Kv], [1 / p.omega_h**2, 2 * p.xi_h / p.omega_h, 1, 0])


def valve_tf(p):
    return control.tf([1.0], [1 / p.omega_sv**2, 2 * p.xi_sv / p.omega_sv, 1])


@pytest.mark.parametrize("plant, tf", [
    (Linear3Plant(P), spec_tf3(P)),
    (Linear5Plant(P), spec_tf3(P) * valve_tf(P)),
])
def test_transfer_function_matches_spec(plant, tf):
    sys = plant.to_control()
    w = np.logspace(-1, 4, 60)
    ours = sys.frequency_response(w).complex.ravel()
    spec = tf.frequency_response(w).complex.ravel()
    np.testing.assert_allclose(ours, spec, rtol=1e-9)


def test_position_output_is_feedback_over_kf():
    plant = Linear3Plant(P)
    w = np.logspace(0, 3, 10)
    fb = plant.to_control("feedback").frequency_response(w).complex
    pos = plant.to_control("position").frequency_response(w).complex
    np.testing.assert_allclose(fb, P.Kf * pos, rtol=1e-12)
    with pytest.raises(ValueError, match="output: must be"):
        plant.to_control("volts")


def test_state_names():
    assert Linear3Plant().state_names == ("x_pos", "x_vel", "x_acc")
    assert Linear5Plant().state_names[:3] == ("x_pos", "x_vel", "x_acc")
    assert Linear5Plant().to_control().nstates == 5


@settings(max_examples=15, deadline=None)
@given(
    levels=st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=12),
    order=st.sampled_from([3, 5]),
    hold=st.integers(1, 40),
)
def test_open_loop_matches_python_control(levels, order, hold):
    """Piecewise-constant input through the compiled loop == control.forced_response."""
    plant = Linear3Plant(P) if order == 3 else Linear5Plant(P)
    ts = 1e-3
    u = np.repeat(levels, hold)
    duration = (u.size - 1) * ts if u.size > 1 else ts
    res = simulate(plant, OpenLoop(u=tuple(u)), Step(final=0.0), duration=round(duration, 12), ts=ts)
    dsys = control.c2d(plant.to_control("position"), ts, method="zoh")
    resp = control.forced_response(dsys, T=res.t, U=u[: res.t.size])
    y_ref = np.squeeze(resp.outputs)
    scale = max(np.max(np.abs(y_ref)), 1e-30)
    np.testing.assert_allclose(res.y, y_ref, rtol=1e-9, atol=1e-9 * scale)


def test_zoh_is_exact_against_an_ode_solver():
    """The discretisation itself against a tight continuous-time integration."""
    plant = Linear5Plant(P)
    ts = 1e-3
    rng = np.random.default_rng(3)
    u = rng.uniform(-5, 5, 30)
    res = simulate(plant, OpenLoop(u=tuple(u)), Step(final=0.0), duration=0.029, ts=ts)
    A, B = plant.A, plant.B[:, 0]
    x = np.zeros(5)
    xs = [x]
    for k in range(29):
        sol = solve_ivp(lambda t, x: A @ x + B * u[k], (0, ts), x, method="DOP853",
                        rtol=1e-13, atol=1e-20)
        x = sol.y[:, -1]
        xs.append(x)
    xs = np.array(xs)
    np.testing.assert_allclose(res.y, xs[:, 0], rtol=1e-8, atol=1e-8 * np.abs(xs[:, 0]).max())
    np.testing.assert_allclose(res.signals["i_valve"], xs[:, 3], rtol=1e-8,
                               atol=1e-8 * np.abs(xs[:, 3]).max())


def test_steady_state_velocity_gain():
    """A constant command u gives the velocity Kv u / Kf (the integrating plant)."""
    for plant in (Linear3Plant(P), Linear5Plant(P)):
        res = simulate(plant, OpenLoop(u=(1.0,)), Step(final=0.0), duration=2.0)
        assert res.signals["x_vel"][-1] == pytest.approx(P.Kv / P.Kf, rel=1e-6)


def test_discretize_validates_ts():
    with pytest.raises(ValueError, match="ts: must be finite and > 0"):
        Linear3Plant().discretize(0.0)


def test_registry_and_dict_round_trip():
    plant = make_plant("linear5", P.replace(mt=30.0))
    assert plant_from_dict(plant.to_dict()) == plant
    with pytest.raises(ValueError, match="unknown plant 'linear7'"):
        make_plant("linear7")
    with pytest.raises(ValueError, match="needs a 'kind'"):
        plant_from_dict({"parameters": {}})


@settings(max_examples=40, deadline=None)
@given(order=st.sampled_from([3, 5]), ts=st.floats(1e-4, 1e-2),
       x=st.lists(st.floats(-1e3, 1e3), min_size=5, max_size=5), u=st.floats(-10, 10))
def test_loop_step_kernels_are_the_zoh_update(order, ts, x, u):
    """The loop's written-out tuple steps are ``Ad x + Bd u`` of the ZOH pair (scipy), and bitwise
    what the run-time-size array loop ``lti_step`` computes."""
    from ehservo.model.linear import linear3_step, linear5_step, lti_step
    plant = (Linear3Plant if order == 3 else Linear5Plant)(P)
    pp = plant.pack(P, ts)
    x = np.array(x[:order])
    step = linear3_step if order == 3 else linear5_step
    got = np.array(step(pp, tuple(x), u, 0.0, ts, 1))
    ad, bd = plant.discretize(ts)
    scale = np.abs(ad) @ np.abs(x) + np.abs(bd) * abs(u)  # rounding scales with the terms summed
    assert np.all(np.abs(got - (ad @ x + bd * u)) <= 1e-14 * scale)
    ref = x.copy()
    lti_step(pp, ref, u, np.zeros(order))
    assert np.array_equal(got, ref)
