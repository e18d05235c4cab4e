"""PID position controller: the linear baseline.

``u = Kp e1 + Ki integral(e1) dt + Kd e2`` with ``e1 = r - y`` and
``e2 = r' - y'`` in volts (docs/equations.md §1). The derivative acts on the error
rate computed from the reference derivative and the estimated output rate, so a
reference step gives no derivative kick. The integrator is advanced by forward
Euler and frozen while the command is beyond ``+/-u0`` in the direction of the
error (conditional integration, a standard anti-windup).

With Table 1 the loop gain of a pure P controller is ``Kp Kv``; the third-order
loop is stable for ``Kp < 2 xi_h omega_h / Kv`` (about 19.6), which the tests
check against python-control's closed-loop poles.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.model.parameters import SystemParameters
from ehservo.control.base import Controller, check_nonnegative
from ehservo.control.space import Parameter, SearchSpace
from ehservo.core.layout import Layout

__all__ = ["PID", "pid_step"]


@dataclass(frozen=True)
class PID(Controller):
    """PID controller on the volt scale.

    Parameters
    ----------
    kp : float
        Proportional gain [V/V]. Default 5 (a conservative, well-damped P loop
        on Table 1: crossover about Kp Kv = 5.8 rad/s, gain margin about 4).
    ki : float
        Integral gain [1/s].
    kd : float
        Derivative gain [s].

    Examples
    --------
    >>> PID(kp=2.0).gains()
    {'kp': 2.0, 'ki': 0.0, 'kd': 0.0}
    >>> PID(kp=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: kp: must be >= 0 (got -1.0)
    """

    kp: float = 5.0
    ki: float = 0.0
    kd: float = 0.0

    name: ClassVar[str] = "pid"
    layout: ClassVar[Layout] = Layout("kp", "ki", "kd", "u0")
    signal_names: ClassVar[tuple[str, ...]] = ("integral",)
    signal_units: ClassVar[tuple[str, ...]] = ("V s",)
    n_state: ClassVar[int] = 1
    # kp below the P-only stability limit 2 xi_h omega_h / Kv (19.6 on Table 1); low ki, kd stand for off
    search_space: ClassVar[SearchSpace] = SearchSpace((Parameter("kp", 0.5, 19.0), Parameter("ki", 1e-3, 10.0),
                                                       Parameter("kd", 1e-4, 0.05)))
    kernel: ClassVar[str] = "pid_step"

    def __post_init__(self) -> None:
        for gain in ("kp", "ki", "kd"):
            object.__setattr__(self, gain, check_nonnegative(gain, getattr(self, gain)))
        if self.kp == 0.0 and self.ki == 0.0 and self.kd == 0.0:
            raise ValueError("kp, ki, kd: at least one gain must be > 0")

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """The gains and the design model's actuator limit ``u0`` (anti-windup)."""
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "u0": model.u0}


_KP, _KI, _KD, _U0 = PID.layout.constants()


@njit(cache=True, inline="always")
def pid_step(cp, cs, rd, xh, ts, log):
    """One PID step; ``cs[0]`` is the error integral [V s]."""
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    u = cp[_KP] * e1 + cp[_KI] * cs[0] + cp[_KD] * e2
    u0 = cp[_U0]
    # conditional integration (anti-windup): do not integrate further into saturation
    if not ((u > u0 and e1 > 0.0) or (u < -u0 and e1 < 0.0)):
        cs[0] += e1 * ts
    log[0] = cs[0]
    return u
