"""Performance metrics of step, sine and tracking responses (docs/equations.md §7).

Every metric here is a small pure function of sampled signals. The scalar
entry points (:func:`step_metrics`, :func:`sine_metrics`,
:func:`tracking_metrics`, :func:`effort_metrics`) return frozen dataclasses
whose ``to_dict()`` gives exactly the snake_case keys written to
``metrics.json``; a value that is undefined (a response that never settles,
never reaches 90 %) is ``None`` there, never NaN, so the JSON stays valid.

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

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import trapezoid
from scipy.signal import periodogram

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

FloatOrArray = float | NDArray[np.float64]


# --------------------------------------------------------------------------
# result objects
# --------------------------------------------------------------------------


def _opt(x: float | None) -> float | None:
    """Return ``x`` as a Python float, or ``None`` if undefined / non-finite."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics (docs/equations.md §7.1).

    Attributes
    ----------
    rise_time_s : float or None
        10 %-90 % rise time, s; ``None`` if 90 % is never reached.
    peak_time_s : float
        Time of the extreme in the step direction, measured from ``t0``, s.
    overshoot_pct : float
        Overshoot in percent of the step size (0 if none).
    settling_time_s : float or None
        Time from ``t0`` after which the response stays in the band, s;
        ``None`` if it is outside the band at the last sample.
    steady_state_value_m : float
        Mean of the output over the end of the record, m.
    steady_state_error_m : float
        ``final_value - steady_state_value_m``, m.
    """

    rise_time_s: float | None
    peak_time_s: float
    overshoot_pct: float
    settling_time_s: float | None
    steady_state_value_m: float
    steady_state_error_m: float

    def to_dict(self) -> dict[str, float | None]:
        """Return the JSON-ready mapping (``None`` for undefined values)."""
        return {
            "rise_time_s": _opt(self.rise_time_s),
            "peak_time_s": _opt(self.peak_time_s),
            "overshoot_pct": _opt(self.overshoot_pct),
            "settling_time_s": _opt(self.settling_time_s),
            "steady_state_value_m": _opt(self.steady_state_value_m),
            "steady_state_error_m": _opt(self.steady_state_error_m),
        }


@dataclass(frozen=True)
class SineMetrics:
    """Sine-tracking metrics (docs/equations.md §7.2).

    Attributes
    ----------
    amplitude_attenuation_pct : float
        ``(A_out - A) / A * 100``; negative when the output is smaller.
    phase_lag_deg : float
        Reference phase minus output phase, wrapped to (-180, 180]; positive
        when the output lags.
    amplitude_m : float
        Fitted output amplitude ``A_out``, m (attribute only, not in the dict).
    offset_m : float
        Fitted output offset ``c``, m (attribute only, not in the dict).
    """

    amplitude_attenuation_pct: float
    phase_lag_deg: float
    amplitude_m: float
    offset_m: float

    def to_dict(self) -> dict[str, float | None]:
        """Return the JSON-ready mapping."""
        return {
            "amplitude_attenuation_pct": _opt(self.amplitude_attenuation_pct),
            "phase_lag_deg": _opt(self.phase_lag_deg),
        }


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


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------


def _vector(name: str, x: ArrayLike, *, min_len: int = 2) -> NDArray[np.float64]:
    """Return ``x`` as a finite 1-D float array of at least ``min_len`` samples."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if a.size < min_len:
        raise ValueError(f"{name} must have at least {min_len} samples, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return a


def _time(name: str, t: ArrayLike, *, min_len: int = 2) -> NDArray[np.float64]:
    """Return ``t`` as a finite, strictly increasing 1-D float array."""
    a = _vector(name, t, min_len=min_len)
    if not np.all(np.diff(a) > 0):
        raise ValueError(f"{name} must be strictly increasing")
    return a


def _same_length(tname: str, t: NDArray, yname: str, y: NDArray) -> None:
    if t.shape != y.shape:
        raise ValueError(
            f"{tname} and {yname} must have the same length, got {t.size} and {y.size}"
        )


def _finite_scalar(name: str, x: float) -> float:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return v


def _positive_scalar(name: str, x: float) -> float:
    v = _finite_scalar(name, x)
    if v <= 0:
        raise ValueError(f"{name} must be > 0, got {x!r}")
    return v


def _batch_time(t: ArrayLike, e: ArrayLike, ename: str) -> tuple[NDArray, NDArray]:
    """Validate a common time vector ``t`` (N,) against a batch ``e`` (..., N)."""
    tt = _time("t", t)
    ee = np.asarray(e, dtype=float)
    if ee.ndim < 1 or ee.shape[-1] != tt.size:
        raise ValueError(
            f"{ename} must have shape (..., N) with N = len(t) = {tt.size}, "
            f"got shape {ee.shape}"
        )
    return tt, ee


def _batch(x: ArrayLike, name: str, *, min_len: int = 1) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    if a.ndim < 1 or a.shape[-1] < min_len:
        raise ValueError(
            f"{name} must have shape (..., N) with N >= {min_len}, got shape {a.shape}"
        )
    return a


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


def _scalar_out(x: NDArray | np.floating) -> FloatOrArray:
    """Return a Python float for 0-d results, the array otherwise."""
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.ndim == 0 else arr


# --------------------------------------------------------------------------
# step response
# --------------------------------------------------------------------------


def _segment_crossing(t_a: float, t_b: float, y_a: float, y_b: float, level: float) -> float:
    """Time where the straight line from ``(t_a, y_a)`` to ``(t_b, y_b)`` hits ``level``."""
    if y_a == y_b:
        return t_b
    if y_a < y_b:
        return float(np.interp(level, [y_a, y_b], [t_a, t_b]))
    return float(np.interp(level, [y_b, y_a], [t_b, t_a]))


def _first_crossing(t: NDArray, p: NDArray, level: float) -> float | None:
    """First instant the normalised progress ``p`` reaches ``level``.

    ``p`` is the response as a fraction of the step (0 at the initial value,
    1 at the final value), so a crossing is ``p >= level`` whatever the sign
    of the step. Linear interpolation between the two bracketing samples; if
    the first sample is already past the level, its time is returned.
    """
    hit = np.flatnonzero(p >= level)
    if hit.size == 0:
        return None
    k = int(hit[0])
    if k == 0:
        return float(t[0])
    return _segment_crossing(t[k - 1], t[k], p[k - 1], p[k], level)


def _refined_peak(t: NDArray, s: NDArray) -> tuple[float, float]:
    """Time and value of the maximum of ``s``, refined by a parabola.

    The parabola goes through the largest sample and its two neighbours
    (times centred on the peak sample for conditioning); its vertex is used
    when it is a maximum inside the neighbours' span. At the ends of the
    record, or when the three samples are not concave, the sample itself is
    returned.
    """
    k = int(np.argmax(s))
    if 0 < k < s.size - 1:
        tc = t[k - 1 : k + 2] - t[k]
        c2, c1, c0 = np.polyfit(tc, s[k - 1 : k + 2], 2)
        if c2 < 0:
            tv = float(np.clip(-c1 / (2.0 * c2), tc[0], tc[2]))
            return float(t[k] + tv), float(np.polyval([c2, c1, c0], tv))
    return float(t[k]), float(s[k])


def step_metrics(
    t: ArrayLike,
    y: ArrayLike,
    *,
    final_value: float,
    t0: float = 0.0,
    initial_value: float | None = None,
    band: float = 0.05,
    steady_window: float = 0.1,
) -> StepMetrics:
    """Rise, peak and settling time, overshoot and steady state of a step.

    docs/equations.md §7.1. Only samples with ``t >= t0`` are used; times are
    durations from the step instant ``t0``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s; finite and strictly increasing.
    y : array_like, shape (N,)
        Response, m (any unit works; values scale with it).
    final_value : float
        Commanded final value (the reference after the step).
    t0 : float, default 0.0
        Step instant, s; must satisfy ``t[0] <= t0`` with at least two samples
        at or after it.
    initial_value : float, optional
        Value before the step; default ``y`` linearly interpolated at ``t0``.
    band : float, default 0.05
        Settling band as a fraction of the step size ``|S|`` (the paper's
        "Delta = 0.05"), in (0, 1).
    steady_window : float, default 0.1
        Fraction of the post-``t0`` record, at its end, over which the
        steady-state value is averaged, in (0, 1].

    Returns
    -------
    StepMetrics
        With ``S = final_value - initial_value`` (either sign):

        * ``rise_time_s``: ``t90 - t10``, first crossings of
          ``initial + 0.1 S`` and ``initial + 0.9 S``, linearly interpolated
          (``None`` if a level is never reached);
        * ``peak_time_s``: time of the extreme of ``y`` in the step direction
          minus ``t0``, parabolically refined (the end of the record for a
          monotone response);
        * ``overshoot_pct``: ``100 max(0, (peak - final_value) / S)``;
        * ``settling_time_s``: time from ``t0`` after which
          ``|y - final_value| <= band |S|`` holds, the last exit from the band
          linearly interpolated; 0 if always inside; ``None`` if outside at
          the last sample;
        * ``steady_state_value_m``: time average of the linearly interpolated
          ``y`` over the last ``steady_window`` of the post-``t0`` record;
        * ``steady_state_error_m``: ``final_value - steady_state_value_m``.

    Raises
    ------
    ValueError
        For malformed inputs (naming the argument) or a zero step.

    Examples
    --------
    >>> import numpy as np
    >>> zeta, wn = 0.5, 10.0
    >>> wd = wn * np.sqrt(1 - zeta**2)
    >>> t = np.linspace(0.0, 3.0, 3001)
    >>> y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    >>> m = step_metrics(t, y, final_value=1.0)
    >>> print(f"{m.overshoot_pct:.2f} {m.peak_time_s:.4f}")
    16.30 0.3628
    >>> m.settling_time_s is not None
    True
    """
    tt = _time("t", t)
    yy = _vector("y", y)
    _same_length("t", tt, "y", yy)
    final = _finite_scalar("final_value", final_value)
    t0 = _finite_scalar("t0", t0)
    band = _finite_scalar("band", band)
    if not 0.0 < band < 1.0:
        raise ValueError(f"band must lie in (0, 1), got {band!r}")
    steady_window = _finite_scalar("steady_window", steady_window)
    if not 0.0 < steady_window <= 1.0:
        raise ValueError(f"steady_window must lie in (0, 1], got {steady_window!r}")
    if t0 < tt[0]:
        raise ValueError(f"t0 must be >= t[0] = {tt[0]!r}, got {t0!r}")
    keep = tt >= t0
    if np.count_nonzero(keep) < 2:
        raise ValueError("t0 must leave at least two samples with t >= t0")
    if initial_value is None:
        initial = float(np.interp(t0, tt, yy))
    else:
        initial = _finite_scalar("initial_value", initial_value)
    step = final - initial
    if step == 0.0:
        raise ValueError("final_value - initial_value (the step size) must be nonzero")

    ts, ys = tt[keep], yy[keep]
    direction = math.copysign(1.0, step)

    # Rise time: 10 % and 90 % of the step, on the normalised progress.
    progress = (ys - initial) / step
    t10 = _first_crossing(ts, progress, 0.1)
    t90 = _first_crossing(ts, progress, 0.9)
    rise = None if t10 is None or t90 is None else t90 - t10

    # Peak in the step direction, parabolically refined.
    t_peak, s_peak = _refined_peak(ts, direction * ys)
    peak_value = direction * s_peak
    overshoot = 100.0 * max(0.0, (peak_value - final) / step)

    # Settling: last exit from the band |y - final| <= band |S|.
    half_width = band * abs(step)
    outside = np.flatnonzero(np.abs(ys - final) > half_width)
    settling: float | None
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == ys.size - 1:
        settling = None
    else:
        j = int(outside[-1])
        edge = final + math.copysign(half_width, ys[j] - final)
        settling = _segment_crossing(ts[j], ts[j + 1], ys[j], ys[j + 1], edge) - t0

    # Steady state: time average over the last steady_window of [t0, t_end].
    t_end = float(ts[-1])
    t_w = t_end - steady_window * (t_end - t0)
    inner = ts > t_w
    tw = np.concatenate(([t_w], ts[inner]))
    yw = np.concatenate(([np.interp(t_w, tt, yy)], ys[inner]))
    steady = float(trapezoid(yw, tw) / (t_end - t_w))

    return StepMetrics(
        rise_time_s=rise,
        peak_time_s=t_peak - t0,
        overshoot_pct=overshoot,
        settling_time_s=settling,
        steady_state_value_m=steady,
        steady_state_error_m=final - steady,
    )


# --------------------------------------------------------------------------
# sine response
# --------------------------------------------------------------------------


def _wrap_deg(x: float) -> float:
    """Wrap an angle in degrees to (-180, 180]."""
    return 180.0 - (180.0 - x) % 360.0


def sine_fit_start(t_first: float, t_last: float, omega: float) -> float | None:
    """Default start of the sine fit for a record on ``[t_first, t_last]``.

    A record holding ``n >= 2`` whole periods is fitted over its last ``n - 1``
    periods (the first one is taken as the transient); a record holding exactly
    one period is fitted over all of it (the paper's 0.2 pi rad/s sine in a
    10-s run); a shorter one gives ``None`` (no fit possible).

    Examples
    --------
    >>> import math
    >>> sine_fit_start(0.0, 10.0, 0.4 * math.pi)
    5.0
    >>> sine_fit_start(0.0, 10.0, 0.2 * math.pi)
    0.0
    >>> print(sine_fit_start(0.0, 4.0, 0.4 * math.pi))
    None
    """
    period = 2.0 * math.pi / omega
    n = math.floor((t_last - t_first) / period + 1e-9)
    if n >= 2:
        return t_last - (n - 1) * period
    if n == 1:
        return t_first
    return None


def sine_metrics(
    t: ArrayLike,
    y: ArrayLike,
    *,
    amplitude: float,
    omega: float,
    phase: float = 0.0,
    t_start: float | None = None,
) -> SineMetrics:
    """Amplitude attenuation and phase lag of a sine response.

    docs/equations.md §7.2. The reference is ``r = amplitude sin(omega t +
    phase)``. The output is fitted by least squares (``numpy.linalg.lstsq``)
    as ``y ~ a sin(omega t) + b cos(omega t) + c`` over the largest whole
    number of periods starting at ``t_start`` (samples in the half-open
    window ``[t_start, t_start + n T)``, ``T = 2 pi / omega``). Then
    ``A_out = hypot(a, b)`` and ``phi_out = atan2(b, a)``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s; finite and strictly increasing.
    y : array_like, shape (N,)
        Output, m.
    amplitude : float
        Reference amplitude ``A`` > 0, m.
    omega : float
        Reference angular frequency > 0, rad/s.
    phase : float, default 0.0
        Reference phase, rad.
    t_start : float, optional
        Start of the fit window, s; default ``t[0] + T`` (one period is
        skipped as the transient).

    Returns
    -------
    SineMetrics
        ``amplitude_attenuation_pct = (A_out - A) / A * 100`` (negative: the
        output is smaller) and ``phase_lag_deg = phase - phi_out`` in degrees,
        wrapped to (-180, 180] (positive: the output lags; a lag beyond 180
        degrees cannot be told from a lead and wraps).

    Raises
    ------
    ValueError
        For malformed inputs, or if less than one whole period follows
        ``t_start``.

    Examples
    --------
    >>> import numpy as np
    >>> w = 2 * np.pi * 0.2
    >>> t = np.arange(0.0, 20.0, 1e-3)
    >>> y = 0.019 * np.sin(w * t - np.deg2rad(10.0)) + 0.001
    >>> m = sine_metrics(t, y, amplitude=0.02, omega=w)
    >>> print(f"{m.amplitude_attenuation_pct:.3f} {m.phase_lag_deg:.3f} {m.offset_m:.4f}")
    -5.000 10.000 0.0010
    """
    tt = _time("t", t, min_len=3)
    yy = _vector("y", y, min_len=3)
    _same_length("t", tt, "y", yy)
    amplitude = _positive_scalar("amplitude", amplitude)
    omega = _positive_scalar("omega", omega)
    phase = _finite_scalar("phase", phase)
    period = 2.0 * math.pi / omega
    if t_start is None:
        start = float(tt[0]) + period
    else:
        start = _finite_scalar("t_start", t_start)
        if start < tt[0]:
            raise ValueError(f"t_start must be >= t[0] = {tt[0]!r}, got {t_start!r}")
    # A relative slack keeps rounding of t (e.g. after shifting it) from
    # adding or dropping a period or a boundary sample.
    slack = 1e-9 * period
    n_periods = math.floor((tt[-1] - start) / period + 1e-9)
    if n_periods < 1:
        raise ValueError(
            "t must cover at least one whole period (2 pi / omega = "
            f"{period:.6g} s) after t_start = {start:.6g} s; it ends at {tt[-1]:.6g} s"
        )
    stop = start + n_periods * period
    sel = (tt >= start - slack) & (tt < stop - slack)
    ts, ys = tt[sel], yy[sel]
    design = np.column_stack((np.sin(omega * ts), np.cos(omega * ts), np.ones_like(ts)))
    coef, _, rank, _ = np.linalg.lstsq(design, ys, rcond=None)
    if rank < 3:
        raise ValueError(
            "t is too coarsely sampled to fit a sine at omega (rank-deficient fit); "
            "use more samples per period"
        )
    a, b, c = (float(v) for v in coef)
    a_out = math.hypot(a, b)
    phi_out = math.atan2(b, a)
    return SineMetrics(
        amplitude_attenuation_pct=(a_out - amplitude) / amplitude * 100.0,
        phase_lag_deg=_wrap_deg(math.degrees(phase - phi_out)),
        amplitude_m=a_out,
        offset_m=c,
    )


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


def chattering_index(
    u: ArrayLike, dt: float, cutoff_hz: float = DEFAULT_CHATTER_CUTOFF_HZ
) -> FloatOrArray:
    """Share of the control power above ``cutoff_hz``, in [0, 1].

    The one-sided periodogram (``scipy.signal.periodogram``, boxcar window,
    mean removed) of ``u`` is split at ``cutoff_hz``; the index is the power
    at frequencies strictly above it divided by the total. A constant signal
    has no power and gets 0.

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
        f, pxx = periodogram(uu, fs=1.0 / dt, detrend="constant", axis=-1)
        high = np.sum(pxx[..., f > cutoff_hz], axis=-1)
        total = np.sum(pxx, axis=-1)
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
