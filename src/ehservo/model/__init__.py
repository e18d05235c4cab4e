"""The physics: Table 1 parameters, the linear models and the virtual bench."""

from ehservo.core import inliner as _inliner
from ehservo.model.base import Plant
from ehservo.model.bench import BenchParameters, BenchPlant
from ehservo.model.linear import Linear3Plant, Linear5Plant, LinearPlant
from ehservo.model.parameters import SystemParameters
from ehservo.model.registry import PLANTS, make_plant, plant_from_dict

# numba's inline="always" copies a callee's IR in one pass (compile time only; core/inliner.py)
_inliner.install()

__all__ = [
    "SystemParameters", "Plant", "LinearPlant", "Linear3Plant", "Linear5Plant", "BenchPlant",
    "BenchParameters", "PLANTS", "make_plant", "plant_from_dict",
]
