"""State estimators: Kalman observer against scipy/python-control, Levant against theory."""

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.model.bench import BenchPlant
from ehservo.control import PID
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import (
    ESTIMATOR_CLASSES, ESTIMATORS, FiniteDifference, FullState, Levant, Observer, levant_update,
    make_estimator, observer_predict, observer_update,
)
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import simulate

P = SystemParameters()
TS = 1e-3


def volt_model(order: int, model: SystemParameters = P, ts: float = TS):
    """ZOH model on the volt scale, built here from the continuous A, B with scipy."""
    plant = Linear3Plant(model) if order == 3 else Linear5Plant(model)
    t = np.diag([model.Kf] * 3 + [1.0] * (order - 3))
    a = t @ plant.A @ np.linalg.inv(t)
    b = t @ plant.B
    ad, bd, *_ = cont2discrete((a, b, np.eye(order), np.zeros((order, 1))), ts, method="zoh")
    return ad, bd[:, 0]


# --------------------------------------------------------------------------- registry, options
def test_registry_codes_and_round_trip():
    assert ESTIMATORS["observer"] is Observer and ESTIMATORS["levant"] is Levant
    assert (ESTIMATOR_CLASSES.index(Observer), ESTIMATOR_CLASSES.index(Levant)) == (2, 3)
    for est in (Observer(order=5, input_noise_rms=0.4), Levant(lipschitz=5e3, lambda2=2.0)):
        data = est.to_dict()
        assert make_estimator(data["kind"], data["options"]) == est


@pytest.mark.parametrize(
    "cls, changes, match",
    [
        (Observer, {"order": 4}, "order: must be 3 or 5"),
        (Observer, {"input_noise_rms": 0.0}, "input_noise_rms: must be > 0"),
        (Observer, {"measurement_noise_rms": math.nan}, "measurement_noise_rms: must be finite"),
        (Levant, {"lipschitz": -1.0}, "lipschitz: must be > 0"),
        (Levant, {"lambda1": 0.0}, "lambda1: must be > 0"),
    ],
)
def test_invalid_options_name_the_option(cls, changes, match):
    with pytest.raises(ValueError, match=match):
        cls(**changes)


# --------------------------------------------------------------------------- observer design
@settings(max_examples=20, deadline=None)
@given(order=st.sampled_from([3, 5]), q=st.floats(1e-3, 3.0), r=st.floats(1e-4, 1e-1),
       mt=st.floats(10.0, 60.0))
def test_kalman_gains_match_scipy_riccati(order, q, r, mt):
    model = P.replace(mt=mt)
    obs = Observer(order=order, input_noise_rms=q, measurement_noise_rms=r)
    ad, bd = volt_model(order, model)
    np.testing.assert_allclose(obs.model_matrices(model, TS)[0], ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(obs.model_matrices(model, TS)[1], bd, rtol=1e-9, atol=1e-15)
    c = np.zeros((1, order))
    c[0, 0] = 1.0
    qn = q * q * np.outer(bd, bd)
    prior = solve_discrete_are(ad.T, c.T, 0.5 * (qn + qn.T), np.array([[r * r]]))
    m_ref = prior @ c.T / (c @ prior @ c.T + r * r)
    m, l_pred, poles = obs.gains(model, TS)
    np.testing.assert_allclose(m, m_ref[:, 0], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(l_pred, ad @ m_ref[:, 0], rtol=1e-6, atol=1e-12)
    ref_poles = np.linalg.eigvals(ad - np.outer(ad @ m_ref[:, 0], c))
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(ref_poles), rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(poles) < 1.0)


@settings(max_examples=15, deadline=None)
@given(order=st.sampled_from([3, 5]), q=st.floats(1e-2, 1.0), seed=st.integers(0, 2**16))
def test_compiled_observer_equals_python_control_predictor(order, q, seed):
    """Current-form recursion vs the predictor x[k+1] = A x + B u + L (y - C x) with control.dlqe's L."""
    obs = Observer(order=order, input_noise_rms=q)
    ep = obs.pack(P, TS)
    ad, bd = volt_model(order)
    c = np.zeros((1, order))
    c[0, 0] = 1.0
    qn = q * q * np.outer(bd, bd)
    l_pred, _, _ = control.dlqe(ad, np.eye(order), c, 0.5 * (qn + qn.T), [[obs.measurement_noise_rms**2]])
    l_pred = np.asarray(l_pred)[:, 0]
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.normal(0.0, 0.01, 300))
    u = rng.uniform(-10.0, 10.0, 300)
    es = obs.initial_state()
    xh = np.zeros(3)
    xp = np.zeros(order)
    xp[0] = y[0]  # the compiled filter starts at rest at the first sample
    for k in range(y.size):
        observer_update(ep, es, y[k], TS, xh)
        observer_predict(ep, es, u[k], TS)
        xp = ad @ xp + bd * u[k] + l_pred * (y[k] - xp[0])
        # round-off only (the poles are near 1, so it accumulates over 300 steps)
        np.testing.assert_allclose(es[1:1 + order], xp, rtol=1e-7, atol=1e-7 * (1.0 + np.max(np.abs(xp))))


@pytest.mark.parametrize("order, plant", [(3, Linear3Plant(P)), (5, Linear5Plant(P))])
def test_observer_on_its_own_model_is_exact_with_delay(order, plant):
    """No noise, exact model, one sample of delay: the estimate equals the true state."""
    ref = Sine(amplitude=0.02, omega=4.0)
    res = simulate(plant, PID(kp=5.0, kd=0.05), ref, duration=1.0, estimator=Observer(order=order),
                   daq=Daq(delay_samples=1))
    for est, true in (("est_pos", "x_pos"), ("est_vel", "x_vel"), ("est_acc", "x_acc")):
        scale = np.max(np.abs(res.signals[true]))
        np.testing.assert_allclose(res.signals[est], res.signals[true], atol=1e-9 * scale)


def test_observer_on_the_bench_beats_finite_differences_and_stays_close():
    """With the bench DAQ (12-bit, noise, delay) the filter's velocity error is a few mm/s."""
    plant = BenchPlant()
    ref = Sine(amplitude=0.02, omega=2 * np.pi)
    errs = {}
    for est in (default_estimator(plant), FiniteDifference()):
        res = simulate(plant, PID(kp=5.0), ref, duration=2.0, estimator=est, daq=default_daq(plant))
        m = res.t > 0.5
        errs[est.name] = np.sqrt(np.mean((res.signals["est_vel"][m] - res.signals["x_vel"][m]) ** 2))
    speed = 0.02 * 2 * np.pi
    assert errs["observer"] < 0.1 * speed
    assert errs["observer"] < 0.1 * errs["fd"]


# --------------------------------------------------------------------------- Levant
def levant_python(ep, y, ts):
    """The recursion written again from the formulas (not the compiled code)."""
    k0, k1, k2 = ep
    z = np.array([y[0], 0.0, 0.0])
    out = np.zeros((y.size, 3))
    for k, f in enumerate(y):
        out[k] = z
        v0 = z[1] - k0 * np.cbrt((z[0] - f) ** 2) * np.sign(z[0] - f)
        v1 = z[2] - k1 * np.sqrt(abs(z[1] - v0)) * np.sign(z[1] - v0)
        z = np.array([z[0] + ts * v0 + ts * ts / 2 * z[2], z[1] + ts * v1, z[2] - ts * k2 * np.sign(z[2] - v1)])
    return out


def run_levant(est: Levant, y: np.ndarray, ts: float) -> np.ndarray:
    ep = est.pack(P, ts)
    es = est.initial_state()
    xh = np.zeros(3)
    out = np.zeros((y.size, 3))
    for k in range(y.size):
        levant_update(ep, es, y[k], ts, xh)
        out[k] = xh
    return out


def test_levant_pack_and_recursion_match_the_formulas():
    est = Levant(lipschitz=2e3, lambda0=1.1, lambda1=1.5, lambda2=3.0)
    ep = est.pack(P, TS)
    np.testing.assert_allclose(ep, [3.0 * 2e3 ** (1 / 3), 1.5 * 2e3**0.5, 1.1 * 2e3])
    rng = np.random.default_rng(3)
    y = np.sin(np.arange(500) * 0.01) + rng.normal(0, 1e-3, 500)
    np.testing.assert_allclose(run_levant(est, y, TS), levant_python(ep, y, TS), rtol=1e-10, atol=1e-10)


def sine_errors(ts: float, lipschitz: float, noise: float = 0.0) -> np.ndarray:
    """Max errors of z0, z1, z2 on f = sin(10 t) (|f'''| = 1000 <= L) after convergence."""
    t = np.arange(round(3.0 / ts) + 1) * ts
    rng = np.random.default_rng(0)
    f = np.sin(10 * t)
    z = run_levant(Levant(lipschitz=lipschitz), f + noise * rng.uniform(-1, 1, t.size), ts)
    m = t > 1.5
    exact = np.column_stack([f, 10 * np.cos(10 * t), -100 * np.sin(10 * t)])
    return np.max(np.abs(z[m] - exact[m]), axis=0)


def test_levant_sampling_accuracy_scales_as_ts_cubed_squared_linear():
    """Levant's discrete accuracy |z_i - f^(i)| ~ L ts^(3-i): halving ts divides by 8, 4, 2."""
    coarse, fine = sine_errors(2e-3, 2e3), sine_errors(1e-3, 2e3)
    ratio = coarse / fine
    assert 6.5 < ratio[0] < 9.5 and 3.3 < ratio[1] < 4.8 and 1.6 < ratio[2] < 2.5
    assert fine[1] < 0.01 * 10 and fine[2] < 0.1 * 100  # and the estimates are usable


def test_levant_noise_accuracy_scales_as_eta_to_the_2_3_and_1_3():
    """Noise amplitude eta: |z1 - f'| ~ eta^(2/3), |z2 - f''| ~ eta^(1/3) (x10 eta: x4.64, x2.15)."""
    small, large = sine_errors(1e-4, 2e3, noise=1e-3), sine_errors(1e-4, 2e3, noise=1e-2)
    ratio = large / small
    assert 3.5 < ratio[1] < 6.0 and 1.6 < ratio[2] < 2.8


def test_estimators_on_the_bench_are_finite_and_track():
    plant = BenchPlant()
    for est in (Observer(), Observer(order=5), Levant(), FiniteDifference(), FullState()):
        res = simulate(plant, PID(kp=5.0), Step(final=0.02, at=0.1), duration=1.0, estimator=est,
                       daq=default_daq(plant))
        assert abs(res.y[-1] - 0.02) < 2e-4, est


@settings(max_examples=20, deadline=None)
@given(order=st.sampled_from([3, 5]), q=st.floats(1e-3, 3.0), r=st.floats(1e-4, 1e-1),
       ts=st.floats(2e-4, 5e-3))
def test_observer_riccati_is_python_controls_dlqe(order, q, r, ts):
    """The scipy-only DARE of the observer design returns what control.dlqe does, bit for bit."""
    from ehservo.sim.estimators.observer import _dlqe
    ad, bd = volt_model(order, P, ts)
    c = np.zeros((1, order))
    c[0, 0] = 1.0
    qn = q * q * np.outer(bd, bd)
    qn = 0.5 * (qn + qn.T)
    rn = np.array([[r * r]])
    for ours, theirs in zip(_dlqe(ad, c, qn, rn), control.dlqe(ad, np.eye(order), c, qn, rn)):
        assert np.array_equal(np.asarray(ours), np.asarray(theirs))
