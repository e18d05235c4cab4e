"""The plant's true state as the controller's feedback (simulation studies)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from ehservo.sim.estimators.base import Estimator

__all__ = ["FullState"]


@dataclass(frozen=True)
class FullState(Estimator):
    """The plant's true ``Kf [x_pos, x_vel, x_acc]`` (simulation studies only).

    It bypasses the measurement path: sensor noise and ADC quantisation of a
    non-ideal ``Daq`` then show only in the logged ``y_meas``.
    """

    name: ClassVar[str] = "full"
    logs_estimate: ClassVar[bool] = False
