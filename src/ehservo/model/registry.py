"""Plant names -> classes, for the CLI and configuration files."""

from __future__ import annotations

from ehservo.model.base import Plant
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.model.parameters import SystemParameters

__all__ = ["PLANTS", "PLANT_CLASSES", "make_plant", "plant_from_dict"]

#: plant name -> class, for the CLI and configuration files
PLANTS: dict[str, type[Plant]] = {
    Linear3Plant.name: Linear3Plant,
    Linear5Plant.name: Linear5Plant,
    BenchPlant.name: BenchPlant,
}


def make_plant(name: str, params: SystemParameters | None = None, **options) -> Plant:
    """Build a plant by name (``"linear3"``, ``"linear5"``, ...)."""
    try:
        cls = PLANTS[name]
    except KeyError:
        raise ValueError(f"plant: unknown plant {name!r}; known: {', '.join(sorted(PLANTS))}") from None
    return cls(params if params is not None else SystemParameters(), **options)


def plant_from_dict(data: dict, *, source: str = "plant") -> Plant:
    """Build a plant from ``{"kind": ..., "parameters": {...}, ...}``."""
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"{source}: needs a 'kind' ({', '.join(sorted(PLANTS))})")
    kind = data["kind"]
    if kind not in PLANTS:
        raise ValueError(f"{source}: unknown plant {kind!r}; known: {', '.join(sorted(PLANTS))}")
    return PLANTS[kind].from_dict(data, source=source)


#: the compiled plant families in code order (the first plant of a family fixes its code;
#: ``python -m ehservo.sim.codegen`` generates the loop's dispatch from this)
PLANT_CLASSES: tuple[type[Plant], ...] = tuple(PLANTS.values())
