"""Step-response metrics (docs/equations.md §7.1): rise, peak and settling times, overshoot.

Re-exported by :mod:`ehservo.analysis.metrics`, where the conventions shared with the
sine and tracking metrics are written down (durations from the step instant ``t0``,
linearly interpolated crossings, a parabola through the peak sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import trapezoid

from ehservo.analysis._inputs import _finite_scalar, _opt, _same_length, _time, _vector

__all__ = ["StepMetrics", "step_metrics"]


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
        raise ValueError(f"t0 must be >= t[0] = {float(tt[0])!r}, got {t0!r}")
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
