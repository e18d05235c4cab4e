"""Small validators shared by the parameter dataclasses."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, Mapping

import numpy as np

__all__ = ["check_finite", "check_positive", "check_nonnegative", "dataclass_from_dict"]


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


def dataclass_from_dict(cls, data: Mapping[str, Any], source: str, *, noun: str = "key(s)"):
    """``cls(**data)`` for a dataclass; unknown names and invalid values raise
    ``ValueError`` prefixed with ``source`` (a file and table, or a dict key)."""
    known = {f.name for f in fields(cls)}
    if not isinstance(data, Mapping):  # e.g. "daq": "garbage" (its letters are not unknown keys)
        raise ValueError(f"{source}: must be a table of {', '.join(sorted(known))} (got {data!r})")
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{source}: unknown {noun} {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    try:
        return cls(**dict(data))
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
