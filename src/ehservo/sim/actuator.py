"""The actuator-path stage: a dead-band inverse and integral action (extensions beyond the paper).

Both are off by default (``Actuator()``), and then the loop computes exactly what it
computed without them: the paper's cases do not use them. They sit between the
controller and the actuator limit, generic for every controller (PID, SMC, DSVSC, ...),
so no control law is edited. Per controller period ``k`` the loop applies
(``sim/loop.py``)::

    u      = controller(...)                          [V]
    u      = u + z_k                                  integral action, z_0 = 0
    u      = u + u_lap sat(u / band)                  dead-band inverse
    u_out  = Q_dac(clip(u, -u0, u0))                  the actuator limit, as before
    z_k+1  = clip(z_k + ki ts (r_k - y_meas,k), -z_max, z_max)
             unless the limit engaged in the direction of the error (anti-windup)

with ``r_k`` and ``y_meas,k`` the reference and the measured position on the volt scale
(``Kf r``, ``Q_adc(Kf x + noise)``) and ``sat(w) = min(max(w, -1), 1)``.

**Dead-band inverse.** An overlapped spool (``BenchParameters.spool_lap`` = e > 0, a
fraction of the rated opening) passes no flow while the command is inside
``|u| < u_lap = e * rated_current / Ka`` (the command of the rated opening is
``rated_current / Ka``). The classic inverse (Tao & Kokotovic, *Adaptive Control of
Systems with Actuator and Sensor Nonlinearities*, 1996, ch. 3) adds ``sign(u) u_lap``;
its jump of ``2 u_lap`` at ``u = 0`` makes the command chatter with the sensor noise
around zero error. Here the sign is replaced by ``sat(u / band)``: outside the band
``|u| >= band`` the map is the exact inverse (the dead band followed by it is the
identity), inside it is linear with slope ``1 + u_lap / band``, and a residual dead band
of half width ``band u_lap / (band + u_lap)`` remains (about ``band`` when
``band << u_lap``). Default ``band = 0.1 u_lap`` (9 % of the dead band remains, the
slope inside is 11).

**Where the limit applies: after the inverse.** ``u0`` is the range of the servo
amplifier's input, a physical bound on the signal that leaves the DAC; the inverse is
part of the computed command, so the command it produces is limited like any other
(``|u_out| <= u0`` always). The inverse thus uses ``u_lap`` of the range: the largest
flow command is ``u0 - u_lap`` past the dead band, as on the valve itself.

**Integral action.** An integrator of the measured tracking error with gain ``ki``
[1/s] added to the command (``z`` in V); anti-windup by conditional integration (no
integration while the limit holds the command in the direction of the error) and a
clamp ``|z| <= z_max`` (default: the actuator limit ``u0``). Forward Euler: ``z_k``
holds the errors up to ``k - 1``. With the integrator the loop gains a type: the
steady-state error to a constant load (or, on an integrating plant, to a ramp)
becomes zero while the loop stays stable; for SMC and DSVSC it acts on the tracking
error outside the sliding surface, as an outer loop (``docs/architecture.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from numba import njit

from ehservo.core.checks import check_finite, dataclass_from_dict

__all__ = ["Actuator", "DEFAULT_BAND_FRACTION", "deadband_inverse", "lap_voltage"]

#: the smoothing band of the dead-band inverse as a fraction of the dead band ``u_lap``
DEFAULT_BAND_FRACTION = 0.1


@dataclass(frozen=True)
class Actuator:
    """The actuator-path stage of a run (module docstring); ``Actuator()`` is off.

    Parameters
    ----------
    deadband : float
        Half width ``u_lap`` of the dead band the inverse compensates, on the command
        scale [V]; 0 = no inverse. ``lap_voltage`` converts a spool lap.
    band : float, optional
        Smoothing band of the inverse [V], > 0 (default ``0.1 deadband``).
    ki : float
        Integral gain [1/s] (V of command per V s of error); 0 = no integral action.
    integral_limit : float, optional
        Clamp of the integral term [V], > 0 (default: the actuator limit ``u0``).

    Examples
    --------
    >>> Actuator().is_off
    True
    >>> round(Actuator(deadband=0.1).band_used, 12)   # 10 % of the dead band
    0.01
    >>> Actuator(deadband=-0.1)
    Traceback (most recent call last):
    ...
    ValueError: deadband: must be >= 0 V (an overlap; got -0.1)
    """

    deadband: float = 0.0
    band: float | None = None
    ki: float = 0.0
    integral_limit: float | None = None

    def __post_init__(self) -> None:
        lap = check_finite("deadband", self.deadband)
        if lap < 0:
            raise ValueError(f"deadband: must be >= 0 V (an overlap; got {self.deadband!r})")
        object.__setattr__(self, "deadband", lap)
        ki = check_finite("ki", self.ki)
        if ki < 0:
            raise ValueError(f"ki: must be >= 0 1/s (got {self.ki!r})")
        object.__setattr__(self, "ki", ki)
        for name in ("band", "integral_limit"):
            value = getattr(self, name)
            if value is None:
                continue
            value = check_finite(name, value)
            if not value > 0:
                raise ValueError(f"{name}: must be > 0 V or omitted (got {getattr(self, name)!r})")
            object.__setattr__(self, name, value)

    @property
    def is_off(self) -> bool:
        """True when the stage changes nothing."""
        return self.deadband == 0.0 and self.ki == 0.0

    @property
    def band_used(self) -> float:
        """The smoothing band [V] (``band``, else ``DEFAULT_BAND_FRACTION * deadband``)."""
        return self.band if self.band is not None else DEFAULT_BAND_FRACTION * self.deadband

    def packed(self, u_limit: float) -> dict[str, float]:
        """The loop configuration's fields (``sim/loop.py`` ``LOOP_LAYOUT``); ``u_limit`` the
        actuator limit [V], the default integral clamp."""
        band = self.band_used
        return {"u_lap": self.deadband, "lap_band": band if band > 0 else 1.0, "ki": self.ki,
                "i_limit": self.integral_limit if self.integral_limit is not None else float(u_limit)}

    def to_dict(self) -> dict[str, Any]:
        """JSON form (``run.json`` key ``actuator``; SI: V, 1/s)."""
        return {"deadband": self.deadband, "band": self.band, "ki": self.ki,
                "integral_limit": self.integral_limit}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "actuator") -> "Actuator":
        """Build from a mapping (``to_dict``'s keys; null = default); unknown keys raise ``ValueError``."""
        return dataclass_from_dict(cls, {k: v for k, v in data.items() if v is not None}, source)


def lap_voltage(spool_lap: float, rated_current: float, Ka: float) -> float:
    """The command half width of a spool lap: ``spool_lap * rated_current / Ka`` [V].

    ``spool_lap`` is a fraction of the rated opening; ``rated_current / Ka`` the
    command of the rated opening.

    Examples
    --------
    >>> round(lap_voltage(0.01, 0.04, 0.004), 12)   # 1 % of Table 1's 10 V
    0.1
    """
    for name, value in (("rated_current", rated_current), ("Ka", Ka)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be > 0 (got {value!r})")
    return float(spool_lap) * float(rated_current) / float(Ka)


@njit(cache=True, inline="always")
def deadband_inverse(u, u_lap, band):
    """``u + u_lap sat(u / band)`` [V] of one command ``u`` [V] (module docstring)."""
    w = u / band
    if w > 1.0:
        w = 1.0
    elif w < -1.0:
        w = -1.0
    return u + u_lap * w
