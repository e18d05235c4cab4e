"""Small validators shared by the parameter dataclasses."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check_finite", "check_positive", "check_nonnegative"]


def check_finite(name: str, value: float) -> float:
    """Return ``float(value)``; ``ValueError`` naming ``name`` unless finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a real number (got {value!r})")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite (got {value!r})")
    return value


def check_positive(name: str, value: float) -> float:
    """Finite and > 0, else ``ValueError`` naming ``name``."""
    value = check_finite(name, value)
    if not value > 0:
        raise ValueError(f"{name}: must be > 0 (got {value!r})")
    return value


def check_nonnegative(name: str, value: float) -> float:
    """Finite and >= 0, else ``ValueError`` naming ``name``."""
    value = check_finite(name, value)
    if not value >= 0:
        raise ValueError(f"{name}: must be >= 0 (got {value!r})")
    return value
