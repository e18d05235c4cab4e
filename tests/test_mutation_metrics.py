"""Edges the metrics' tests missed (issue 25): the settling band's edge, nearly uniform grids,
the sine fit's window and slack, the checks' exact messages, subnormal and underflowing signals.

Expected values are hand computations on piecewise-linear responses with exactly
representable numbers, so ``<=`` against ``<`` and every tolerance is decided by the test;
fits are checked against numpy's own least squares and integrals against scipy's trapezoid.
"""

import numpy as np
import pytest

from ehservo.analysis.metrics import chattering_cutoff_hz, effort_metrics, sine_fit_start, sine_metrics, step_metrics

T = np.array([0.0, 1.0, 2.0, 3.0, 4.0])


def test_a_response_ending_exactly_on_the_upper_band_edge_is_settled():
    # final 1, step 1, band 0.25: the band is [0.75, 1.25]; y leaves it last at sample 2 (1.5)
    # and reaches the edge 1.25 at t = 3 (linear between (2, 1.5) and (3, 1.25))
    m = step_metrics(T, [0.0, 0.5, 1.5, 1.25, 1.25], final_value=1.0, initial_value=0.0, band=0.25)
    assert m.settling_time_s == 3.0


def test_a_response_ending_exactly_on_the_lower_band_edge_is_settled():
    # last outside sample 1 (0.5); the edge 0.75 is crossed halfway to (2, 1.0): t = 1.5
    m = step_metrics(T, [0.0, 0.5, 1.0, 0.75, 0.75], final_value=1.0, initial_value=0.0, band=0.25)
    assert m.settling_time_s == 1.5


def test_a_response_entering_the_band_at_its_last_sample_is_settled():
    # last outside sample 3 (1.75, one before the end), inside at sample 4 (1.0): the edge 1.25
    # is crossed 2/3 of the way from (3, 1.75) to (4, 1.0): t = 3 + 0.5 / 0.75
    m = step_metrics(T, [0.0, 0.5, 1.0, 1.75, 1.0], final_value=1.0, initial_value=0.0, band=0.25)
    assert m.settling_time_s == pytest.approx(3.0 + 0.5 / 0.75, rel=1e-15)


def test_a_last_sample_just_outside_the_edge_is_not_settled():
    m = step_metrics(T, [0.0, 0.5, 1.0, 1.0, 1.25 + 2**-50], final_value=1.0, initial_value=0.0, band=0.25)
    assert m.settling_time_s is None


def test_a_response_on_the_edge_from_the_start_settles_at_zero():
    m = step_metrics(T, [0.75, 1.25, 0.75, 1.25, 1.0], final_value=1.0, initial_value=0.0, band=0.25)
    assert m.settling_time_s == 0.0


def test_settling_of_a_negative_step_on_its_edge():
    # step -2 (from 1 to -1), band 0.25: half width 0.5, band [-1.5, -0.5]; last outside at t = 1
    # (-2.0), the edge -1.5 is crossed halfway to (2, -1.0): t = 1.5; the record ends on -0.5
    m = step_metrics(T, [1.0, -2.0, -1.0, -0.5, -0.5], final_value=-1.0, initial_value=1.0, band=0.25)
    assert m.settling_time_s == 1.5


def _grid(jitter):
    t = np.arange(1000) * 1e-3
    t[500] += jitter * 1e-3  # moves two steps by +-jitter * dt, the mean step stays 1 ms
    return t


def test_a_nearly_uniform_grid_is_accepted_within_1e6_of_the_step():
    u = np.sign(np.sin(2 * np.pi * 200.0 * np.arange(1000) * 1e-3 + 0.3))
    exact = effort_metrics(np.arange(1000) * 1e-3, u)
    near = effort_metrics(_grid(0.9e-6), u)
    assert near.chattering_index == exact.chattering_index
    assert near.control_total_variation_v == float(np.sum(np.abs(np.diff(u))))


@pytest.mark.parametrize("jitter", [1.2e-6, 1e-3, -1.2e-6])
def test_a_grid_off_by_more_than_1e6_is_refused(jitter):
    with pytest.raises(ValueError, match="^t must be uniformly sampled for the chattering index$"):
        effort_metrics(_grid(jitter), np.zeros(1000))


def test_a_coarse_uniform_grid_uses_its_mean_step():
    t = np.arange(10) * 0.5  # dt 0.5 s: f_N = 1 Hz, cutoff 50 Hz -> 0.5 Hz
    u = np.array([0.0, 1.0] * 5)  # period-2 chattering: all its power at f_N = 1 Hz > 0.5 Hz
    m = effort_metrics(t, u)
    assert m.chattering_index == pytest.approx(1.0, abs=1e-12)
    assert m.control_total_variation_v == 9.0


@pytest.mark.parametrize("dt, cutoff, expected", [
    (1e-3, 50.0, 50.0), (0.01, 50.0, 25.0), (0.01, 49.999, 49.999), (1e-3, 500.0, 250.0), (1e-3, 499.0, 499.0),
])
def test_chattering_cutoff_at_and_around_nyquist(dt, cutoff, expected):
    assert chattering_cutoff_hz(dt, cutoff) == expected


# --------------------------------------------------------------------------- exact messages of the checks
def _msg(fn, *args, **kw):
    with pytest.raises(ValueError) as exc:
        fn(*args, **kw)
    return str(exc.value)


def test_step_checks_are_one_exact_message_each():
    t, y = np.array([1.0, 2.0, 3.0]), np.array([0.0, 1.0, 1.0])
    assert _msg(step_metrics, t, y[:2], final_value=1.0) == "t and y must have the same length, got 3 and 2"
    assert _msg(step_metrics, t, y, final_value=1.0, band=1.0) == "band must lie in (0, 1), got 1.0"
    assert _msg(step_metrics, t, y, final_value=1.0, steady_window=1.5) == "steady_window must lie in (0, 1], got 1.5"
    assert _msg(step_metrics, t, y, final_value=1.0, t0=0.5) == "t0 must be >= t[0] = 1.0, got 0.5"
    assert _msg(step_metrics, t, y, final_value=1.0, t0=2.5) == "t0 must leave at least two samples with t >= t0"
    assert _msg(step_metrics, t, y, final_value=0.0, initial_value=0.0, t0=1.0) == (
        "final_value - initial_value (the step size) must be nonzero")
    assert _msg(step_metrics, t, y, final_value=np.inf, t0=1.0) == "final_value must be finite, got inf"


def test_sine_checks_are_one_exact_message_each():
    t = np.linspace(0.0, 1.3, 27)  # dt 0.05 s
    y = np.sin(2 * np.pi * t)
    kw = {"amplitude": 1.0, "omega": 2 * np.pi}
    assert _msg(sine_metrics, t, y[:-1], **kw) == "t and y must have the same length, got 27 and 26"
    assert _msg(sine_metrics, t[:2], y[:2], **kw) == "t must have at least 3 samples, got 2"
    assert _msg(sine_metrics, t, y, amplitude=0.0, omega=1.0) == "amplitude must be > 0, got 0.0"
    assert _msg(sine_metrics, t, y, amplitude=1.0, omega=-2.0) == "omega must be > 0, got -2.0"
    assert _msg(sine_metrics, t, y, **kw, t_start=-1.0) == "t_start must be >= t[0] = 0.0, got -1.0"
    assert _msg(sine_metrics, t, y, **kw) == (
        "t must cover at least one whole period (2 pi / omega = 1 s) after t_start = 1 s; it ends at 1.3 s")
    assert _msg(sine_metrics, t, y, amplitude=1.0, omega=np.pi / 0.05, t_start=0.0) == (
        "t is too coarsely sampled to fit a sine at omega (rank-deficient fit); use more samples per period")


def test_a_step_with_exactly_two_samples_after_t0():
    # t0 = 1: the samples at 1 and 2 remain; y(1) = 0 (interpolated initial), y(2) = 1 = final
    m = step_metrics([0.0, 1.0, 2.0], [0.0, 0.0, 1.0], final_value=1.0, t0=1.0)
    assert m.rise_time_s == pytest.approx(0.8, rel=1e-15)  # crossings of 0.1 and 0.9 at 1.1 and 1.9
    assert m.peak_time_s == 1.0 and m.overshoot_pct == 0.0


def test_a_first_crossing_at_the_second_sample_is_interpolated():
    m = step_metrics(T, [0.0, 1.0, 1.0, 1.0, 1.0], final_value=1.0, initial_value=0.0)
    assert m.rise_time_s == pytest.approx(0.8, rel=1e-15)  # 0.9 - 0.1, on the first segment
    assert m.settling_time_s == pytest.approx(0.95, rel=1e-15)  # the band's lower edge 0.95 on that segment


def test_a_record_of_exactly_one_period_is_fitted_over_it():
    """(t_end - t_start) / T = 1 exactly: one whole period, not zero (the slack of 1e-9 periods)."""
    t = np.linspace(0.0, 1.0, 21)  # T = 1 s, 20 samples in [0, 1): a uniform grid over one period
    y = 0.5 * np.sin(2 * np.pi * t - 0.3) + 0.1
    m = sine_metrics(t, y, amplitude=1.0, omega=2 * np.pi, t_start=0.0)
    assert m.amplitude_attenuation_pct == pytest.approx(-50.0, abs=1e-9)
    assert m.phase_lag_deg == pytest.approx(np.degrees(0.3), abs=1e-9)
    assert m.amplitude_m == pytest.approx(0.5, abs=1e-12) and m.offset_m == pytest.approx(0.1, abs=1e-12)


def test_sine_metrics_are_frozen():
    import dataclasses

    m = sine_metrics(np.linspace(0.0, 1.0, 21), np.sin(2 * np.pi * np.linspace(0.0, 1.0, 21)),
                     amplitude=1.0, omega=2 * np.pi, t_start=0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.phase_lag_deg = 0.0


def test_sine_input_checks_name_y_phase_and_t_start_and_take_three_samples():
    t = np.linspace(0.0, 1.3, 27)
    y = np.sin(2 * np.pi * t)
    kw = {"amplitude": 1.0, "omega": 2 * np.pi}
    assert _msg(sine_metrics, t, np.where(t > 1.0, np.nan, y), **kw) == "y must be finite (no NaN or inf)"
    assert _msg(sine_metrics, t, y, **kw, phase=np.inf) == "phase must be finite, got inf"
    assert _msg(sine_metrics, t, y, **kw, t_start=np.nan) == "t_start must be finite, got nan"
    # three samples pass the input checks; over [0, 0.5) two remain, too few for three coefficients
    assert _msg(sine_metrics, [0.0, 0.3, 0.6], [0.0, 1.0, 0.0], amplitude=1.0, omega=4 * np.pi, t_start=0.0) == (
        "t is too coarsely sampled to fit a sine at omega (rank-deficient fit); use more samples per period")


def test_sine_fit_start_of_a_record_not_starting_at_zero():
    w = 0.4 * np.pi  # T = 5 s
    assert sine_fit_start(5.0, 15.0, w) == 10.0  # two periods: the last one
    assert sine_fit_start(5.0, 10.0, w) == 5.0  # one period: all of it
    assert sine_fit_start(5.0, 9.0, w) is None


def test_whole_periods_are_counted_with_a_slack_of_1e_9_periods():
    w = 0.4 * np.pi
    period = 2.0 * np.pi / w
    short = 2.0 * period * (1.0 - 0.75e-9)  # 2 - 1.5e-9 periods: short by more than the slack
    assert sine_fit_start(0.0, short, w) == 0.0  # one whole period, not two
    assert sine_fit_start(0.0, 2.0 * period * (1.0 - 0.25e-9), w) == pytest.approx(period)  # within it: two
    t = np.linspace(0.0, period * (1.0 - 1.5e-9), 41)
    with pytest.raises(ValueError, match="at least one whole period"):
        sine_metrics(t, np.sin(w * t), amplitude=1.0, omega=w, t_start=0.0)


def test_the_fit_window_is_start_minus_slack_to_stop_minus_slack_half_open():
    """Samples at the window's edges, each given an outlier value: the fit must use exactly
    those in [start - 1e-9 T, stop - 1e-9 T) (numpy's own least squares on them here)."""
    w = 4.0 * np.pi
    period = 2.0 * np.pi / w  # 0.5 s
    start, slack = 1.0, 1e-9 * period
    stop = start + 2 * period
    edges = {start - 1.5 * slack: 3.0, start - slack: -2.0, start: 4.0, stop - slack: 5.0}
    t = np.sort(np.concatenate([np.arange(0.0, 1.0, 0.05), start + 0.01 * np.arange(1, 100),
                                list(edges), [2.1, 2.2]]))
    y = 0.3 * np.sin(w * t + 0.2) + 0.05
    for te, ye in edges.items():
        y[t == te] = ye
    used = (t >= start - slack) & (t < stop - slack)
    assert used[t == start - slack].all() and used[t == start].all()
    assert not used[t == start - 1.5 * slack].any() and not used[t == stop - slack].any()
    design = np.column_stack([np.sin(w * t[used]), np.cos(w * t[used]), np.ones(used.sum())])
    (a, b, c), *_ = np.linalg.lstsq(design, y[used], rcond=None)
    m = sine_metrics(t, y, amplitude=0.3, omega=w, t_start=start)
    assert m.amplitude_m == pytest.approx(np.hypot(a, b), rel=1e-12)
    assert m.offset_m == pytest.approx(c, rel=1e-12)
    assert m.phase_lag_deg == pytest.approx(-np.degrees(np.arctan2(b, a)), rel=1e-12)


def test_all_power_above_the_cutoff_is_an_index_of_exactly_one_despite_rounding():
    """The periodogram's partial sum can exceed its total by an ulp (summation order): the index
    is a share, so it stays <= 1. The signals are made in the frequency domain with nothing at or
    below 200 Hz (dt 1 ms, cutoff 50 Hz); scipy's own ratio is checked to exceed 1 first."""
    from scipy.signal import periodogram

    rng = np.random.default_rng(0)
    found = 0
    for _ in range(200):
        n = int(rng.integers(8, 400))
        spec = np.zeros(n // 2 + 1, complex)
        lo = int((n // 2 + 1) * 0.2) + 1
        spec[lo:] = rng.normal(size=spec.size - lo) + 1j * rng.normal(size=spec.size - lo)
        u = np.fft.irfft(spec, n) * rng.uniform(1e-3, 1e3)
        f, pxx = periodogram(u, fs=1000.0, detrend="constant")
        if np.sum(pxx[f > 50.0]) / np.sum(pxx) > 1.0:
            found += 1
            assert effort_metrics(np.arange(n) * 1e-3, u).chattering_index == 1.0
    assert found >= 5


def test_tracking_and_effort_checks_are_one_exact_message_each():
    from ehservo.analysis.metrics import (chattering_cutoff_hz, iae, ise, itae, total_variation, tracking_index,
                                          tracking_metrics)

    t = np.linspace(0.0, 1.0, 11)
    assert _msg(tracking_index, "ise", t, t, t[None]) == "kind: must be 'iae' or 'itae' (got 'ise')"
    assert _msg(tracking_index, "iae", t, t, t) == (
        "r, y: must have shapes (N,) and (B, N) with N = len(t) = 11 (got (11,) and (11,))")
    for fn in (iae, ise, itae):
        assert _msg(fn, t, np.zeros((3, 10))) == "e must have shape (..., N) with N = len(t) = 11, got shape (3, 10)"
    assert _msg(tracking_metrics, t, t, t_from=np.nan) == "t_from must be finite, got nan"
    assert _msg(tracking_metrics, t, t, t_from=1.5) == "t_from must leave at least two samples with t >= t_from"
    assert _msg(total_variation, 3.0) == "u must have shape (..., N) with N >= 1, got shape ()"
    assert _msg(chattering_cutoff_hz, 0.0) == "dt must be > 0, got 0.0"
    assert _msg(effort_metrics, t[::-1], t) == "t must be strictly increasing"


def test_tracking_metrics_of_exactly_two_samples_after_t_from():
    from ehservo.analysis.metrics import tracking_metrics

    m = tracking_metrics([0.0, 1.0, 2.0], [5.0, 1.0, 1.0], t_from=1.0)  # e = 1 on [1, 2]
    assert (m.iae, m.ise, m.rmse_m, m.max_abs_error_m) == (1.0, 1.0, 1.0, 1.0)
    assert m.itae == 0.5  # the weight t - 1 runs from 0 to 1: its trapezoid is 1/2


def test_more_checks_are_one_exact_message_each():
    from ehservo.analysis.metrics import (chattering_cutoff_hz, chattering_index, max_abs, rmse, total_variation,
                                          tracking_index, tracking_metrics)

    t = np.linspace(0.0, 1.0, 11)
    assert _msg(tracking_index, "iae", t[::-1], t, t[None]) == "t must be strictly increasing"
    assert _msg(rmse, 2.0) == "e must have shape (..., N) with N >= 1, got shape ()"
    assert _msg(max_abs, 2.0) == "e must have shape (..., N) with N >= 1, got shape ()"
    assert _msg(tracking_metrics, t[::-1], t) == "t must be strictly increasing"
    assert _msg(tracking_metrics, t, t[:-1]) == "t and e must have the same length, got 11 and 10"
    assert _msg(total_variation, 2.0) == "u must have shape (..., N) with N >= 1, got shape ()"
    assert _msg(chattering_cutoff_hz, 1e-3, -1.0) == "cutoff_hz must be > 0, got -1.0"
    assert _msg(chattering_index, [1.0], 1e-3) == "u must have shape (..., N) with N >= 2, got shape (1,)"
    assert chattering_index([1.0, -1.0], 1e-3) == 1.0  # two samples: all the power at Nyquist
    assert _msg(chattering_index, [1.0, 2.0], -1e-3) == "dt must be > 0, got -0.001"
    assert _msg(effort_metrics, t, t[:-1]) == "t and u must have the same length, got 11 and 10"
    assert _msg(effort_metrics, t[:-1], t) == "t and u must have the same length, got 10 and 11"
    assert _msg(effort_metrics, t, np.where(t > 0.5, np.inf, t)) == "u must be finite (no NaN or inf)"
    assert _msg(effort_metrics, np.where(t > 0.5, np.nan, t), t) == "t must be finite (no NaN or inf)"


def test_tracking_and_effort_results_are_frozen():
    import dataclasses

    from ehservo.analysis.metrics import tracking_metrics

    t = np.linspace(0.0, 1.0, 11)
    for m in (tracking_metrics(t, t), effort_metrics(t, t)):
        with pytest.raises(dataclasses.FrozenInstanceError):
            m.iae = 0.0


def test_the_subnormal_flush_of_the_total_variation_is_below_the_smallest_normal():
    from ehservo.analysis.metrics import total_variation

    tiny = np.finfo(np.float64).tiny  # 2**-1022: a normal number, kept
    assert total_variation([0.0, tiny]) == tiny and total_variation([0.0, tiny / 2]) == 0.0


def test_a_signal_whose_power_underflows_has_an_index_of_zero():
    from ehservo.analysis.metrics import chattering_index

    u = [0.0, 5e-324, 0.0, 5e-324]  # not constant, but its squared spectrum is 0
    assert chattering_index(u, 1e-3) == 0.0


def test_itae_from_a_zero_first_error_and_a_3d_batch_of_more_rows_than_a_block():
    from scipy.integrate import trapezoid

    from ehservo.analysis.metrics import iae, itae, tracking_index

    t = np.linspace(2.0, 3.0, 51)
    rng = np.random.default_rng(3)
    r = np.sin(t)
    y = r + rng.normal(size=(6, t.size))
    y[:, 0] = r[0]  # the first error is 0 (the weight is 0 there too)
    assert np.allclose(tracking_index("itae", t, r, y), trapezoid((t - 2.0) * np.abs(r - y), t, axis=-1),
                       rtol=1e-13, atol=0)
    e = rng.normal(size=(6, 2, t.size))
    assert np.allclose(iae(t, e), trapezoid(np.abs(e), t, axis=-1), rtol=1e-13, atol=0)
    assert itae(t, e).shape == (6, 2)


def test_effort_of_a_grid_not_starting_at_zero():
    u = np.sign(np.sin(2 * np.pi * 200.0 * np.arange(1000) * 1e-3 + 0.3))
    at_zero = effort_metrics(np.arange(1000) * 1e-3, u)
    later = effort_metrics(5.0 + np.arange(1000) * 1e-3, u)
    assert later.chattering_index == pytest.approx(at_zero.chattering_index, abs=1e-12)


def test_a_time_vector_that_is_not_1d_or_not_increasing_is_named_t_in_the_message():
    """analysis/_inputs: the batch metrics name their time argument ``t`` and say the rule broken
    (mutation survivors of ``_vector``'s message and ``_batch_time``'s name)."""
    from ehservo.analysis.metrics import iae

    with pytest.raises(ValueError, match=r"^t must be strictly increasing$"):
        iae([0.0, 0.1, 0.1], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"^t must be 1-D, got shape \(2, 2\)$"):
        iae([[0.0, 0.1], [0.2, 0.3]], [1.0, 2.0])
