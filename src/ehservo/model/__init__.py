"""The physics: Table 1 parameters, the linear models and the virtual bench."""

from ehservo.model.base import Plant
from ehservo.model.bench import BenchParameters, BenchPlant
from ehservo.model.linear import Linear3Plant, Linear5Plant, LinearPlant
from ehservo.model.parameters import SystemParameters
from ehservo.model.registry import PLANTS, make_plant, plant_from_dict

__all__ = [
    "SystemParameters", "Plant", "LinearPlant", "Linear3Plant", "Linear5Plant", "BenchPlant",
    "BenchParameters", "PLANTS", "make_plant", "plant_from_dict",
]
