"""A toy controller for the "add a controller" example of docs/architecture.md (test only).

``u = kp (r - y) + kv (r' - y')``: a PD law, whose closed loop the test compares
with PID(kp, kd) -- the same law through the built-in controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.control.base import Controller
from ehservo.core.layout import Layout


@dataclass(frozen=True)
class ToyPD(Controller):
    """``u = kp e1 + kv e2`` [V]."""

    kp: float = 5.0
    kv: float = 0.1

    name: ClassVar[str] = "toypd"
    layout: ClassVar[Layout] = Layout("kp", "kv")
    signal_names: ClassVar[tuple[str, ...]] = ("e1",)
    signal_units: ClassVar[tuple[str, ...]] = ("V",)
    kernel: ClassVar[str] = "toypd_step"

    def packed(self, model, ts):
        return {"kp": self.kp, "kv": self.kv}


_KP, _KV = ToyPD.layout.constants()


@njit(cache=True, inline="always")
def toypd_step(cp, cs, rd, xh, ts, log):
    e1 = rd[0] - xh[0]
    log[0] = e1
    return cp[_KP] * e1 + cp[_KV] * (rd[1] - xh[1])
