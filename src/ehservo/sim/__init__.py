"""The closed loop: references, measurement path, state sources, the compiled loop and its results."""

from ehservo.sim.daq import Daq
from ehservo.sim.estimators import ESTIMATORS, FiniteDifference, FullState, Levant, Observer, make_estimator
from ehservo.sim.signals import Sine, SmoothedStep, Step, parse_load, parse_reference
from ehservo.sim.simulation import (
    BatchResult, SimulationError, SimulationResult, default_daq, default_estimator, simulate,
    simulate_batch, time_grid,
)

__all__ = [
    "simulate", "simulate_batch", "SimulationResult", "BatchResult", "SimulationError", "time_grid",
    "default_estimator", "default_daq", "Step", "Sine", "SmoothedStep", "parse_reference", "parse_load",
    "Daq", "FullState", "FiniteDifference", "Observer", "Levant", "ESTIMATORS", "make_estimator",
]
