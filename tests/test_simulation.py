"""The compiled closed loop against python-control and a plain-Python loop."""

import json

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.control import PID
from ehservo.control.openloop import OpenLoop
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import FiniteDifference
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.sim.reference_loop import simulate_python
from ehservo.sim.signals import Sine, Step
from ehservo.sim.estimators import FullState
from ehservo.sim.simulation import SimulationError, simulate, simulate_batch, time_grid

P = SystemParameters()


def test_p_loop_matches_python_control_closed_loop():
    """u = Kp Kf (r - x): the sampled-data loop equals control.feedback of the ZOH plant."""
    kp, ts = 4.0, 1e-3
    plant = Linear5Plant(P)
    ref = Step(final=0.02, at=0.05)
    res = simulate(plant, PID(kp=kp), ref, duration=1.0, ts=ts, estimator=FullState())  # full-state loop
    assert np.max(np.abs(res.u)) < P.u0  # stays linear (no clamp)
    dplant = control.c2d(plant.to_control("position"), ts, method="zoh")
    loop = control.feedback(kp * P.Kf * dplant, 1)
    y_ref = np.squeeze(control.forced_response(loop, T=res.t, U=res.r).outputs)
    np.testing.assert_allclose(res.y, y_ref, rtol=1e-9, atol=1e-12)


def test_p_stability_limit_is_routh_bound():
    """The docstring's bound Kp < 2 xi_h omega_h / Kv against python-control poles."""
    limit = 2 * P.xi_h * P.omega_h / P.Kv
    plant = Linear3Plant(P).to_control()
    for kp, stable in ((0.98 * limit, True), (1.02 * limit, False)):
        poles = control.feedback(kp * plant, 1).poles()
        assert bool(np.max(poles.real) < 0) is stable


@settings(max_examples=12, deadline=None)
@given(
    kp=st.floats(0.5, 15.0), ki=st.floats(0.0, 20.0), kd=st.floats(0.0, 0.05),
    delay=st.integers(0, 3), bits=st.sampled_from([0, 10, 12]), noise=st.floats(0.0, 5e-3),
    order=st.sampled_from([3, 5]), final_mm=st.floats(-60.0, 60.0),
)
def test_compiled_loop_equals_plain_python(kp, ki, kd, delay, bits, noise, order, final_mm):
    plant = Linear3Plant(P) if order == 3 else Linear5Plant(P)
    ctrl = PID(kp=kp, ki=ki, kd=kd)
    daq = Daq(delay_samples=delay, noise_rms=noise, adc_bits=bits, dac_bits=bits)
    ref = Sine(amplitude=abs(final_mm) * 1e-3, omega=3.0) if final_mm < 0 else Step(final_mm * 1e-3, at=0.01)
    rng = np.random.default_rng(5)
    res = simulate(plant, ctrl, ref, duration=0.5, ts=1e-3, daq=daq, rng=np.random.default_rng(5),
                   estimator=FullState())  # the plain loop feeds back the true state
    py = simulate_python(plant, ctrl, ref.evaluate(res.t), ts=1e-3, daq=daq,
                         noise=rng.standard_normal(res.t.size) if noise > 0 else None)
    np.testing.assert_allclose(res.y, py["y"], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(res.u, py["u"], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(res.signals["clamped"], py["clamped"])


def test_batch_equals_single_runs():
    plant = Linear5Plant(P)
    ctrls = [PID(kp=k, ki=0.5 * k) for k in np.linspace(1, 12, 7)]
    ref = Sine(amplitude=0.02, omega=0.4 * np.pi)
    batch = simulate_batch(plant, ctrls, ref, duration=2.0)
    for i, c in enumerate(ctrls):
        single = simulate(plant, c, ref, duration=2.0)
        np.testing.assert_array_equal(batch.y[i], single.y)
        np.testing.assert_array_equal(batch.u[i], single.u)
    assert batch.y.shape == (7, 2001) and not batch.failed.any()
    with pytest.raises(IndexError):
        batch[0]  # not logged
    logged = simulate_batch(plant, ctrls, ref, duration=2.0, log=True)
    np.testing.assert_array_equal(logged[3].y, batch.y[3])


def test_batch_over_plant_parameters():
    masses = [10.0, 25.0, 80.0]
    plants = [Linear3Plant(P.replace(mt=m)) for m in masses]
    batch = simulate_batch(plants, PID(kp=5.0), Step(0.02, at=0.1), duration=1.0)
    for i, m in enumerate(masses):
        single = simulate(Linear3Plant(P.replace(mt=m)), PID(kp=5.0), Step(0.02, at=0.1), duration=1.0)
        np.testing.assert_array_equal(batch.y[i], single.y)
    assert not np.array_equal(batch.y[0], batch.y[2])


def test_actuator_limit_and_clamped_flag():
    res = simulate(Linear3Plant(P), PID(kp=15.0), Step(final=0.08, at=0.0), duration=1.0)
    assert np.max(np.abs(res.u)) == pytest.approx(P.u0)
    clamped = res.signals["clamped"].astype(bool)
    assert clamped.any() and not clamped.all()
    raw = 15.0 * P.Kf * res.e  # what the P controller asked for
    np.testing.assert_array_equal(clamped, np.abs(raw) > P.u0)


def test_delay_shifts_the_applied_command():
    u = tuple(np.sin(np.arange(200) * 0.1))
    ref = Step(final=0.0)
    base = simulate(Linear3Plant(P), OpenLoop(u=u), ref, duration=0.199)
    late = simulate(Linear3Plant(P), OpenLoop(u=u), ref, duration=0.199, daq=Daq(delay_samples=2))
    np.testing.assert_allclose(late.y[2:], base.y[:-2], rtol=1e-12, atol=1e-18)
    assert late.y[2] == 0.0


def test_quantisation_steps_and_seeded_noise():
    daq = Daq(adc_bits=12, adc_range=5.0, noise_rms=2e-3)
    ref = Sine(amplitude=0.02, omega=2.0)
    a = simulate(Linear3Plant(P), PID(kp=3.0), ref, duration=1.0, daq=daq, rng=7)
    b = simulate(Linear3Plant(P), PID(kp=3.0), ref, duration=1.0, daq=daq, rng=7)
    c = simulate(Linear3Plant(P), PID(kp=3.0), ref, duration=1.0, daq=daq, rng=8)
    np.testing.assert_array_equal(a.signals["y_meas"], b.signals["y_meas"])
    assert not np.array_equal(a.signals["y_meas"], c.signals["y_meas"])
    # full-state feedback ignores the measurement; an estimator fed by it does not
    np.testing.assert_array_equal(a.y, c.y)
    fd7 = simulate(Linear3Plant(P), PID(kp=3.0), ref, duration=1.0, daq=daq, rng=7, estimator=FiniteDifference())
    fd8 = simulate(Linear3Plant(P), PID(kp=3.0), ref, duration=1.0, daq=daq, rng=8, estimator=FiniteDifference())
    assert not np.array_equal(fd7.y, fd8.y)
    lsb_m = 10.0 / 4096 / P.Kf  # 48.8 um
    steps = a.signals["y_meas"] / lsb_m
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-6)
    noise = a.signals["y_meas"] - a.y
    assert np.std(noise) == pytest.approx(np.sqrt((2e-3 / P.Kf) ** 2 + lsb_m**2 / 12), rel=0.15)


def test_non_finite_run_raises_with_time():
    with pytest.raises(SimulationError, match=r"non-finite at t = 0\.1"):
        simulate(Linear3Plant(P), PID(kp=1e308, kd=1e308), Step(final=1.0, at=0.1), duration=0.5)
    batch = simulate_batch(Linear3Plant(P), [PID(kp=1.0), PID(kp=1e308, kd=1e308)],
                           Step(final=1.0, at=0.1), duration=0.5)
    assert list(batch.failed) == [False, True]
    assert batch.fail_time[1] == pytest.approx(0.1) and np.isnan(batch.fail_time[0])
    assert np.isnan(batch.y[1, -1]) and np.isfinite(batch.y[0]).all()


def test_finite_difference_estimator_close_to_full_state_on_slow_signals():
    ref = Sine(amplitude=0.02, omega=0.4 * np.pi)
    full = simulate(Linear3Plant(P), PID(kp=5.0, kd=0.01), ref, duration=5.0)
    fd = simulate(Linear3Plant(P), PID(kp=5.0, kd=0.01), ref, duration=5.0, estimator=FiniteDifference())
    assert np.max(np.abs(fd.y - full.y)) < 1e-5
    assert "est_vel" in fd.signals and "est_vel" not in full.signals


def test_time_grid_validation():
    assert time_grid(10.0, 1e-3).size == 10001
    with pytest.raises(ValueError, match="does not divide"):
        time_grid(1.0, 0.3)
    with pytest.raises(ValueError, match="duration: must be finite and > 0"):
        time_grid(-1.0, 1e-3)
    with pytest.raises(ValueError, match="ts: must be finite and > 0"):
        time_grid(1.0, float("nan"))


def test_result_files(tmp_path):
    res = simulate(Linear5Plant(P), PID(kp=5.0), Step(0.02, at=1.0), duration=3.0)
    files = res.write(tmp_path)
    from ehservo.sim.timeseries import split_header

    header = [split_header(c)[0] for c in files["timeseries"].read_text().splitlines()[0].split(",")]
    assert header[:5] == ["t", "r", "y", "u", "e"]
    assert {"integral", "clamped", "x_pos", "i_valve"} <= set(header)
    data = np.loadtxt(files["timeseries"], delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 2], res.y, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(data[:, 4], data[:, 1] - data[:, 2], atol=1e-12)
    metrics = json.loads(files["metrics"].read_text())
    assert {"rise_time_s", "overshoot_pct", "settling_time_s", "iae", "chattering_index"} <= set(metrics)
    assert "phase_lag_deg" not in metrics
    run = json.loads(files["run"].read_text())
    assert run["plant"]["kind"] == "linear5" and run["controller"] == {"kind": "pid", "gains": PID(kp=5.0).gains()}
    assert {"numpy", "numba", "control", "ehservo"} <= set(run["versions"])
    assert files["response"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sine_metrics_present_for_sine():
    res = simulate(Linear3Plant(P), PID(kp=5.0), Sine(0.02, 0.4 * np.pi), duration=10.0)
    m = res.metrics()
    assert "amplitude_attenuation_pct" in m and "rise_time_s" not in m
    # P control of an integrating plant: first-order-like loop 1/(s/(Kp Kv)+1)
    wc = 5.0 * P.Kv
    w = 0.4 * np.pi
    assert m["phase_lag_deg"] == pytest.approx(np.degrees(np.arctan(w / wc)), abs=0.1)
    assert m["amplitude_attenuation_pct"] == pytest.approx((1 / np.hypot(1, w / wc) - 1) * 100, abs=0.1)


def test_argument_validation():
    with pytest.raises(ValueError, match="x0: must be 3 finite values"):
        simulate(Linear3Plant(), PID(), Step(0.01), duration=0.1, x0=np.zeros(5))
    with pytest.raises(ValueError, match="same controller type"):
        simulate_batch(Linear3Plant(), [PID(), OpenLoop()], Step(0.01), duration=0.1)
    with pytest.raises(ValueError, match="substeps"):
        simulate(Linear3Plant(), PID(), Step(0.01), duration=0.1, substeps=0)


def test_metrics_undefined_on_too_short_records_are_null():
    res = simulate(Linear3Plant(P), PID(kp=5.0), Sine(0.02, 0.4 * np.pi), duration=4.0)
    m = res.metrics()
    assert m["amplitude_attenuation_pct"] is None and m["phase_lag_deg"] is None
    assert m["iae"] > 0


def test_single_period_sine_is_fitted_over_the_whole_record():
    """The paper's 0.2 pi rad/s sine holds one period in 10 s: still measured."""
    w = 0.2 * np.pi
    res = simulate(Linear3Plant(P), PID(kp=5.0), Sine(0.02, w), duration=10.0)
    m = res.metrics()
    wc = 5.0 * P.Kv
    # the 0.17-s start-up transient of the P loop biases a whole-record fit only slightly
    assert m["phase_lag_deg"] == pytest.approx(np.degrees(np.arctan(w / wc)), abs=0.3)
    assert m["amplitude_attenuation_pct"] == pytest.approx((1 / np.hypot(1, w / wc) - 1) * 100, abs=0.3)
