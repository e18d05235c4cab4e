"""Backward differences of the measured output: the fallback state source."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.sim.estimators.base import Estimator

__all__ = ["FiniteDifference", "fd_update"]


@dataclass(frozen=True)
class FiniteDifference(Estimator):
    """Backward differences of the measured output (a fallback; see module doc).

    ``es = [y_prev, y'_prev, started]``.
    """

    name: ClassVar[str] = "fd"
    n_state: ClassVar[int] = 3
    update_kernel: ClassVar[str] = "fd_update"


@njit(cache=True)
def fd_update(ep, es, y, ts, xh):
    """Backward-difference estimate of ``[y, y', y'']``."""
    if es[2] == 0.0:
        es[0] = y
        es[1] = 0.0
        es[2] = 1.0
    v = (y - es[0]) / ts
    a = (v - es[1]) / ts
    xh[0] = y
    xh[1] = v
    xh[2] = a
    es[0] = y
    es[1] = v
