"""Sine-response metrics (docs/equations.md §7.2): amplitude attenuation and phase lag.

Re-exported by :mod:`ehservo.analysis.metrics`. The metrics come from a least-squares
fit of ``a sin + b cos + c`` over the largest whole number of periods after the transient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ehservo.analysis._inputs import _finite_scalar, _opt, _positive_scalar, _same_length, _time, _vector

__all__ = ["SineMetrics", "sine_metrics", "sine_fit_start"]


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
            raise ValueError(f"t_start must be >= t[0] = {float(tt[0])!r}, got {t_start!r}")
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
