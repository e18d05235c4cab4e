"""Performance metrics of step, sine and tracking responses (docs/equations.md §7).

Every metric here is a small pure function of sampled signals. The scalar
entry points (:func:`step_metrics`, :func:`sine_metrics`,
:func:`tracking_metrics`, :func:`effort_metrics`) return frozen dataclasses
whose ``to_dict()`` gives exactly the snake_case keys written to
``metrics.json``; a value that is undefined (a response that never settles,
never reaches 90 %) is ``None`` there, never NaN, so the JSON stays valid.

The step-response metrics (§7.1) live in ``analysis/step.py``, the sine-response
metrics (§7.2) in ``analysis/sine.py``, the input checks in ``analysis/_inputs.py``;
this module re-exports them and holds the tracking (§7.3) and effort (§7.4) metrics.

The batch helpers (:func:`iae`, :func:`ise`, :func:`itae`, :func:`rmse`,
:func:`max_abs`, :func:`total_variation`, :func:`chattering_index`) accept
arrays of shape ``(..., N)`` (a batch of runs on a common time vector of
shape ``(N,)``) and reduce the last axis without Python loops; the tuner
evaluates whole swarms with them. They do not reject non-finite samples: a
diverged run propagates ``inf``/``nan`` into its cost so the caller can
penalise it.

Units are SI (docs/equations.md §1): seconds, metres, volts.

Conventions (docs/equations.md §7)
----------------------------
* Step times (peak time, settling time) are durations measured from the step
  instant ``t0``. The paper's Table 4 prints absolute times (``t0`` plus the
  duration) and mislabels two rows of its step table ("amplitude attenuation"
  holds the steady-state value in mm, "phase lag" the rise time); a comparison
  with it adds ``t0`` back.
* Crossing instants are linearly interpolated between samples; the peak is
  refined by a parabola through the extreme sample and its two neighbours.
* Sine metrics come from a least-squares fit of ``a sin + b cos + c`` over the
  largest whole number of periods after the transient.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0.0, 5.0, 5001)
>>> m = step_metrics(t, 1.0 - np.exp(-t / 0.5), final_value=1.0)
>>> print(f"{m.rise_time_s:.4f} {m.settling_time_s:.4f} {m.overshoot_pct:.1f}")
1.0986 1.4979 0.0
>>> sorted(m.to_dict())  # doctest: +NORMALIZE_WHITESPACE
['overshoot_pct', 'peak_time_s', 'rise_time_s', 'settling_time_s',
 'steady_state_error_m', 'steady_state_value_m']
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import trapezoid

from ehservo.analysis._inputs import (FloatOrArray, _batch, _batch_time, _finite_scalar, _opt, _positive_scalar,
                                      _same_length, _scalar_out, _time, _vector)
from ehservo.analysis.sine import SineMetrics, sine_fit_start, sine_metrics
from ehservo.analysis.step import StepMetrics, step_metrics

__all__ = [
    "StepMetrics",
    "SineMetrics",
    "TrackingMetrics",
    "EffortMetrics",
    "step_metrics",
    "sine_metrics",
    "sine_fit_start",
    "tracking_metrics",
    "effort_metrics",
    "one_sided_power",
    "by_rows",
    "tracking_index",
    "iae",
    "ise",
    "itae",
    "rmse",
    "max_abs",
    "total_variation",
    "chattering_index",
    "chattering_cutoff_hz",
    "DEFAULT_CHATTER_CUTOFF_HZ",
]

#: Default cutoff of the chattering index, Hz. The references of the study are
#: 0.1-0.2 Hz sines and steps whose closed-loop transients have a bandwidth of
#: a few Hz, so a tracking controller has essentially no business above 50 Hz;
#: discrete-time sliding-mode chattering of the 1 ms loop, on the other hand,
#: lives between roughly 100 Hz and the 500 Hz Nyquist frequency. 50 Hz sits
#: between the two. Every function takes ``cutoff_hz`` to change it.
DEFAULT_CHATTER_CUTOFF_HZ = 50.0


# --------------------------------------------------------------------------
# result objects


# --------------------------------------------------------------------------


@dataclass(frozen=True)
class TrackingMetrics:
    """Error integrals and norms (docs/equations.md §7.3).

    Attributes
    ----------
    iae : float
        Integral of ``|e|``, m s.
    ise : float
        Integral of ``e**2``, m^2 s.
    itae : float
        Integral of ``(t - t_start) |e|``, m s^2.
    rmse_m : float
        Root mean square of the error samples, m.
    max_abs_error_m : float
        Largest ``|e|``, m.
    """

    iae: float
    ise: float
    itae: float
    rmse_m: float
    max_abs_error_m: float

    def to_dict(self) -> dict[str, float | None]:
        """Return the JSON-ready mapping."""
        return {
            "iae": _opt(self.iae),
            "ise": _opt(self.ise),
            "itae": _opt(self.itae),
            "rmse_m": _opt(self.rmse_m),
            "max_abs_error_m": _opt(self.max_abs_error_m),
        }


@dataclass(frozen=True)
class EffortMetrics:
    """Control-effort metrics (docs/equations.md §7.4).

    Attributes
    ----------
    control_total_variation_v : float
        ``sum |u[k+1] - u[k]|``, V.
    chattering_index : float
        Share of the (mean-removed) control power above the cutoff, in [0, 1].
    """

    control_total_variation_v: float
    chattering_index: float

    def to_dict(self) -> dict[str, float | None]:
        """Return the JSON-ready mapping."""
        return {
            "control_total_variation_v": _opt(self.control_total_variation_v),
            "chattering_index": _opt(self.chattering_index),
        }


#: rows of a batch reduced at a time by the integral indices: the temporaries of a block
#: (|e|, the trapezoid's sums) stay in the cache and in malloc's heap, where those of a whole
#: batch of 30 ten-second runs (2.4 MB each) were faulted in afresh on every call
_ROWS = 4


def by_rows(fn, ee: NDArray) -> NDArray:
    """``fn(ee)`` for a row-wise reduction ``fn`` over the last axis, a block of rows at a time.

    The values are those of ``fn(ee)``: numpy reduces every row on its own, in the same order
    (tests/test_metrics.py checks it bit for bit). Also used by the tuning cost, which forms
    each block's tracking error inside ``fn``.
    """
    if ee.ndim < 2 or ee.shape[0] <= _ROWS:
        return fn(ee)
    out = np.empty(ee.shape[:-1])
    for i in range(0, ee.shape[0], _ROWS):
        out[i:i + _ROWS] = fn(ee[i:i + _ROWS])
    return out


@njit(cache=True)
def _trapezoid_terms(weighted, d, w, r, y, out):
    """The trapezoid's terms ``d * (v[1:] + v[:-1]) / 2.0`` of ``v = |r - y|`` (or ``w |r - y|``)
    for the rows of ``y``, into ``out``: the same operations as :func:`iae` and :func:`itae`
    apply to each element, in one pass and without temporaries."""
    m, n1 = out.shape
    for j in range(m):
        row = y[j]
        v0 = abs(r[0] - row[0])
        if weighted:
            v0 = w[0] * v0
        for i in range(n1):
            v1 = abs(r[i + 1] - row[i + 1])
            if weighted:
                v1 = w[i + 1] * v1
            out[j, i] = d[i] * (v1 + v0) / 2.0
            v0 = v1


def tracking_index(kind: str, t: ArrayLike, r: ArrayLike, y: ArrayLike) -> NDArray:
    """``iae(t, r - y)`` or ``itae(t, r - y)`` of every row of ``y``, bit for bit, faster.

    The tuning cost's hot spot (a GWO run evaluates it thousands of times on
    30-row batches): the trapezoid's elementwise terms are formed by one
    compiled pass per block of rows (no ``r - y``, ``|.|`` and sum temporaries),
    and each row is summed by numpy's own reduction, as ``scipy.integrate.trapezoid``
    sums them, so the values are those of :func:`iae` / :func:`itae`
    (``tests/test_metrics.py`` checks it bit for bit).

    Parameters
    ----------
    kind : {"iae", "itae"}
    t : array_like, shape (N,)
        Common sample times, strictly increasing.
    r : array_like, shape (N,)
        Reference.
    y : array_like, shape (B, N)
        Outputs, finite (failed runs replaced beforehand).

    Returns
    -------
    ndarray, shape (B,)
    """
    if kind not in ("iae", "itae"):
        raise ValueError(f"kind: must be 'iae' or 'itae' (got {kind!r})")
    tt = _time("t", t)
    rr = np.ascontiguousarray(r, dtype=np.float64)
    yy = np.ascontiguousarray(y, dtype=np.float64)
    if yy.ndim != 2 or yy.shape[1] != tt.size or rr.shape != tt.shape:
        raise ValueError(f"r, y: must have shapes (N,) and (B, N) with N = len(t) = {tt.size} "
                         f"(got {rr.shape} and {yy.shape})")
    d = np.diff(tt)
    w = tt - tt[0]
    terms = np.empty((min(_ROWS, yy.shape[0]), tt.size - 1))  # one buffer for every block

    def block(rows: NDArray) -> NDArray:
        out = terms[:rows.shape[0]]
        _trapezoid_terms(kind == "itae", d, w, rr, rows, out)
        return out.sum(axis=-1)

    return np.asarray(by_rows(block, yy), dtype=float)


# --------------------------------------------------------------------------
# tracking error


# --------------------------------------------------------------------------


def iae(t: ArrayLike, e: ArrayLike) -> FloatOrArray:
    """Integral of the absolute error, ``int |e| dt`` (trapezoid), m s.

    Parameters
    ----------
    t : array_like, shape (N,)
        Common sample times, strictly increasing.
    e : array_like, shape (..., N)
        Error of one run or a batch of runs; the last axis is reduced.

    Returns
    -------
    float or ndarray of shape (...)

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> print(np.round(iae(t, np.stack([np.ones(11), -2 * np.ones(11)])), 6))
    [1. 2.]
    """
    tt, ee = _batch_time(t, e, "e")
    with np.errstate(invalid="ignore", over="ignore"):
        return _scalar_out(by_rows(lambda b: trapezoid(np.abs(b), tt, axis=-1), ee))


def ise(t: ArrayLike, e: ArrayLike) -> FloatOrArray:
    """Integral of the squared error, ``int e**2 dt`` (trapezoid), m^2 s.

    Shapes as in :func:`iae`.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 2.0, 21)
    >>> print(round(ise(t, 3 * np.ones(21)), 6))
    18.0
    """
    tt, ee = _batch_time(t, e, "e")
    with np.errstate(invalid="ignore", over="ignore"):
        return _scalar_out(by_rows(lambda b: trapezoid(np.square(b), tt, axis=-1), ee))


def itae(t: ArrayLike, e: ArrayLike) -> FloatOrArray:
    """Integral of time-weighted absolute error, ``int (t - t[0]) |e| dt``, m s^2.

    Trapezoid rule; the weight starts at the first sample. Shapes as in
    :func:`iae`.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(5.0, 7.0, 2001)   # weight runs from 0 to 2 s
    >>> print(round(itae(t, np.ones_like(t)), 6))
    2.0
    """
    tt, ee = _batch_time(t, e, "e")
    with np.errstate(invalid="ignore", over="ignore"):
        w = tt - tt[0]
        return _scalar_out(by_rows(lambda b: trapezoid(w * np.abs(b), tt, axis=-1), ee))


def rmse(e: ArrayLike) -> FloatOrArray:
    """Root mean square of the error samples over the last axis, m.

    Examples
    --------
    >>> print(round(rmse([3.0, -3.0, 3.0, -3.0]), 6))
    3.0
    """
    ee = _batch(e, "e")
    with np.errstate(invalid="ignore", over="ignore"):
        return _scalar_out(np.sqrt(np.mean(np.square(ee), axis=-1)))


def max_abs(e: ArrayLike) -> FloatOrArray:
    """Largest absolute error over the last axis, m.

    Examples
    --------
    >>> print(max_abs([[0.1, -0.4], [0.2, 0.3]]))
    [0.4 0.3]
    """
    ee = _batch(e, "e")
    return _scalar_out(np.max(np.abs(ee), axis=-1))


def tracking_metrics(
    t: ArrayLike, e: ArrayLike, *, t_from: float | None = None
) -> TrackingMetrics:
    """IAE, ISE, ITAE, RMS and maximum of a tracking error (docs/equations.md §7).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s; finite and strictly increasing.
    e : array_like, shape (N,)
        Error ``r - y`` (docs/equations.md §1), m.
    t_from : float, optional
        Use only samples with ``t >= t_from`` (e.g. to skip the start-up).
        The window is cut first, then every metric is computed on it, so the
        ITAE weight starts at the first retained sample.

    Returns
    -------
    TrackingMetrics

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 10.0, 10001)
    >>> m = tracking_metrics(t, np.exp(-t))
    >>> print(f"{m.iae:.4f} {m.ise:.4f} {m.itae:.4f} {m.max_abs_error_m:.1f}")
    1.0000 0.5000 0.9995 1.0
    """
    tt = _time("t", t)
    ee = _vector("e", e)
    _same_length("t", tt, "e", ee)
    if t_from is not None:
        t_from = _finite_scalar("t_from", t_from)
        keep = tt >= t_from
        if np.count_nonzero(keep) < 2:
            raise ValueError("t_from must leave at least two samples with t >= t_from")
        tt, ee = tt[keep], ee[keep]
    return TrackingMetrics(
        iae=float(iae(tt, ee)),
        ise=float(ise(tt, ee)),
        itae=float(itae(tt, ee)),
        rmse_m=float(rmse(ee)),
        max_abs_error_m=float(max_abs(ee)),
    )


# --------------------------------------------------------------------------
# control effort


# --------------------------------------------------------------------------


def total_variation(u: ArrayLike) -> FloatOrArray:
    """Total variation ``sum_k |u[k+1] - u[k]|`` over the last axis, V.

    Parameters
    ----------
    u : array_like, shape (..., N)
        Control signal(s).

    Examples
    --------
    >>> print(round(total_variation([0.0, 1.0, -1.0, 2.0]), 6))
    6.0
    """
    uu = _batch(u, "u")
    with np.errstate(invalid="ignore", over="ignore"):
        tv = by_rows(lambda b: np.sum(np.abs(np.diff(b, axis=-1)), axis=-1), uu)
    # subnormal sums (a control decaying below 1e-308 V) are rounding residue: 0
    return _scalar_out(np.where(np.abs(tv) < np.finfo(np.float64).tiny, 0.0, tv))


def chattering_cutoff_hz(dt: float, cutoff_hz: float = DEFAULT_CHATTER_CUTOFF_HZ) -> float:
    """The split frequency the chattering index uses at sample period ``dt``, Hz.

    ``cutoff_hz`` itself when it lies below the Nyquist frequency
    ``f_N = 1 / (2 dt)``; otherwise ``f_N / 2``: the upper half of the band the
    loop can represent, where the period-2 oscillation of discrete-time
    chattering lives (``docs/metrics.md``).

    Examples
    --------
    >>> chattering_cutoff_hz(1e-3)     # 1 ms loop: the 50 Hz default
    50.0
    >>> chattering_cutoff_hz(10e-3)    # 10 ms loop: f_N = 50 Hz, so f_N / 2
    25.0
    """
    dt = _positive_scalar("dt", dt)
    cutoff_hz = _positive_scalar("cutoff_hz", cutoff_hz)
    nyquist = 0.5 / dt
    return cutoff_hz if cutoff_hz < nyquist else 0.5 * nyquist


def one_sided_power(u: NDArray[np.float64], dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Frequencies [Hz] and one-sided power of the rows of ``u``, mean removed, unscaled.

    The shape of ``scipy.signal.periodogram(u, fs=1/dt, detrend="constant")``
    (boxcar window, one-sided: every bin but DC and an even length's Nyquist
    bin doubled) without its density scale ``dt / N``, which a share of the
    power does not see: ``|rfft(u - mean)|^2`` with the doubling. Computed
    directly because the periodogram's general machinery (``welch`` ->
    ``csd`` -> ``ShortTimeFFT``) took 3 ms of a Monte Carlo run's 5 ms of
    metrics for a 10 000-sample record, the FFT itself 0.4 ms
    (docs/performance.md); tests/test_metrics.py checks the shares against
    scipy's periodogram.
    """
    n = u.shape[-1]
    x = u - np.mean(u, axis=-1, keepdims=True)
    spec = np.fft.rfft(x, axis=-1)
    pxx = spec.real ** 2 + spec.imag ** 2
    last = pxx.shape[-1] if n % 2 else pxx.shape[-1] - 1  # an even length's Nyquist bin is not doubled
    pxx[..., 1:last] *= 2.0
    return np.fft.rfftfreq(n, dt), pxx


def chattering_index(
    u: ArrayLike, dt: float, cutoff_hz: float = DEFAULT_CHATTER_CUTOFF_HZ
) -> FloatOrArray:
    """Share of the control power above ``cutoff_hz``, in [0, 1].

    The one-sided periodogram (that of ``scipy.signal.periodogram``, boxcar
    window, mean removed; :func:`one_sided_power`) of ``u`` is split at
    ``cutoff_hz``; the index is the power at frequencies strictly above it
    divided by the total. A constant signal has no power and gets 0.

    Why 50 Hz by default: the references of the study (0.1-0.2 Hz sines,
    steps) and the closed-loop transients live below a few Hz, while the
    chattering of a discrete-time sliding-mode law in the 1 ms loop lives
    from about 100 Hz up to the 500 Hz Nyquist frequency. 50 Hz separates
    them with margin; pass another ``cutoff_hz`` for other loops.

    A cutoff at or above the Nyquist frequency ``1 / (2 dt)`` (50 Hz for
    ``dt >= 10 ms``) is replaced by half the Nyquist frequency,
    :func:`chattering_cutoff_hz`, so the index is defined for every period.

    Parameters
    ----------
    u : array_like, shape (..., N)
        Uniformly sampled control signal(s), V.
    dt : float
        Sample period, s (> 0).
    cutoff_hz : float, default 50.0
        Split frequency, Hz, > 0 (see :func:`chattering_cutoff_hz`).

    Returns
    -------
    float or ndarray of shape (...)

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(1000) * 1e-3
    >>> slow, fast = np.sin(2 * np.pi * 1.0 * t), 0.5 * np.sin(2 * np.pi * 200.0 * t)
    >>> print(np.round(chattering_index(np.stack([slow, fast, slow + fast]), 1e-3), 3))
    [0.  1.  0.2]
    """
    uu = _batch(u, "u", min_len=2)
    dt = _positive_scalar("dt", dt)
    cutoff_hz = chattering_cutoff_hz(dt, cutoff_hz)
    with np.errstate(invalid="ignore", over="ignore"):
        f, pxx = one_sided_power(uu, dt)
        above = f > cutoff_hz
        high = np.sum(pxx[..., above], axis=-1)
        # the total as high + low: with nothing below the cutoff but rounding residue (the
        # DC bin of the removed mean) the share is then exactly 1, whatever the summation order
        total = high + np.sum(pxx[..., ~above], axis=-1)
        # An exactly constant row has no power, but removing its mean can
        # leave rounding residue of arbitrary spectrum: force 0 there.
        constant = np.ptp(uu, axis=-1) == 0
        live = (total > 0) & ~constant
        share = np.divide(high, total, out=np.zeros_like(total), where=live)
    return _scalar_out(np.clip(share, 0.0, 1.0))


def effort_metrics(
    t: ArrayLike, u: ArrayLike, *, cutoff_hz: float = DEFAULT_CHATTER_CUTOFF_HZ
) -> EffortMetrics:
    """Total variation and chattering index of a control signal (docs/equations.md §7).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s; strictly increasing and uniformly spaced (relative
        spread of the steps below 1e-6), as the periodogram requires.
    u : array_like, shape (N,)
        Controller output, V.
    cutoff_hz : float, default 50.0
        Split frequency of :func:`chattering_index`, Hz.

    Returns
    -------
    EffortMetrics

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(2000) * 1e-3
    >>> u = np.sign(np.sin(2 * np.pi * 200.0 * t + 0.3))
    >>> m = effort_metrics(t, u)
    >>> print(f"{m.chattering_index:.3f}")
    1.000
    """
    tt = _time("t", t)
    uu = _vector("u", u)
    _same_length("t", tt, "u", uu)
    steps = np.diff(tt)
    dt = float((tt[-1] - tt[0]) / (tt.size - 1))
    if np.max(np.abs(steps - dt)) > 1e-6 * dt:
        raise ValueError("t must be uniformly sampled for the chattering index")
    return EffortMetrics(
        control_total_variation_v=float(total_variation(uu)),
        chattering_index=float(chattering_index(uu, dt, cutoff_hz)),
    )
