"""Excitation signals by hand (issue 25, mutation testing): ``identify/excite.py``.

The chirp against the closed form of a logarithmic sweep, the multisine against its sum
of sines with Schroeder phases, the PRBS against a maximum-length sequence held per bit
and filtered by the fourth-order lag in pole-zero form, the raised-cosine fade at its
points, the CSV's header, and every refusal's whole message. Small records (<= 2001
samples).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from ehservo.identify.excite import KINDS, _fade, design


def _finish(x, t, duration, amplitude):
    """The documented finish: fade, start at 0, end at 0, scaled to the peak."""
    x = x * _fade_by_hand(t, duration)
    x = x - x[0]
    x[-1] = 0.0
    return amplitude * x / np.max(np.abs(x))


def _fade_by_hand(t, duration):
    width = 0.05 * duration
    w = np.ones_like(t)
    for i, ti in enumerate(t):
        if ti < width:
            w[i] = 0.5 - 0.5 * math.cos(math.pi * ti / width)
        elif ti > duration - width:
            w[i] = 0.5 - 0.5 * math.cos(math.pi * (duration - ti) / width)
    return w


def _message(**kwargs):
    with pytest.raises(ValueError) as info:
        design(**kwargs)
    return str(info.value)


def test_the_fade_is_a_raised_cosine_over_five_percent_at_each_end():
    t = np.array([0.0, 0.025, 0.05, 0.075, 0.5, 0.925, 0.95, 0.975, 1.0])  # width 0.05 of duration 1
    np.testing.assert_allclose(_fade(t, 1.0), [0.0, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.0], atol=1e-12)
    t = np.linspace(0.0, 2.0, 41)
    np.testing.assert_allclose(_fade(t, 2.0), _fade_by_hand(t, 2.0), atol=1e-15)


def test_chirp_is_the_logarithmic_sweep_closed_form():
    duration, f0, f1, amp = 2.0, 0.5, 8.0, 0.01
    sig = design("chirp", amplitude=amp, band=(f0, f1), duration=duration, ts=1e-3)
    t = np.arange(2001) * 1e-3
    assert sig.t.size == 2001 and sig.t[-1] == pytest.approx(2.0, abs=1e-12)
    np.testing.assert_allclose(sig.t, t, rtol=0, atol=1e-15)
    # phase of a logarithmic sweep: 2 pi f0 T / ln(f1/f0) ((f1/f0)^(t/T) - 1); scipy's phi = -90 deg: sine
    phase = 2 * math.pi * f0 * duration / math.log(f1 / f0) * ((f1 / f0) ** (t / duration) - 1.0)
    np.testing.assert_allclose(sig.values, _finish(np.sin(phase), t, duration, amp), rtol=0, atol=1e-12 * amp)
    assert sig.values[0] == 0.0 and sig.values[-1] == 0.0 and np.max(np.abs(sig.values)) == pytest.approx(amp)
    assert (sig.kind, sig.amplitude, sig.band, sig.column) == ("chirp", 0.01, (0.5, 8.0), "r")
    assert type(sig.amplitude) is float and all(type(f) is float for f in sig.band)


def test_multisine_is_the_schroeder_phased_sum():
    duration, f0, f1, n = 2.0, 1.0, 9.0, 4
    sig = design("multisine", amplitude=2.0, band=(f0, f1), duration=duration, ts=1e-3, n_sines=n, column="u")
    t = np.arange(2001) * 1e-3
    x = np.zeros_like(t)
    for k in range(1, n + 1):
        f = f0 * (f1 / f0) ** ((k - 1) / (n - 1))  # log-spaced: 1, 2.08, 4.33, 9 Hz
        x += np.sin(2 * math.pi * f * t - math.pi * k * (k - 1) / n)  # Schroeder (1970)
    np.testing.assert_allclose(sig.values, _finish(x, t, duration, 2.0), rtol=0, atol=1e-11)
    assert sig.column == "u" and sig.kind == "multisine"


def _prbs_by_hand(state, f_high, duration, ts, amp):
    t = np.arange(round(duration / ts) + 1) * ts
    bit = 0.5 / f_high
    n_bits = int(math.ceil(duration / bit)) + 1
    seq = signal.max_len_seq(len(state), state=state, length=n_bits)[0] * 2.0 - 1.0
    held = seq[np.minimum(np.floor(t / bit).astype(int), n_bits - 1)]
    tau = 1.0 / (2 * math.pi * f_high)
    lag = signal.ZerosPolesGain([], [-1.0 / tau] * 4, 1.0 / tau**4)  # 1 / (tau s + 1)^4
    return _finish(signal.lsim(lag, held, t)[1], t, duration, amp)


def test_prbs_is_a_held_max_length_sequence_through_a_fourth_order_lag():
    # f_high = 4 Hz over 2 s: bit 0.125 s, 17 bits, a register of 5 bits (2^5 - 1 = 31 >= 17)
    state = np.random.default_rng(3).integers(0, 2, 5)
    assert state.any()
    sig = design("prbs", amplitude=0.005, band=(0.5, 4.0), duration=2.0, ts=1e-3, rng=3)
    np.testing.assert_allclose(sig.values, _prbs_by_hand(state, 4.0, 2.0, 1e-3, 0.005), rtol=0, atol=1e-9 * 0.005)
    again = design("prbs", amplitude=0.005, band=(0.5, 4.0), duration=2.0, ts=1e-3, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(again.values, sig.values)
    # a short record still gets a register of at least 3 bits: 1 s at 2 Hz is 5 bits
    state = np.random.default_rng(1).integers(0, 2, 3)
    sig = design("prbs", amplitude=1.0, band=(0.5, 2.0), duration=1.0, ts=1e-3, rng=1)
    np.testing.assert_allclose(sig.values, _prbs_by_hand(state, 2.0, 1.0, 1e-3, 1.0), rtol=0, atol=1e-9)
    # 8 Hz over 0.875 s: 14 bits of 1/16 s, plus one: 15 bits, exactly what a register of 4 bits holds
    state = np.random.default_rng(0).integers(0, 2, 4)
    sig = design("prbs", amplitude=1.0, band=(1.0, 8.0), duration=0.875, ts=1e-3, rng=0)
    np.testing.assert_allclose(sig.values, _prbs_by_hand(state, 8.0, 0.875, 1e-3, 1.0), rtol=0, atol=1e-9)


def test_an_all_zero_prbs_start_state_is_replaced():
    seed = next(s for s in range(200) if not np.random.default_rng(s).integers(0, 2, 3).any())
    sig = design("prbs", amplitude=1.0, band=(0.5, 2.0), duration=1.0, ts=1e-3, rng=seed)
    np.testing.assert_allclose(sig.values, _prbs_by_hand(np.array([1, 0, 0]), 2.0, 1.0, 1e-3, 1.0), rtol=0,
                               atol=1e-9)


def test_csv_header_comment_and_values(tmp_path):
    sig = design("chirp", amplitude=0.01, band=(50.0, 100.0), duration=0.02, ts=1e-3, limit=0.01)
    path = tmp_path / "r.csv"
    sig.to_csv(path)
    lines = path.read_text().splitlines()
    assert lines[0] == "t [s],r [m]" and len(lines) == 22 and lines[1] == "0,0"
    assert lines[2].split(",")[0] == "0.001" and float(lines[5].split(",")[1]) == pytest.approx(sig.values[4],
                                                                                                 rel=1e-11)
    u = design("chirp", amplitude=1.0, band=(50.0, 100.0), duration=0.02, ts=1e-3, column="u")
    u.to_csv(path, comment="# written by ehservo")
    lines = path.read_text().splitlines()
    assert lines[:2] == ["# written by ehservo", "t [s],u [V]"] and len(lines) == 23


def test_refusals_are_one_exact_message():
    ok = dict(kind="chirp", amplitude=0.01, band=(1.0, 10.0), duration=2.0, ts=1e-3)
    assert KINDS == ("chirp", "multisine", "prbs")
    assert _message(**{**ok, "kind": "sweep"}) == "kind: must be one of chirp, multisine, prbs (got 'sweep')"
    assert _message(**{**ok, "amplitude": 0.0}) == "amp: must be > 0 (got 0.0)"
    assert _message(**{**ok, "amplitude": -1.0}) == "amp: must be > 0 (got -1.0)"
    assert _message(**{**ok, "amplitude": math.inf}) == "amp: must be > 0 (got inf)"
    assert (_message(**{**ok, "limit": 0.005})
            == "amp: 0.01 exceeds the half stroke 0.005; the experiment must stay inside it")
    assert (_message(**{**ok, "limit": 0.005, "column": "u"})
            == "amp: 0.01 exceeds the amplifier limit u0 0.005; the experiment must stay inside it")
    assert design(**{**ok, "limit": 0.01}).amplitude == 0.01  # at the limit: allowed
    nyquist = "band: need 0 < low < high < the Nyquist frequency 500 Hz"
    assert _message(**{**ok, "band": (0.0, 10.0)}) == f"{nyquist} (got 0..10 Hz)"
    assert _message(**{**ok, "band": (10.0, 10.0)}) == f"{nyquist} (got 10..10 Hz)"
    assert _message(**{**ok, "band": (1.0, 500.0)}) == f"{nyquist} (got 1..500 Hz)"
    assert design(**{**ok, "band": (1.0, 499.0)}).band == (1.0, 499.0)
    whole = "duration: must be a whole number (>= 10) of periods ts = 0.001 s"
    assert _message(**{**ok, "duration": 0.009, "band": (100.0, 200.0)}) == whole
    assert _message(**{**ok, "duration": 2.0005}) == whole
    # the tolerance is relative, 1e-9 of the duration (2e-9 s here)
    assert design(**{**ok, "duration": 2.0 + 1e-9}).t.size == 2001
    assert _message(**{**ok, "duration": 2.0 + 3e-9}) == whole
    assert design(**{**ok, "duration": 0.01, "band": (100.0, 200.0)}).t.size == 11
    assert (_message(**{**ok, "band": (0.1, 0.4), "duration": 2.0}) ==
            "band: 0.1..0.4 Hz lies below the resolution 1/duration = 0.5 Hz of a 2 s record (one period of "
            "0.4 Hz takes 2.5 s); raise the band or lengthen the duration")
    assert design(**{**ok, "band": (0.1, 0.5), "duration": 2.0}).band == (0.1, 0.5)  # one period exactly
    # a multisine's lines are 1/duration apart: 1..2 Hz over 2 s holds 3 (1, 1.5, 2 Hz)
    ms = dict(ok, kind="multisine", band=(1.0, 2.0))
    assert design(**ms, n_sines=3).values.size == 2001
    assert (_message(**ms, n_sines=4) ==
            "sines: 4 sines do not fit in 1..2 Hz over 2 s: at most 3 lines 1/duration = 0.5 Hz apart")
    # the count's round-off allowance is 1e-9 line: a band 1.5e-9 line short of 3 holds 3 lines, not 4
    short = dict(ms, band=(1.0, 2.5 - 0.75e-9))
    assert (2.5 - 0.75e-9 - 1.0) * 2.0 == pytest.approx(3.0 - 1.5e-9, abs=1e-15)
    assert (_message(**short, n_sines=4) ==
            "sines: 4 sines do not fit in 1..2.5 Hz over 2 s: at most 3 lines 1/duration = 0.5 Hz apart")


def test_the_defaults_of_design():
    """ts = 1 ms, five sines, PRBS seed 0 (the signature's documented defaults)."""
    base = dict(amplitude=0.01, band=(1.0, 10.0), duration=2.0)
    chirp = design("chirp", **base)
    assert chirp.t.size == 2001 and chirp.t[1] == pytest.approx(1e-3, rel=1e-12) and chirp.column == "r"
    np.testing.assert_array_equal(design("multisine", **base).values, design("multisine", **base, n_sines=5).values)
    np.testing.assert_array_equal(design("prbs", **base).values, design("prbs", **base, rng=0).values)
    assert not np.array_equal(design("prbs", **base).values, design("prbs", **base, rng=1).values)
    from dataclasses import FrozenInstanceError

    with pytest.raises(FrozenInstanceError):
        chirp.kind = "prbs"
