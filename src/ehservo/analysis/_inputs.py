"""Input checks shared by the response metrics (``metrics.py``, ``step.py``, ``sine.py``).

Every check raises ``ValueError`` naming the argument and the rule it breaks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatOrArray = float | NDArray[np.float64]


def _opt(x: float | None) -> float | None:
    """Return ``x`` as a Python float, or ``None`` if undefined / non-finite."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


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


def _scalar_out(x: NDArray | np.floating) -> FloatOrArray:
    """Return a Python float for 0-d results, the array otherwise."""
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.ndim == 0 else arr
