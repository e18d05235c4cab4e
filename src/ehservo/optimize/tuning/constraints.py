"""Constraints of a tuning problem: each controller's defining property, as feasibility.

A constraint is not a weight in the cost that GWO could trade away: a candidate
that violates one is infeasible and gets the problem's penalty (graded by how far
it is outside, so that the pack is still drawn towards the feasible region, but
always above every feasible cost: Deb's feasibility rule). Two kinds:

* *design* constraints (``stage = "design"``) are checked on the controller
  before anything is simulated: the DSVSC's guaranteed ellipsoid must hold the
  largest step (:class:`GuaranteedStep`), the SMC's switching gain must dominate
  the matched disturbance (:class:`SwitchingBound`);
* *run* constraints (``stage = "run"``) are checked on the simulated commands:
  the clamp fraction of every run (:class:`ClampLimit`).

Every constraint gives a *margin* (>= 0: satisfied) normalised by its limit;
:func:`constraint_report` evaluates all of them at a point and says which are
*active* (margin below :data:`ACTIVE_MARGIN`) there. The SMC bound is derived in
``docs/smc.md`` ("The switching gain and the matched disturbance").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import numpy as np
from numpy.typing import NDArray

from ehservo.control import Controller
from ehservo.model.parameters import SystemParameters

__all__ = ["ACTIVE_MARGIN", "Constraint", "GuaranteedStep", "ClampLimit", "SwitchingBound",
           "MatchedDisturbance", "matched_disturbance", "default_constraints", "clamp_fraction",
           "DEFAULT_MIN_STEP", "DEFAULT_CLAMP_LIMIT"]

#: a constraint whose relative margin is below this is reported as active at the optimum
ACTIVE_MARGIN = 0.02
#: the DSVSC's guaranteed ellipsoid must hold at least this step [m] (the paper's largest, 30 mm)
DEFAULT_MIN_STEP = 0.03
#: largest share of clamped samples of a DSVSC run (0.5 %: the issue's bench limit)
DEFAULT_CLAMP_LIMIT = 0.005


@dataclass(frozen=True)
class Constraint:
    """Base class: a name, a limit, and a margin >= 0 when satisfied."""

    stage: ClassVar[str] = "design"

    @property
    def name(self) -> str:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def value(self, controller: Controller, model: SystemParameters) -> float:
        """The constrained quantity of a controller (design constraints)."""
        raise NotImplementedError

    def margin(self, value: float) -> float:
        """Relative margin of a value (>= 0: satisfied)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "stage": self.stage, "description": self.describe()}


@dataclass(frozen=True)
class GuaranteedStep(Constraint):
    """DSVSC: the guaranteed ellipsoid holds a step of ``min_step`` [m] from rest (``DSVSC.max_step``)."""

    min_step: float = DEFAULT_MIN_STEP

    @property
    def name(self) -> str:
        return "guaranteed_step"

    def describe(self) -> str:
        return f"largest step inside the guaranteed ellipsoid >= {self.min_step * 1e3:g} mm"

    def value(self, controller: Controller, model: SystemParameters) -> float:
        return float(controller.max_step(model))

    def margin(self, value: float) -> float:
        return value / self.min_step - 1.0

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "limit_m": self.min_step, "unit": "m"}


@dataclass(frozen=True)
class SwitchingBound(Constraint):
    """SMC: the switching amplitude ``eps / b`` [V] is at least the matched-disturbance bound."""

    min_amplitude: float = 0.0

    @property
    def name(self) -> str:
        return "switching_bound"

    def describe(self) -> str:
        return f"switching amplitude eps/b >= {self.min_amplitude:.4g} V (matched disturbance, docs/smc.md)"

    def value(self, controller: Controller, model: SystemParameters) -> float:
        return float(controller.eps) / model.b

    def margin(self, value: float) -> float:
        return value / self.min_amplitude - 1.0

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "limit_v": self.min_amplitude, "unit": "V"}


@dataclass(frozen=True)
class ClampLimit(Constraint):
    """Every run's share of samples at the actuator limit is at most ``max_fraction``."""

    max_fraction: float = DEFAULT_CLAMP_LIMIT
    stage: ClassVar[str] = "run"

    @property
    def name(self) -> str:
        return "clamp_fraction"

    def describe(self) -> str:
        return f"clamp fraction of every tuning run <= {100 * self.max_fraction:g} %"

    def margin(self, value: float) -> float:
        return 1.0 - value / self.max_fraction

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "limit": self.max_fraction, "unit": "1"}


def clamp_fraction(u: NDArray[np.float64], u_limit: float, dac_step: float = 0.0) -> NDArray[np.float64]:
    """Share of the samples of each row of ``u`` at the actuator limit (within one DAC step)."""
    if not math.isfinite(u_limit):
        return np.zeros(u.shape[0])
    with np.errstate(invalid="ignore"):
        at = np.abs(u) >= u_limit - max(dac_step, 1e-9 * u_limit)
    return np.mean(at, axis=-1)


@dataclass(frozen=True)
class MatchedDisturbance:
    """The bound of the matched disturbance of the sliding dynamics, in volts (``docs/smc.md``).

    ``d / b = (Kce F + Vt / (4 beta_e) F') / (Ap Ka Ksv)`` with ``F`` the force not in
    the design model and ``F'`` its rate; ``static_v`` is the first term at
    ``force_n``, ``rate_v`` the second at ``force_rate_n_s``, ``total_v`` their sum.
    """

    force_n: float
    force_rate_n_s: float
    static_v: float
    rate_v: float

    @property
    def total_v(self) -> float:
        return self.static_v + self.rate_v

    def to_dict(self) -> dict[str, float]:
        return {"force_n": self.force_n, "force_rate_n_s": self.force_rate_n_s, "static_v": self.static_v,
                "rate_v": self.rate_v, "total_v": self.total_v}


def matched_disturbance(model: SystemParameters, *, static_force: float, coulomb_force: float,
                        smoothing_velocity: float, velocity: float, acceleration: float,
                        load: float = 0.0) -> MatchedDisturbance:
    """Volt equivalent of friction and load on the sliding dynamics (derivation in ``docs/smc.md``).

    Parameters
    ----------
    model : SystemParameters
        The design model (Table 1).
    static_force, coulomb_force : float
        Break-away and Coulomb friction [N].
    smoothing_velocity : float
        Velocity of the tanh that smooths the sign of the friction [m/s]: its
        slope ``Fs / v_t`` sets the rate of the friction force at a reversal.
    velocity : float
        Expected speed [m/s] for the viscous force ``Bp v`` (counted as not
        modelled, conservatively: the design model holds Bp only in its damping).
    acceleration : float
        Expected acceleration [m/s^2] at a velocity reversal.
    load : float
        Bound of the external load force [N].
    """
    force = max(static_force, coulomb_force) + model.Bp * abs(velocity) + abs(load)
    rate = static_force / smoothing_velocity * abs(acceleration)
    gain = model.Ap * model.Ka * model.Ksv
    return MatchedDisturbance(force, rate, model.Kce * force / gain,
                              model.Vt / (4.0 * model.beta_e) * rate / gain)


def bench_disturbance(plant: Any, scenarios: Sequence[Any]) -> MatchedDisturbance | None:
    """The matched-disturbance bound of a plant with friction over the motion of ``scenarios``.

    Velocity: the largest the valve allows, ``Kv u0 / Kf``; acceleration: the
    largest ``A omega^2`` of the sine scenarios (a step's reference has none).
    ``None`` for a plant without friction (the linear models).
    """
    bench = getattr(plant, "bench", None)
    if bench is None or not getattr(bench, "friction", False):
        return None
    p = plant.params
    acc = max((s.reference.amplitude * s.reference.omega ** 2 for s in scenarios
               if getattr(s.reference, "kind", "") == "sine"), default=0.0)
    return matched_disturbance(p, static_force=bench.static_force, coulomb_force=bench.coulomb_force,
                               smoothing_velocity=bench.smoothing_velocity, velocity=p.Kv * p.u0 / p.Kf,
                               acceleration=acc)


def default_constraints(controller: str, plant: Any, scenarios: Sequence[Any]) -> tuple[Constraint, ...]:
    """The constraints of the standard problem of a controller (``docs/tuning.md``).

    * ``dsvsc``: :class:`GuaranteedStep` of the largest step of the scenarios,
      at least 30 mm (every paper case), and :class:`ClampLimit` of 0.5 %;
    * ``smc``: :class:`SwitchingBound` at the plant's matched-disturbance bound
      (on plants with friction; none on the linear models, which have no
      disturbance to reject);
    * other controllers: none.
    """
    if controller == "dsvsc":
        steps = [abs(s.reference.final_value - getattr(s.reference, "initial", 0.0)) for s in scenarios
                 if getattr(s.reference, "kind", "") in ("step", "smoothstep")]
        return (GuaranteedStep(max([DEFAULT_MIN_STEP, *steps])), ClampLimit())
    if controller == "smc":
        dist = bench_disturbance(plant, scenarios)
        return (SwitchingBound(dist.total_v),) if dist is not None and dist.total_v > 0 else ()
    return ()
