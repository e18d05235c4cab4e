"""Tuning scenarios: the references and durations a tuning cost is summed over.

:class:`Scenario` and the named sets of ``ehservo tune --scenarios`` (the paper's two test
signals, a validation pair and an out-of-sample hold-out pair). Re-exported by
:mod:`ehservo.optimize.tuning.problem`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ehservo.core.checks import check_finite
from ehservo.sim.signals import Reference, Sine, Step

__all__ = ["Scenario", "paper_scenarios", "validation_scenarios", "holdout_scenarios", "SCENARIO_SETS"]


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run of the cost: a reference, its duration and a weight.

    Parameters
    ----------
    reference : Reference
        Position reference (:mod:`ehservo.sim.signals`), metres.
    duration : float
        Run length [s], > 0 (a multiple of the problem's ``ts``).
    weight : float
        Factor of this scenario's term in the cost, > 0.
    name : str, optional
        Label in tables; default the reference's spec string.

    Examples
    --------
    >>> Scenario(Step(0.02, at=1.0), duration=5.0).name
    'step:final=0.02m,at=1s,initial=0m'
    """

    reference: Reference
    duration: float = 10.0
    weight: float = 1.0
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.reference, Reference):
            raise ValueError(f"reference: must be an ehservo.sim.signals reference (got {self.reference!r})")
        duration = check_finite("duration", self.duration)
        if not duration > 0:
            raise ValueError(f"duration: must be > 0 (got {duration!r})")
        weight = check_finite("weight", self.weight)
        if not weight > 0:
            raise ValueError(f"weight: must be > 0 (got {weight!r})")
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "weight", weight)
        if not self.name:
            object.__setattr__(self, "name", self.reference.spec())


def paper_scenarios(duration: float = 10.0) -> tuple[Scenario, Scenario]:
    """The paper's two test signals: 20 mm step at 1 s and 20 mm / 0.4 pi rad/s sine.

    Parameters
    ----------
    duration : float
        Length of each run [s]; the paper's is 10 s. Shorter runs make tuning
        faster (the step at 1 s needs ``duration > 1``).
    """
    return (
        Scenario(Step(0.02, at=1.0), duration=duration, name="step 20 mm"),
        Scenario(Sine(amplitude=0.02, omega=0.4 * math.pi), duration=duration,
                 name="sine 20 mm 0.4pi rad/s"),
    )


def validation_scenarios(duration: float = 10.0) -> tuple[Scenario, Scenario]:
    """Two scenarios outside the tuning set: 30 mm step at 1 s, 20 mm / 0.2 pi rad/s sine."""
    return (
        Scenario(Step(0.03, at=1.0), duration=duration, name="step 30 mm"),
        Scenario(Sine(amplitude=0.02, omega=0.2 * math.pi), duration=duration,
                 name="sine 20 mm 0.2pi rad/s"),
    )


def holdout_scenarios() -> tuple[Scenario, Scenario]:
    """Tuning scenarios that are none of the paper's cases (out-of-sample evaluation).

    A 25 mm step at 0.5 s (3 s run) and a 25 mm / 0.5 pi rad/s sine (4 s, one
    period): the paper's cases are 20 and 30 mm steps and 20 and 30 mm sines at
    0.2 pi and 0.4 pi rad/s, so every case of the report is outside the tuning set.
    """
    return (
        Scenario(Step(0.025, at=0.5), duration=3.0, name="step 25 mm"),
        Scenario(Sine(amplitude=0.025, omega=0.5 * math.pi), duration=4.0, name="sine 25 mm 0.5pi rad/s"),
    )


#: named scenario sets of ``ehservo tune --scenarios``
SCENARIO_SETS: dict[str, Callable[..., tuple[Scenario, ...]]] = {
    "paper": paper_scenarios, "holdout": lambda duration=None: holdout_scenarios()}
