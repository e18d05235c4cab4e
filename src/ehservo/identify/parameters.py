"""Free parameters of a fit: names, units, bounds, and how a value reaches the plant."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields, replace
from typing import Mapping, Sequence

from ehservo.core.units import parse_quantity
from ehservo.model.base import Plant
from ehservo.model.bench import BenchParameters, BenchPlant
from ehservo.model.fields import BENCH_UNITS
from ehservo.model.parameters import PARAMETER_DOC, SystemParameters

__all__ = ["FreeParameter", "free_parameters", "parse_bounds", "apply_values", "UNITS"]

#: SI unit of every float field of ``BenchParameters`` (the one table: ``ehservo.model.fields``)
_BENCH_UNITS: dict[str, str] = dict(BENCH_UNITS)
#: SI unit of every parameter that can be free
UNITS: dict[str, str] = {**{k: v[0] for k, v in PARAMETER_DOC.items()}, **_BENCH_UNITS}
#: signed parameters: name -> the open interval they live in. The fit moves them as
#: ``log((p - lo) / (p_start - lo))`` (``offset = -lo``), everything else as ``log(p / p_start)``
SIGNED: dict[str, tuple[float, float]] = {"spool_lap": (-1.0, 1.0)}
#: search box of a signed parameter freed without --bounds
SIGNED_DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {"spool_lap": (-0.05, 0.1)}
#: unit -> ehservo.core.units kind, for the units that kind knows
_KIND_OF_UNIT = {"Pa": "pressure", "kg": "mass", "N": "force", "m": "length",
                 "rad/s": "angular_frequency", "V": "voltage", "s": "time"}
_NUMBER = re.compile(r"^\s*[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
#: default search box: a factor of this either side of the start value
DEFAULT_FACTOR = 3.0


@dataclass(frozen=True)
class FreeParameter:
    """One parameter the fit adjusts.

    Attributes
    ----------
    name : str
        Field of ``SystemParameters`` (table ``plant``) or ``BenchParameters``
        (table ``bench``).
    table : str
        ``"plant"`` or ``"bench"``.
    start, low, high : float
        Start value and bounds (SI, ``0 < low <= start <= high``).
    unit : str
        SI unit.
    offset : float
        ``p + offset > 0`` is what the fit scales logarithmically (0 for the
        positive parameters; 1 for ``spool_lap``, which lives in (-1, 1)).
    """

    name: str
    table: str
    start: float
    low: float
    high: float
    unit: str
    offset: float = 0.0

    @property
    def signed(self) -> bool:
        """True for a parameter that may be negative (moved as ``log(p + offset)``)."""
        return self.offset != 0.0


def _parse_value(name: str, text: str, unit: str) -> float:
    kind = _KIND_OF_UNIT.get(unit)
    if kind is not None:
        return parse_quantity(text, kind, name=name)
    match = _NUMBER.match(text)
    rest = text[match.end():].replace(" ", "") if match else None
    if match is None or rest not in ("", unit.replace(" ", "")):
        raise ValueError(f"{name}: {text.strip()!r} is not a number in {unit}")
    value = float(match.group(0))
    if not math.isfinite(value):
        raise ValueError(f"{name}: {text.strip()!r} is not finite")
    return value


def parse_bounds(text: str) -> dict[str, tuple[float, float]]:
    """Parse ``'mt=10..100kg,beta_e=0.3GPa..1.5GPa'`` into SI bounds.

    A unit written only after the upper bound applies to both. Units are
    checked (``ehservo.core.units``) where the parameter's unit is one it
    knows (Pa, kg, N, m, rad/s, V); other parameters take a bare SI number or
    the number followed by its SI unit (``Ksv=0.003..0.01``).

    Examples
    --------
    >>> parse_bounds("mt=10..100kg, beta_e=300MPa..1.5GPa")
    {'mt': (10.0, 100.0), 'beta_e': (300000000.0, 1500000000.0)}
    """
    out: dict[str, tuple[float, float]] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, body = item.partition("=")
        name = name.strip()
        if not sep or ".." not in body:
            raise ValueError(f"bounds: malformed item {item!r}; write name=low..high with units, e.g. mt=10..100kg")
        if name not in UNITS:
            raise ValueError(f"bounds: {name}: not a parameter; known: {', '.join(sorted(UNITS))}")
        if name in out:
            raise ValueError(f"bounds: {name} given twice")
        lo_text, _, hi_text = body.partition("..")
        unit = UNITS[name]
        match = _NUMBER.match(hi_text)
        hi_unit = hi_text[match.end():].strip() if match else ""
        lo_match = _NUMBER.match(lo_text)
        if lo_match and not lo_text[lo_match.end():].strip() and hi_unit:
            # with a space: glued, a unit that starts with a digit would extend the number
            # ('0.2..1.5 1' read 0.21 as the lower bound, '5..500 1/s' failed as '51/s')
            lo_text = lo_text.strip() + " " + hi_unit
        low, high = _parse_value(name, lo_text, unit), _parse_value(name, hi_text, unit)
        if name in SIGNED:
            lo_lim, hi_lim = SIGNED[name]
            if not lo_lim < low < high < hi_lim:
                raise ValueError(f"bounds: {name}: need {lo_lim:g} < low < high < {hi_lim:g} "
                                 f"(got {low!r}..{high!r})")
        elif not 0.0 < low < high:
            raise ValueError(f"bounds: {name}: need 0 < low < high (got {low!r}..{high!r} {unit})")
        out[name] = (low, high)
    return out


def _table_of(plant: Plant, name: str) -> str:
    if name in PARAMETER_DOC:
        return "plant"
    if name in _BENCH_UNITS:
        if not isinstance(plant, BenchPlant):
            raise ValueError(f"free: {name} is a bench parameter; the plant {plant.name!r} has none")
        return "bench"
    raise ValueError(f"free: {name}: not a parameter; known: {', '.join(sorted(UNITS))}")


def free_parameters(plant: Plant, names: Sequence[str],
                    bounds: Mapping[str, tuple[float, float]] | None = None) -> list[FreeParameter]:
    """The free parameters ``names`` of ``plant``, started at the plant's values.

    Without bounds a parameter may move a factor ``DEFAULT_FACTOR`` either
    way; a start value outside given bounds (or 0) is replaced by the bounds'
    geometric mean. Raises ``ValueError`` naming the parameter.
    """
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise ValueError("free: name at least one parameter to fit")
    if len(set(names)) != len(names):
        raise ValueError("free: a parameter is named twice")
    bounds = dict(bounds or {})
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise ValueError(f"bounds: {', '.join(extra)} not among the free parameters")
    out = []
    for name in names:
        table = _table_of(plant, name)
        start = float(getattr(plant.params if table == "plant" else plant.bench, name))
        if name in SIGNED:
            offset = -SIGNED[name][0]
            low, high = bounds.get(name, SIGNED_DEFAULT_BOUNDS[name])
            if not low <= start <= high:
                start = math.sqrt((low + offset) * (high + offset)) - offset
            out.append(FreeParameter(name, table, start, low, high, UNITS[name], offset))
            continue
        if name in bounds:
            low, high = bounds[name]
            if not low <= start <= high:
                start = math.sqrt(low * high)
        else:
            if start <= 0.0:
                raise ValueError(f"free: {name} is 0 in the start plant; give --bounds with a positive range")
            low, high = start / DEFAULT_FACTOR, start * DEFAULT_FACTOR
        out.append(FreeParameter(name, table, start, low, high, UNITS[name]))
    return out


def apply_values(plant: Plant, free: Sequence[FreeParameter], values: Sequence[float]) -> Plant:
    """A copy of ``plant`` with the free parameters set to ``values`` (SI).

    When ``coulomb_force`` is free and ``static_force`` is not, the static
    friction keeps its ratio to the Coulomb friction (the bench requires
    ``static_force >= coulomb_force``).
    """
    plant_changes: dict[str, float] = {}
    bench_changes: dict[str, float] = {}
    for par, value in zip(free, values):
        (plant_changes if par.table == "plant" else bench_changes)[par.name] = float(value)
    new = replace(plant, params=plant.params.replace(**plant_changes)) if plant_changes else plant
    if bench_changes:
        bp: BenchParameters = plant.bench
        if "coulomb_force" in bench_changes and "static_force" not in bench_changes:
            ratio = bp.static_force / bp.coulomb_force if bp.coulomb_force > 0 else 1.0
            bench_changes["static_force"] = ratio * bench_changes["coulomb_force"]
        new = replace(new, bench=replace(bp, **bench_changes))
    return new


def parameter_names(plant: Plant) -> list[str]:
    """Every parameter of ``plant`` that can be free."""
    names = [f.name for f in fields(SystemParameters)]
    if isinstance(plant, BenchPlant):
        names += list(_BENCH_UNITS)
    return names
