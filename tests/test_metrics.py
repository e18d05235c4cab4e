"""Tests of ehservo.analysis.metrics (docs/equations.md §7) against independent computations.

Reference values come from closed forms, from root finding on analytic
expressions (scipy.optimize.brentq) and from python-control's step_info,
never from the module's own output (except where the brief asks that the
vectorised helpers agree with the scalar entry points).
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from ehservo.analysis import metrics as M
from ehservo.analysis.metrics import (
    chattering_index,
    effort_metrics,
    iae,
    ise,
    itae,
    max_abs,
    rmse,
    sine_metrics,
    step_metrics,
    total_variation,
    tracking_metrics,
)

STEP_KEYS = {
    "rise_time_s",
    "peak_time_s",
    "overshoot_pct",
    "settling_time_s",
    "steady_state_value_m",
    "steady_state_error_m",
}


def second_order(t, zeta, wn):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    t = np.asarray(t, dtype=float)
    wd = wn * math.sqrt(1.0 - zeta**2)
    y = 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t)
    )
    return np.where(t >= 0, y, 0.0)


def analytic_step_times(zeta, wn, band=0.05):
    """Rise (10-90 %) and settling time of the analytic response by brentq."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    tp = math.pi / wd

    def f(x):
        return float(second_order(x, zeta, wn))

    t10 = brentq(lambda x: f(x) - 0.1, 0.0, tp)
    t90 = brentq(lambda x: f(x) - 0.9, 0.0, tp)
    # Last exit from the band: scan a fine grid (independent of the sample
    # grid used by the metric), then refine the bracketing interval.
    ts = 4.0 / (zeta * wn) * 2.0
    grid = np.linspace(0.0, ts, 200_001)
    dev = np.abs(second_order(grid, zeta, wn) - 1.0) - band
    j = np.flatnonzero(dev > 0)[-1]
    tset = brentq(lambda x: abs(f(x) - 1.0) - band, grid[j], grid[j + 1])
    return t90 - t10, tp, tset


# --------------------------------------------------------------------------
# step: closed forms
# --------------------------------------------------------------------------


def test_first_order_step_closed_form():
    tau = 0.5
    t = np.linspace(0.0, 5.0, 5001)  # dt = 1 ms
    y = 1.0 - np.exp(-t / tau)
    m = step_metrics(t, y, final_value=1.0)
    # Linear interpolation error ~ y'' dt^2 / 8 / y' ~ 1e-6 s here.
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=1e-5)
    assert m.settling_time_s == pytest.approx(tau * math.log(20.0), abs=1e-5)
    assert m.overshoot_pct == 0.0
    # monotone response: the extreme is the last sample
    assert m.peak_time_s == pytest.approx(5.0)
    # time average of 1 - exp(-t/tau) over [4.5, 5]
    ss = 1.0 - tau * (math.exp(-4.5 / tau) - math.exp(-5.0 / tau)) / 0.5
    assert m.steady_state_value_m == pytest.approx(ss, abs=1e-9)
    assert m.steady_state_error_m == pytest.approx(1.0 - ss, abs=1e-9)


@pytest.mark.parametrize(("zeta", "wn"), [(0.2, 10.0), (0.45, 25.0), (0.7, 6.0)])
def test_second_order_step_closed_form(zeta, wn):
    dt = 1e-3
    t = np.arange(0.0, 12.0 / (zeta * wn), dt)
    y = second_order(t, zeta, wn)
    m = step_metrics(t, y, final_value=1.0)
    rise, tp, tset = analytic_step_times(zeta, wn)
    os_pct = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    # parabolic refinement: peak value and time far better than one sample
    assert m.overshoot_pct == pytest.approx(os_pct, abs=1e-3)
    assert m.peak_time_s == pytest.approx(tp, abs=dt / 20)
    assert m.rise_time_s == pytest.approx(rise, abs=1e-5)
    assert m.settling_time_s == pytest.approx(tset, abs=1e-5)
    assert m.steady_state_value_m == pytest.approx(1.0, abs=1e-3)


def test_peak_refinement_beats_sample_grid():
    """With a coarse grid the parabolic peak is much closer than the best sample."""
    zeta, wn, dt = 0.3, 10.0, 0.02
    t = np.arange(0.0, 5.0, dt) + 0.007  # peak not on a sample
    t = np.concatenate(([0.0], t))
    y = second_order(t, zeta, wn)
    m = step_metrics(t, y, final_value=1.0)
    tp = math.pi / (wn * math.sqrt(1 - zeta**2))
    sample_err = abs(t[np.argmax(y)] - tp)
    assert abs(m.peak_time_s - tp) < sample_err / 3
    os_pct = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    assert m.overshoot_pct == pytest.approx(os_pct, abs=0.05)


@pytest.mark.parametrize(("zeta", "wn"), [(0.3, 8.0), (0.6, 15.0)])
def test_second_order_step_matches_control_step_info(zeta, wn):
    dt = 1e-3
    t = np.arange(0.0, 12.0 / (zeta * wn), dt)
    sys = control.tf([wn**2], [1.0, 2.0 * zeta * wn, wn**2])
    info = control.step_info(sys, t, SettlingTimeThreshold=0.05)
    _, y = control.step_response(sys, t)
    m = step_metrics(t, np.asarray(y).ravel(), final_value=1.0)
    # step_info works on samples without interpolation: agree within a sample
    assert m.rise_time_s == pytest.approx(info["RiseTime"], abs=2 * dt)
    assert m.peak_time_s == pytest.approx(info["PeakTime"], abs=dt)
    assert m.settling_time_s == pytest.approx(info["SettlingTime"], abs=2 * dt)
    assert m.overshoot_pct == pytest.approx(info["Overshoot"], abs=0.01)


def test_step_at_t0_gives_durations_from_t0():
    zeta, wn, dt = 0.35, 12.0, 1e-3
    n0 = 1500
    t = np.arange(5000) * dt
    t0 = t[n0]
    base = step_metrics(t, second_order(t, zeta, wn), final_value=1.0)
    y = np.where(t >= t0, second_order(t - t0, zeta, wn), 0.0)
    shifted = step_metrics(t, y, final_value=1.0, t0=t0)
    # times are durations: independent of when the step happens (not t0 + ...)
    rise, tp, tset = analytic_step_times(zeta, wn)
    assert shifted.peak_time_s == pytest.approx(tp, abs=dt / 20)
    assert shifted.settling_time_s == pytest.approx(tset, abs=1e-5)
    for key in ("rise_time_s", "peak_time_s", "settling_time_s", "overshoot_pct"):
        assert shifted.to_dict()[key] == pytest.approx(base.to_dict()[key], abs=1e-9)
    # pre-step samples are ignored: garbage before t0 changes nothing
    y_bad = y.copy()
    y_bad[: n0 - 1] = 50.0
    again = step_metrics(t, y_bad, final_value=1.0, t0=t0, initial_value=0.0)
    assert again.to_dict() == pytest.approx(shifted.to_dict())


def test_negative_step():
    zeta, wn = 0.4, 10.0
    t = np.arange(0.0, 3.0, 1e-3)
    y = 2.0 - 3.0 * second_order(t, zeta, wn)  # from 2 m down to -1 m
    m = step_metrics(t, y, final_value=-1.0)
    rise, tp, tset = analytic_step_times(zeta, wn)
    os_pct = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    assert m.overshoot_pct == pytest.approx(os_pct, abs=1e-3)
    assert m.peak_time_s == pytest.approx(tp, abs=1e-4)
    assert m.rise_time_s == pytest.approx(rise, abs=1e-5)
    assert m.settling_time_s == pytest.approx(tset, abs=1e-5)
    assert m.steady_state_value_m == pytest.approx(-1.0, abs=1e-3)


def test_never_settling_gives_none_and_valid_json():
    t = np.arange(0.0, 10.0, 1e-3)
    y = 1.0 - np.cos(3.0 * t)  # undamped: swings 0..2 for ever
    assert abs(y[-1] - 1.0) > 0.05
    m = step_metrics(t, y, final_value=1.0)
    assert m.settling_time_s is None
    d = m.to_dict()
    assert set(d) == STEP_KEYS
    assert d["settling_time_s"] is None
    assert m.overshoot_pct == pytest.approx(100.0, abs=1e-4)
    json.dumps(d, allow_nan=False)


def test_never_reaching_90_percent_gives_no_rise_time():
    t = np.linspace(0.0, 1.0, 101)
    y = 0.5 * t  # reaches only 50 %
    m = step_metrics(t, y, final_value=1.0)
    assert m.rise_time_s is None
    assert m.settling_time_s is None
    assert m.overshoot_pct == 0.0
    assert m.steady_state_error_m == pytest.approx(1.0 - 0.5 * 0.95, abs=1e-12)
    json.dumps(m.to_dict(), allow_nan=False)


def test_always_inside_band_settles_at_zero():
    t = np.linspace(0.0, 1.0, 101)
    y = 1.0 + 0.01 * np.sin(20 * t)
    m = step_metrics(t, y, final_value=1.0, initial_value=0.0)
    assert m.settling_time_s == 0.0


def test_settling_band_is_configurable():
    tau = 0.2
    t = np.linspace(0.0, 3.0, 3001)
    y = 1.0 - np.exp(-t / tau)
    m = step_metrics(t, y, final_value=1.0, band=0.02)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=1e-5)


# --------------------------------------------------------------------------
# step: hypothesis properties
# --------------------------------------------------------------------------

step_case = st.tuples(
    st.floats(0.15, 0.9),  # zeta
    st.floats(3.0, 30.0),  # wn
    st.integers(0, 400),  # index of t0
)


def _step_record(zeta, wn, k0, dt=2e-3, n=2000):
    t = np.arange(n) * dt
    t0 = t[k0]
    y = np.where(t >= t0, second_order(t - t0, zeta, wn), 0.0)
    return t, y, t0


def _assert_same_step(a, b, *, value_scale=1.0):
    da, db = a.to_dict(), b.to_dict()
    for key in ("rise_time_s", "peak_time_s", "settling_time_s"):
        if da[key] is None:
            assert db[key] is None
        else:
            assert db[key] == pytest.approx(da[key], rel=1e-9, abs=1e-9)
    assert db["overshoot_pct"] == pytest.approx(da["overshoot_pct"], rel=1e-9, abs=1e-9)
    for key in ("steady_state_value_m", "steady_state_error_m"):
        assert db[key] == pytest.approx(value_scale * da[key], rel=1e-9, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(case=step_case, shift=st.floats(-50.0, 50.0))
def test_step_time_shift_invariance(case, shift):
    t, y, t0 = _step_record(*case)
    a = step_metrics(t, y, final_value=1.0, t0=t0)
    b = step_metrics(t + shift, y, final_value=1.0, t0=t0 + shift)
    _assert_same_step(a, b)


@settings(max_examples=30, deadline=None)
@given(
    case=step_case,
    factor=st.floats(1e-3, 1e3) | st.floats(-1e3, -1e-3),
    offset=st.floats(-1.0, 1.0),
    explicit_initial=st.booleans(),
)
def test_step_scaling_invariance(case, factor, offset, explicit_initial):
    t, y, t0 = _step_record(*case)
    init_a = 0.0 if explicit_initial else None
    a = step_metrics(t, y + offset, final_value=1.0 + offset, t0=t0,
                     initial_value=None if init_a is None else init_a + offset)
    b = step_metrics(
        t,
        factor * (y + offset),
        final_value=factor * (1.0 + offset),
        t0=t0,
        initial_value=None if init_a is None else factor * (init_a + offset),
    )
    _assert_same_step(a, b, value_scale=factor)


# --------------------------------------------------------------------------
# sine
# --------------------------------------------------------------------------


def test_sine_recovers_construction_with_noise():
    rng = np.random.default_rng(1234)
    amp, w = 0.02, 2 * math.pi * 0.2
    a_out, phi_out, c = 0.019, -0.3, 0.001
    t = np.arange(0.0, 25.0, 1e-3)
    y = a_out * np.sin(w * t + phi_out) + c + rng.normal(0.0, 1e-5, t.size)
    m = sine_metrics(t, y, amplitude=amp, omega=w)
    assert m.amplitude_attenuation_pct == pytest.approx(-5.0, abs=0.01)
    assert m.phase_lag_deg == pytest.approx(math.degrees(0.3), abs=0.01)
    assert m.amplitude_m == pytest.approx(a_out, rel=1e-3)
    assert m.offset_m == pytest.approx(c, abs=1e-6)
    d = m.to_dict()
    assert set(d) == {"amplitude_attenuation_pct", "phase_lag_deg"}
    json.dumps(d, allow_nan=False)


def test_sine_with_reference_phase_and_lead():
    w = 2 * math.pi * 0.1
    t = np.arange(0.0, 40.0, 2e-3)
    # reference phase 0.5 rad, output leads it by 20 deg and is 10 % larger
    y = 1.1 * np.sin(w * t + 0.5 + math.radians(20.0))
    m = sine_metrics(t, y, amplitude=1.0, omega=w, phase=0.5)
    assert m.amplitude_attenuation_pct == pytest.approx(10.0, abs=1e-6)
    assert m.phase_lag_deg == pytest.approx(-20.0, abs=1e-6)


def test_sine_lag_wraps_to_half_open_interval():
    w = 2.0
    t = np.arange(0.0, 20.0, 1e-3)
    y = np.sin(w * t - math.radians(200.0))  # 200 deg lag == 160 deg lead
    m = sine_metrics(t, y, amplitude=1.0, omega=w)
    assert m.phase_lag_deg == pytest.approx(-160.0, abs=1e-6)
    y = -np.sin(w * t)  # exactly 180 deg: reported as +180, not -180
    m = sine_metrics(t, y, amplitude=1.0, omega=w)
    assert m.phase_lag_deg == pytest.approx(180.0, abs=1e-6)


def test_sine_transient_is_skipped():
    w = 2 * math.pi * 0.2  # period 5 s
    t = np.arange(0.0, 30.0, 1e-3)
    transient = -0.02 * np.exp(-t / 0.4)
    y = 0.018 * np.sin(w * t - 0.2) + transient
    default = sine_metrics(t, y, amplitude=0.02, omega=w)
    assert default.amplitude_attenuation_pct == pytest.approx(-10.0, abs=1e-3)
    assert default.phase_lag_deg == pytest.approx(math.degrees(0.2), abs=1e-3)
    # fitting from t = 0 lets the transient bias the fit noticeably
    naive = sine_metrics(t, y, amplitude=0.02, omega=w, t_start=0.0)
    assert abs(naive.amplitude_attenuation_pct + 10.0) > 0.1
    # an explicit later start works too
    late = sine_metrics(t, y, amplitude=0.02, omega=w, t_start=12.0)
    assert late.amplitude_attenuation_pct == pytest.approx(-10.0, abs=1e-6)


def test_sine_uses_whole_periods_only():
    """A tail of a fraction of a period (with a different signal) is ignored."""
    w = 2 * math.pi * 0.5  # period 2 s
    t = np.arange(0.0, 9.5, 1e-3)  # after t_start = 2: 3 whole periods + 1.5 s
    y = np.sin(w * t)
    y[t >= 8.0] += 0.5  # corrupt only the partial period at the end
    m = sine_metrics(t, y, amplitude=1.0, omega=w)
    assert m.amplitude_attenuation_pct == pytest.approx(0.0, abs=1e-9)
    assert m.phase_lag_deg == pytest.approx(0.0, abs=1e-9)
    assert m.offset_m == pytest.approx(0.0, abs=1e-9)


def test_sine_needs_one_whole_period():
    w = 2 * math.pi  # period 1 s
    t = np.arange(0.0, 1.9, 1e-3)  # default t_start = 1: only 0.9 s left
    with pytest.raises(ValueError, match="whole period"):
        sine_metrics(t, np.sin(w * t), amplitude=1.0, omega=w)
    # but from t_start = 0 there is one
    m = sine_metrics(t, np.sin(w * t), amplitude=1.0, omega=w, t_start=0.0)
    assert m.amplitude_attenuation_pct == pytest.approx(0.0, abs=1e-9)


sine_case = st.tuples(
    st.floats(0.2, 3.0),  # omega, rad/s
    st.floats(0.5, 1.5),  # amplitude ratio
    st.floats(-2.5, 2.5),  # output phase, rad
    st.floats(-0.5, 0.5),  # offset
)


def _lag_close(a, b, tol=1e-7):
    return abs(((a - b) + 180.0) % 360.0 - 180.0) < tol


@settings(max_examples=30, deadline=None)
@given(case=sine_case, shift=st.floats(-100.0, 100.0))
def test_sine_time_shift_invariance(case, shift):
    w, ratio, phi, c = case
    period = 2 * math.pi / w
    t = np.linspace(0.0, 4.0 * period, 4001)
    y = ratio * np.sin(w * t + phi) + c
    a = sine_metrics(t, y, amplitude=1.0, omega=w, phase=0.3)
    # same samples, time axis shifted: the same reference is sin(w t' + 0.3 - w s)
    b = sine_metrics(t + shift, y, amplitude=1.0, omega=w, phase=0.3 - w * shift)
    assert b.amplitude_attenuation_pct == pytest.approx(a.amplitude_attenuation_pct, abs=1e-7)
    assert _lag_close(a.phase_lag_deg, b.phase_lag_deg)
    # and both equal the construction
    assert a.amplitude_attenuation_pct == pytest.approx((ratio - 1.0) * 100, abs=1e-7)
    assert _lag_close(a.phase_lag_deg, math.degrees(0.3 - phi))


@settings(max_examples=30, deadline=None)
@given(case=sine_case, factor=st.floats(1e-3, 1e3))
def test_sine_scaling_invariance(case, factor):
    w, ratio, phi, c = case
    t = np.linspace(0.0, 3.5 * 2 * math.pi / w, 3001)
    y = ratio * np.sin(w * t + phi) + c
    a = sine_metrics(t, y, amplitude=1.0, omega=w)
    b = sine_metrics(t, factor * y, amplitude=factor, omega=w)
    assert b.amplitude_attenuation_pct == pytest.approx(a.amplitude_attenuation_pct, abs=1e-7)
    assert _lag_close(a.phase_lag_deg, b.phase_lag_deg)
    assert b.amplitude_m == pytest.approx(factor * a.amplitude_m, rel=1e-9)
    assert b.offset_m == pytest.approx(factor * a.offset_m, rel=1e-7, abs=1e-9 * factor)


# --------------------------------------------------------------------------
# tracking
# --------------------------------------------------------------------------


def test_tracking_closed_forms_exponential():
    T = 4.0
    t = np.linspace(0.0, T, 4001)
    e = np.exp(-t)
    m = tracking_metrics(t, e)
    # trapezoid error ~ T dt^2 / 12 * max|e''| ~ 3e-7
    assert m.iae == pytest.approx(1.0 - math.exp(-T), abs=1e-6)
    assert m.ise == pytest.approx(0.5 * (1.0 - math.exp(-2 * T)), abs=1e-6)
    assert m.itae == pytest.approx(1.0 - (1.0 + T) * math.exp(-T), abs=1e-6)
    assert m.max_abs_error_m == 1.0
    # negative error: same integrals
    m2 = tracking_metrics(t, -e)
    assert m2.iae == pytest.approx(m.iae)
    assert m2.itae == pytest.approx(m.itae)


def test_tracking_t_from_window():
    T, t1 = 5.0, 1.0
    t = np.linspace(0.0, T, 5001)
    m = tracking_metrics(t, np.exp(-t), t_from=t1)
    assert m.iae == pytest.approx(math.exp(-t1) - math.exp(-T), abs=1e-6)
    # ITAE weight starts at the window: int_{t1}^{T} (t - t1) exp(-t) dt
    L = T - t1
    assert m.itae == pytest.approx(math.exp(-t1) * (1 - (1 + L) * math.exp(-L)), abs=1e-6)
    assert m.max_abs_error_m == pytest.approx(math.exp(-t1))


def test_rmse_of_sine_over_whole_periods():
    n = 1000
    t = np.arange(n) * 1e-3
    e = 0.3 * np.sin(2 * math.pi * 5.0 * t)  # 5 whole periods, endpoint excluded
    assert rmse(e) == pytest.approx(0.3 / math.sqrt(2.0), rel=1e-12)
    assert max_abs(e) == pytest.approx(0.3, rel=1e-9)
    d = tracking_metrics(t, e).to_dict()
    assert set(d) == {"iae", "ise", "itae", "rmse_m", "max_abs_error_m"}
    # IAE of |0.3 sin| over 5 whole periods of 0.2 s is 5 * 2 * 0.3 * 0.2 / pi;
    # trapezoid relative error ~ (w dt)^2 / 12 ~ 1e-6 on a 0.1 ms grid
    t2 = np.linspace(0.0, 1.0, 10_001)
    iae_sine = tracking_metrics(t2, 0.3 * np.sin(2 * math.pi * 5.0 * t2)).iae
    assert iae_sine == pytest.approx(5 * 2 * 0.3 * 0.2 / math.pi, rel=1e-5)


def test_vectorised_tracking_equals_per_row():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 2.0, 801)
    e = rng.normal(size=(3, 4, t.size)) * np.exp(-t)
    out = {"iae": iae(t, e), "ise": ise(t, e), "itae": itae(t, e),
           "rmse_m": rmse(e), "max_abs_error_m": max_abs(e)}
    for v in out.values():
        assert v.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            row = tracking_metrics(t, e[i, j]).to_dict()
            for key, arr in out.items():
                assert arr[i, j] == pytest.approx(row[key], rel=1e-12, abs=1e-15)
    assert isinstance(iae(t, e[0, 0]), float)


def test_vectorised_propagates_non_finite():
    t = np.linspace(0.0, 1.0, 11)
    e = np.zeros((2, 11))
    e[1, 5] = np.inf
    out = iae(t, e)
    assert out[0] == 0.0 and math.isinf(out[1])
    assert math.isinf(total_variation(e)[1])


# --------------------------------------------------------------------------
# effort
# --------------------------------------------------------------------------


def test_total_variation_known_sequence():
    assert total_variation([0.0, 1.0, -1.0, 2.0, 2.0]) == pytest.approx(6.0)
    batch = np.array([[0.0, 1.0, -1.0, 2.0], [5.0, 5.0, 5.0, 5.0], [0.0, -1.0, 1.0, -1.0]])
    np.testing.assert_allclose(total_variation(batch), [6.0, 0.0, 5.0])


def test_chattering_high_frequency_is_one():
    dt = 1e-3
    t = np.arange(2000) * dt
    sine = np.sin(2 * math.pi * 200.0 * t)
    square = np.sign(np.sin(2 * math.pi * 200.0 * t + 0.4))
    assert chattering_index(sine, dt) == pytest.approx(1.0, abs=1e-9)
    assert chattering_index(square + 3.0, dt) == pytest.approx(1.0, abs=1e-9)
    m = effort_metrics(t, square)
    assert m.chattering_index == pytest.approx(1.0, abs=1e-9)
    # TV of a +-1 square wave: 2 V per sign change
    assert m.control_total_variation_v == pytest.approx(2.0 * np.count_nonzero(np.diff(square)))
    assert set(m.to_dict()) == {"control_total_variation_v", "chattering_index"}


def test_chattering_slow_sine_is_zero_and_constant_is_zero():
    dt = 1e-3
    t = np.arange(10_000) * dt
    assert chattering_index(np.sin(2 * math.pi * 0.2 * t), dt) < 1e-6
    assert chattering_index(np.full(1000, 0.1), dt) == 0.0
    assert effort_metrics(t, np.full(t.size, -2.7)).chattering_index == 0.0


def test_chattering_mixture_closed_form_and_monotone():
    dt = 1e-3
    t = np.arange(4000) * dt
    slow = np.sin(2 * math.pi * 0.25 * t)
    fast = np.sin(2 * math.pi * 150.0 * t)
    w = np.linspace(0.0, 1.0, 11)
    u = (1 - w)[:, None] * slow + w[:, None] * fast  # batch (11, N)
    ci = chattering_index(u, dt)
    # exact-bin, orthogonal sinusoids: share = w^2 / ((1 - w)^2 + w^2)
    np.testing.assert_allclose(ci, w**2 / ((1 - w) ** 2 + w**2), atol=1e-9)
    assert np.all(np.diff(ci) > 0)
    # the cutoff is configurable: above 150 Hz nothing is left
    assert np.all(chattering_index(u, dt, cutoff_hz=200.0) < 1e-9)


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------


T_OK = np.linspace(0.0, 1.0, 101)
Y_OK = 1.0 - np.exp(-10 * T_OK)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"t": T_OK[:-1]}, "same length"),
        ({"t": np.stack([T_OK, T_OK])}, "t must be 1-D"),
        ({"y": np.stack([Y_OK, Y_OK])}, "y must be 1-D"),
        ({"t": T_OK[::-1].copy()}, "t must be strictly increasing"),
        ({"t": np.where(np.arange(101) == 5, T_OK[4], T_OK)}, "t must be strictly increasing"),
        ({"y": np.where(np.arange(101) == 5, np.nan, Y_OK)}, "y must be finite"),
        ({"t": np.where(np.arange(101) == 100, np.inf, T_OK)}, "t must be finite"),
        ({"band": 0.0}, "band"),
        ({"band": 1.0}, "band"),
        ({"band": float("nan")}, "band"),
        ({"steady_window": 0.0}, "steady_window"),
        ({"steady_window": 1.5}, "steady_window"),
        ({"final_value": 0.0, "initial_value": 0.0}, "step size"),
        ({"final_value": float("inf")}, "final_value"),
        ({"t0": -1.0}, "t0"),
        ({"t0": 1.0}, "t0"),
        ({"t": T_OK[:1], "y": Y_OK[:1]}, "at least 2"),
    ],
)
def test_step_validation(kwargs, pattern):
    args = {"t": T_OK, "y": Y_OK, "final_value": 1.0} | kwargs
    t, y = args.pop("t"), args.pop("y")
    with pytest.raises(ValueError, match=pattern):
        step_metrics(t, y, **args)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"amplitude": 0.0}, "amplitude"),
        ({"amplitude": -1.0}, "amplitude"),
        ({"omega": 0.0}, "omega"),
        ({"phase": float("nan")}, "phase"),
        ({"t_start": -1.0}, "t_start"),
        # default t_start = 1 s leaves 0.3 s of a 1 s period
        ({"t_start": None}, "whole period"),
        # 2 samples per period: sin(omega t) vanishes on every sample
        ({"omega": math.pi / 0.05}, "coarsely sampled"),
    ],
)
def test_sine_validation(kwargs, pattern):
    t = np.linspace(0.0, 1.3, 27)  # dt = 0.05 s, 1.3 s of record
    args = {"amplitude": 1.0, "omega": 2 * math.pi, "t_start": 0.0} | kwargs
    with pytest.raises(ValueError, match=pattern):
        sine_metrics(t, np.sin(2 * math.pi * t), **args)


def test_tracking_and_effort_validation():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match="same length"):
        tracking_metrics(t, np.zeros(10))
    with pytest.raises(ValueError, match="e must be finite"):
        tracking_metrics(t, np.full(11, np.nan))
    with pytest.raises(ValueError, match="t_from"):
        tracking_metrics(t, np.zeros(11), t_from=2.0)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., N\)"):
        iae(t, np.zeros((3, 10)))
    with pytest.raises(ValueError, match="strictly increasing"):
        itae(t[::-1], np.zeros(11))
    with pytest.raises(ValueError, match="uniformly sampled"):
        effort_metrics(t**2, np.zeros(11))
    with pytest.raises(ValueError, match="dt"):
        chattering_index(np.zeros(11), 0.0)
    with pytest.raises(ValueError, match="cutoff_hz"):
        effort_metrics(t, np.zeros(11), cutoff_hz=-1.0)


def test_public_api():
    assert set(M.__all__) >= {
        "StepMetrics", "SineMetrics", "TrackingMetrics", "EffortMetrics",
        "step_metrics", "sine_metrics", "tracking_metrics", "effort_metrics",
        "iae", "ise", "itae", "rmse", "max_abs", "total_variation", "chattering_index",
    }
    for name in M.__all__:
        assert hasattr(M, name)
    m = step_metrics(T_OK, Y_OK, final_value=1.0)
    with pytest.raises(AttributeError):
        m.rise_time_s = 1.0  # frozen


@pytest.mark.parametrize("dt", [1e-3, 9e-3, 10e-3, 20e-3, 0.1])
def test_chattering_cutoff_any_period(dt):
    """At or above Nyquist the 50 Hz cutoff becomes f_N / 2; the index is then the
    power share above f_N / 2, checked against a direct FFT sum (no scipy.signal)."""
    nyquist = 0.5 / dt
    expected_cut = 50.0 if 50.0 < nyquist else 0.5 * nyquist
    assert M.chattering_cutoff_hz(dt) == expected_cut
    n = 400
    t = np.arange(n) * dt
    rng = np.random.default_rng(3)
    u = np.sin(2 * np.pi * 0.5 * t) + 0.3 * rng.standard_normal(n)
    spec = np.abs(np.fft.rfft(u - u.mean())) ** 2
    spec[1:-1] *= 2.0  # one-sided (n even: the last bin is Nyquist, counted once)
    f = np.fft.rfftfreq(n, dt)
    want = spec[f > expected_cut].sum() / spec.sum()
    assert math.isclose(float(chattering_index(u, dt)), want, rel_tol=1e-9)
    m = effort_metrics(t, u)  # no error for any ts (issue 14: ts >= 10 ms failed)
    assert 0.0 <= m.chattering_index <= 1.0


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 3001), rows=st.integers(1, 3), seed=st.integers(0, 2**16),
       dt=st.sampled_from([1e-4, 1e-3, 2.5e-3, 10e-3]), cutoff=st.floats(0.5, 400.0),
       scale=st.floats(1e-6, 1e3), offset=st.floats(-50.0, 50.0))
def test_one_sided_power_and_the_chattering_index_are_scipys_periodogram(n, rows, seed, dt, cutoff, scale, offset):
    """``one_sided_power`` is ``scipy.signal.periodogram(detrend="constant")`` without its density
    scale ``dt / N`` (odd and even lengths: the Nyquist bin), and the chattering index is the share
    of scipy's periodogram above the cutoff, for any length, period, cutoff and offset."""
    from scipy.signal import periodogram

    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    u = offset + scale * (np.sin(2 * np.pi * 0.7 * t)[None] + rng.standard_normal((rows, n)))
    f_ref, p_ref = periodogram(u, fs=1.0 / dt, detrend="constant", axis=-1)
    f, pxx = M.one_sided_power(u, dt)
    np.testing.assert_array_equal(f, f_ref)
    # the mean's residue in the DC bin is rounding of the size of |offset|, not of the signal
    np.testing.assert_allclose(pxx[:, 1:] * dt / n, p_ref[:, 1:], rtol=1e-9, atol=1e-12 * scale ** 2 * dt)
    cut = M.chattering_cutoff_hz(dt, cutoff)
    want = np.clip(np.sum(p_ref[:, f_ref > cut], axis=-1) / np.sum(p_ref, axis=-1), 0.0, 1.0)
    np.testing.assert_allclose(np.atleast_1d(chattering_index(u, dt, cutoff)), want, rtol=1e-9, atol=1e-12)


def test_total_variation_flushes_subnormals():
    u = np.array([0.0, 5e-321, 0.0, 1e-3])
    assert total_variation(u[:3]) == 0.0
    assert total_variation(u) == pytest.approx(1e-3)


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(1, 13), n=st.integers(2, 300), seed=st.integers(0, 2**16), fn=st.sampled_from(
    ["iae", "ise", "itae", "total_variation"]), shape3=st.booleans())
def test_batch_indices_are_the_single_run_values_bit_for_bit(rows, n, seed, fn, shape3):
    """A batch's integral indices and total variation, evaluated a block of rows at a time, equal
    each run's own value exactly, whatever the batch size (also for (..., N) batches)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    e = rng.normal(0.0, 1e-3, (rows, n)) * rng.choice([1.0, 1e-9, 1e6], (rows, 1))
    f = getattr(M, fn)
    call = (lambda x: f(x)) if fn == "total_variation" else (lambda x: f(t, x))
    if shape3 and rows % 2 == 0:
        e = e.reshape(2, rows // 2, n)
    got = np.asarray(call(e))
    ref = np.array([call(row) for row in e.reshape(-1, n)]).reshape(e.shape[:-1])
    assert got.shape == e.shape[:-1]
    assert np.array_equal(got, ref)


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 13), n=st.integers(2, 300), seed=st.integers(0, 2**16),
       kind=st.sampled_from(["iae", "itae"]))
def test_tracking_index_is_the_trapezoid_of_the_error_bit_for_bit(rows, n, seed, kind):
    """The tuning cost's fused IAE / ITAE equals scipy's trapezoid of |r - y| (times t - t0), row by row."""
    from scipy.integrate import trapezoid

    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    r = rng.normal(0.0, 0.02, n)
    y = r + rng.normal(0.0, 1e-3, (rows, n)) * rng.choice([1.0, 1e-9, 1e6], (rows, 1))
    got = M.tracking_index(kind, t, r, y)
    weight = (t - t[0]) if kind == "itae" else 1.0
    want = np.array([trapezoid(weight * np.abs(r - row), t) for row in y])
    assert got.shape == (rows,) and np.array_equal(got, want)
    assert np.array_equal(got, np.atleast_1d(getattr(M, kind)(t, r - y)))


def test_tracking_index_checks_its_arguments():
    t = np.linspace(0.0, 1.0, 5)
    with pytest.raises(ValueError, match="kind"):
        M.tracking_index("ise", t, t, np.zeros((1, 5)))
    with pytest.raises(ValueError, match="shapes"):
        M.tracking_index("iae", t, t, np.zeros((1, 4)))
    with pytest.raises(ValueError, match="t"):
        M.tracking_index("iae", t[::-1], t, np.zeros((1, 5)))
