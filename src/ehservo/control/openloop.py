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
from ehservo.core.layout import Layout

__all__ = ["OpenLoop", "openloop_step"]


@dataclass(frozen=True)
class OpenLoop(Controller):
    """Command sequence ``u`` [V], one value per controller period.

    Examples
    --------
    >>> OpenLoop(u=(0.0, 1.0)).pack(SystemParameters(), 1e-3)
    array([2., 0., 1.])
    """

    u: tuple[float, ...] = (0.0,)

    name: ClassVar[str] = "openloop"
    layout: ClassVar[Layout] = Layout("n", ("u", None))
    n_state: ClassVar[int] = 1
    kernel: ClassVar[str] = "openloop_step"

    def __post_init__(self) -> None:
        values = tuple(check_finite(f"u[{i}]", v) for i, v in enumerate(np.ravel(self.u)))
        if not values:
            raise ValueError("u: needs at least one value")
        object.__setattr__(self, "u", values)

    def packed(self, model: SystemParameters, ts: float) -> dict[str, object]:
        """The number of commands ``n`` and the commands ``u``."""
        return {"n": float(len(self.u)), "u": self.u}


_N, _U = OpenLoop.layout.constants()


@njit(cache=True, inline="always")
def openloop_step(cp, cs, rd, xh, ts, log):
    """Return ``u[k]`` (``cs[0]`` counts the periods)."""
    n = int(cp[_N])
    k = int(cs[0])
    if k >= n:
        k = n - 1
    cs[0] += 1.0
    return cp[_U + k]
