"""Open-loop command sequence: plays back ``u[k]`` regardless of the feedback.

Useful to identify a plant or to compare the loop with an external integrator
on exactly the same held command sequence. Not offered on the CLI (its "gain"
is an array); use it from Python::

    simulate(plant, OpenLoop(u=tuple(u_seq)), reference, ...)

After the sequence ends the last value is held.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ehservo.core.checks import check_finite
from ehservo.model.parameters import SystemParameters
from ehservo.control.base import Controller

__all__ = ["OpenLoop", "CTRL_OPENLOOP", "openloop_step"]

CTRL_OPENLOOP = 9


@dataclass(frozen=True)
class OpenLoop(Controller):
    """Command sequence ``u`` [V], one value per controller period.

    Examples
    --------
    >>> OpenLoop(u=(0.0, 1.0)).pack(SystemParameters())
    array([2., 0., 1.])
    """

    u: tuple[float, ...] = (0.0,)

    name: ClassVar[str] = "openloop"
    code: ClassVar[int] = CTRL_OPENLOOP
    n_state: ClassVar[int] = 1

    def __post_init__(self) -> None:
        values = tuple(check_finite(f"u[{i}]", v) for i, v in enumerate(np.ravel(self.u)))
        if not values:
            raise ValueError("u: needs at least one value")
        object.__setattr__(self, "u", values)

    def pack(self, model: SystemParameters) -> np.ndarray:
        """``[n, u_0, ..., u_(n-1)]``."""
        return np.concatenate(([float(len(self.u))], self.u))


@njit(cache=True)
def openloop_step(cp, cs, rd, xh, ts, log):
    """Return ``u[k]`` (``cs[0]`` counts the periods)."""
    n = int(cp[0])
    k = int(cs[0])
    if k >= n:
        k = n - 1
    cs[0] += 1.0
    return cp[1 + k]
