"""The estimator contract (see ``ehservo.sim.estimators``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from ehservo.core.layout import Layout, Packed
from ehservo.model.parameters import SystemParameters

__all__ = ["Estimator"]


@dataclass(frozen=True)
class Estimator(Packed):
    """Base class of state sources."""

    name: ClassVar[str] = "estimator"
    #: fields of the packed parameters ``ep``
    layout: ClassVar[Layout] = Layout("unused")
    n_state: ClassVar[int] = 0
    #: whether the estimate is logged (``est_pos, est_vel, est_acc``; not for the true state)
    logs_estimate: ClassVar[bool] = True
    #: compiled ``update(ep, es, y, ts, xh)`` and optional ``predict(ep, es, u, ts)`` in the
    #: class's module ("" for none); the true state (``FullState``) has neither
    update_kernel: ClassVar[str] = ""
    predict_kernel: ClassVar[str] = ""

    def packed(self, model: SystemParameters, ts: float) -> dict[str, Any]:
        """Values of ``layout``'s fields, designed on ``model`` for period ``ts``."""
        return {"unused": 0.0}

    def initial_state(self) -> np.ndarray:
        """Initial estimator state."""
        return np.zeros(max(self.n_state, 1))

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": name, "options": {...}}``."""
        return {"kind": self.name, "options": asdict(self)}
