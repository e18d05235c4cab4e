"""State sources for the controllers: where ``[y, y', y'']`` comes from.

The SMC and the DSVSC need the output and its first two derivatives. In a
simulation study the plant's true state can be used (``FullState``); on the
bench only the position is measured and the derivatives must be estimated
(paper section 3.3, spec section 8).

Every estimator has two compiled calls per controller period::

    update(ep, es, y_meas, ts, xh)   # before the controller: write [y, y', y''] to xh
    predict(ep, es, u, ts)           # after it: account for the applied command u

``FiniteDifference`` is the simple fallback: backward differences of the
measured voltage. It amplifies noise and quantisation by 1/ts per derivative
and lags by ts/2 per order, so it is only for noise-free studies.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Mapping

import numpy as np
from numba import njit

from .parameters import SystemParameters

__all__ = [
    "Estimator",
    "FullState",
    "FiniteDifference",
    "ESTIMATORS",
    "make_estimator",
    "EST_FULL",
    "EST_FD",
    "fd_update",
]

EST_FULL = 0
EST_FD = 1


@dataclass(frozen=True)
class Estimator:
    """Base class of state sources."""

    name: ClassVar[str] = "estimator"
    code: ClassVar[int] = -1
    n_state: ClassVar[int] = 0
    #: names of the estimator's logged signals (its estimate, if not the true state)
    logs_estimate: ClassVar[bool] = True

    def pack(self, model: SystemParameters, ts: float) -> np.ndarray:
        """Parameter array for the compiled calls."""
        return np.zeros(1)

    def initial_state(self) -> np.ndarray:
        """Initial estimator state."""
        return np.zeros(max(self.n_state, 1))

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": name, "options": {...}}``."""
        return {"kind": self.name, "options": asdict(self)}


@dataclass(frozen=True)
class FullState(Estimator):
    """The plant's true ``Kf [x_pos, x_vel, x_acc]`` (simulation studies only).

    It bypasses the measurement path: sensor noise and ADC quantisation of a
    non-ideal ``Daq`` then show only in the logged ``y_meas``.
    """

    name: ClassVar[str] = "full"
    code: ClassVar[int] = EST_FULL
    logs_estimate: ClassVar[bool] = False


@dataclass(frozen=True)
class FiniteDifference(Estimator):
    """Backward differences of the measured output (a fallback; see module doc).

    ``es = [y_prev, y'_prev, started]``.
    """

    name: ClassVar[str] = "fd"
    code: ClassVar[int] = EST_FD
    n_state: ClassVar[int] = 3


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


#: estimator name -> class
ESTIMATORS: dict[str, type[Estimator]] = {FullState.name: FullState, FiniteDifference.name: FiniteDifference}


def make_estimator(name: str, options: Mapping[str, Any] | None = None) -> Estimator:
    """Build an estimator by name (``"full"``, ``"fd"``, ...)."""
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise ValueError(
            f"estimator: unknown estimator {name!r}; known: {', '.join(sorted(ESTIMATORS))}"
        ) from None
    return cls(**dict(options or {}))
