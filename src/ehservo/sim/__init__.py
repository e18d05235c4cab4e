"""The closed loop: references, measurement path, state sources, the compiled loop and its results.

The names below are imported on first use, so that importing a submodule (or
``python -m ehservo.sim.codegen``, which regenerates the compiled loop's
entry points) does not load the compiled loop.
"""

from __future__ import annotations

import importlib

_API = {
    "simulate": "simulation", "simulate_batch": "simulation", "SimulationResult": "simulation",
    "BatchResult": "simulation", "SimulationError": "simulation", "time_grid": "simulation",
    "default_estimator": "simulation", "default_daq": "simulation",
    "Step": "signals", "Sine": "signals", "SmoothedStep": "signals", "parse_reference": "signals",
    "parse_load": "signals", "Daq": "daq",
    "FullState": "estimators", "FiniteDifference": "estimators", "Observer": "estimators",
    "Levant": "estimators", "ESTIMATORS": "estimators", "make_estimator": "estimators",
}

__all__ = list(_API)


def __getattr__(name: str):
    if name in _API:
        return getattr(importlib.import_module(f"ehservo.sim.{_API[name]}"), name)
    raise AttributeError(f"module 'ehservo.sim' has no attribute {name!r}")
