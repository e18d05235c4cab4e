"""Parameter uncertainty as data: the ``--vary`` grammar and the ``[uncertainty]`` table.

Any field of ``SystemParameters`` (Table 1) or, on the bench, of
``BenchParameters`` (the switch flags excepted) can be made uncertain. One item
per parameter, comma separated::

    beta_e=±30%                 uniform on nominal * (1 - 0.3, 1 + 0.3) (also +-30%)
    mt=20..60kg                 uniform on [20 kg, 60 kg] (a unit on the left is optional)
    Ps=4MPa..6MPa               uniform on [4 MPa, 6 MPa]
    coulomb_force=normal(150N, 30N)   normal, mean 150 N, standard deviation 30 N
    Bp=normal(400N s/m, 10%)    normal, sigma 10 % of the mean
    Kc=normal(20%)              normal around the nominal value, sigma 20 % of it

"nominal" is the value of the base plant (Table 1, or ``--params``). Values
carry their unit as everywhere in ehservo (``core/units.py``): pressures in
Pa/kPa/MPa/GPa/bar, masses in kg/g, lengths, forces, voltages, angular
frequencies with their kinds; parameters whose unit is compound (``Ap`` m^2,
``Ksv`` m^3/(s A) ...) are written in that SI unit exactly as
``PARAMETER_DOC`` spells it (``Ap=0.9e-3..1.1e-3m^2``) or as a percentage.
Dimensionless ones (``xi_sv``, ``spool_max`` ...) take bare numbers.

A parameter file holds the same items as strings in an ``[uncertainty]``
table (``beta_e = "±30%"``); ``--vary`` items override the file's.

Coupling: the bench requires ``static_force >= coulomb_force``. When
``coulomb_force`` varies and ``static_force`` does not, the static force
follows at the nominal ratio ``Fs / Fc`` (docs/equations.md §8: 1.2-1.5), so the issue's
``coulomb_force=50..250N`` is a valid range rather than mostly invalid draws.

Examples
--------
>>> from ehservo.model.parameters import SystemParameters
>>> space = parse_vary("beta_e=±30%,mt=20..60kg", SystemParameters())
>>> space.names
('beta_e', 'mt')
>>> [round(f.a, 6) for f in space.factors], [round(f.b, 6) for f in space.factors]
([490000000.0, 20.0], [910000000.0, 60.0])
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ehservo.core.units import parse_quantity
from ehservo.model.base import Plant
from ehservo.model.bench import BenchPlant
from ehservo.model.bench_parameters import BENCH_FLAGS, BenchParameters
from ehservo.model.parameters import PARAMETER_DOC, SystemParameters

__all__ = [
    "Factor",
    "UncertaintySpace",
    "parse_vary",
    "parse_factor",
    "uncertainty_table",
    "BENCH_UNITS",
    "FIELD_UNITS",
]

#: SI unit of every variable ``BenchParameters`` field
BENCH_UNITS: dict[str, str] = {
    "rated_current": "A",
    "spool_max": "1",
    "dead_volume": "m^3",
    "transition_pressure": "Pa",
    "external_leakage_fraction": "1",
    "coulomb_force": "N",
    "static_force": "N",
    "stribeck_velocity": "m/s",
    "smoothing_velocity": "m/s",
    "spool_lap": "1",
    "friction_asymmetry": "1",
    "air_fraction": "1",
    "polytropic_index": "1",
    "atmospheric_pressure": "Pa",
    "dead_volume_ratio": "1",
    "supply_drop": "Pa",
    "supply_time_constant": "s",
}

#: field name -> (target, SI unit); target "plant" (SystemParameters) or "bench"
FIELD_UNITS: dict[str, tuple[str, str]] = {
    **{name: ("plant", doc[0]) for name, doc in PARAMETER_DOC.items()},
    **{name: ("bench", unit) for name, unit in BENCH_UNITS.items()},
}

# SI unit -> quantity kind of core/units.py (other units: written exactly in SI)
_KIND_OF_UNIT = {
    "Pa": "pressure", "kg": "mass", "m": "length", "N": "force", "V": "voltage",
    "rad/s": "angular_frequency", "1": "dimensionless", "s": "time",
}
_SPLIT_NUMBER = re.compile(r"\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*$")
_PERCENT = re.compile(r"\s*(?:±|\+-|\+/-)\s*(\S+?)\s*%\s*$")
_NORMAL = re.compile(r"\s*normal\s*\((.*)\)\s*$", re.IGNORECASE)


@dataclass(frozen=True)
class Factor:
    """One uncertain parameter.

    Attributes
    ----------
    name : str
        Field of ``SystemParameters`` or ``BenchParameters``.
    target : {"plant", "bench"}
        Which of the two dataclasses holds it.
    dist : {"uniform", "normal"}
        Distribution.
    a, b : float
        Uniform: lower and upper bound (SI, ``a < b``); normal: mean and
        standard deviation (SI, ``b > 0``).
    text : str
        The item as typed (for reports).
    """

    name: str
    target: str
    dist: str
    a: float
    b: float
    text: str = ""

    def __post_init__(self) -> None:
        if self.dist not in ("uniform", "normal"):
            raise ValueError(f"{self.name}: distribution must be uniform or normal (got {self.dist!r})")
        for attr in ("a", "b"):
            value = float(getattr(self, attr))
            if not math.isfinite(value):
                raise ValueError(f"{self.name}: bounds must be finite (got {value!r})")
            object.__setattr__(self, attr, value)
        if self.dist == "uniform" and not self.a < self.b:
            raise ValueError(f"{self.name}: the range a..b needs a < b (got {self.a!r}..{self.b!r})")
        if self.dist == "normal" and not self.b > 0:
            raise ValueError(f"{self.name}: sigma must be > 0 (got {self.b!r})")

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Values at the unit-interval points ``u`` (the inverse CDF)."""
        u = np.asarray(u, dtype=float)
        if self.dist == "uniform":
            return self.a + u * (self.b - self.a)
        from scipy.stats import norm

        return norm.ppf(np.clip(u, 1e-12, 1.0 - 1e-12), loc=self.a, scale=self.b)

    @property
    def bounds(self) -> tuple[float, float]:
        """Range for sensitivity analysis: the bounds, or mean +/- 3 sigma."""
        if self.dist == "uniform":
            return (self.a, self.b)
        return (self.a - 3.0 * self.b, self.a + 3.0 * self.b)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (SI)."""
        keys = ("low", "high") if self.dist == "uniform" else ("mean", "sigma")
        return {"name": self.name, "target": self.target, "dist": self.dist,
                keys[0]: self.a, keys[1]: self.b, "unit": FIELD_UNITS[self.name][1], "text": self.text}


@dataclass(frozen=True)
class UncertaintySpace:
    """The uncertain parameters of a study, in column order."""

    factors: tuple[Factor, ...]

    def __post_init__(self) -> None:
        names = [f.name for f in self.factors]
        if len(set(names)) != len(names):
            raise ValueError(f"uncertainty: a parameter is given twice ({names})")
        object.__setattr__(self, "factors", tuple(self.factors))

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, in column order."""
        return tuple(f.name for f in self.factors)

    @property
    def dim(self) -> int:
        """Number of uncertain parameters."""
        return len(self.factors)

    def ppf(self, unit: np.ndarray) -> np.ndarray:
        """Parameter values (SI), shape ``(n, dim)``, of unit-cube points of shape ``(n, dim)``."""
        unit = np.atleast_2d(np.asarray(unit, dtype=float))
        if unit.shape[1] != self.dim:
            raise ValueError(f"unit: needs {self.dim} columns (got {unit.shape[1]})")
        return np.column_stack([f.ppf(unit[:, j]) for j, f in enumerate(self.factors)]) \
            if self.dim else np.zeros((unit.shape[0], 0))

    def merged(self, other: "UncertaintySpace") -> "UncertaintySpace":
        """This space with ``other``'s factors replacing or added to its own."""
        mine = {f.name: f for f in self.factors}
        mine.update({f.name: f for f in other.factors})
        return UncertaintySpace(tuple(mine.values()))

    def apply(self, plant: Plant, values: Sequence[float]) -> Plant:
        """``plant`` with the parameters set to ``values``; ``ValueError`` if invalid."""
        plant_changes: dict[str, float] = {}
        bench_changes: dict[str, float] = {}
        for f, v in zip(self.factors, values):
            (plant_changes if f.target == "plant" else bench_changes)[f.name] = float(v)
        changes: dict[str, Any] = {}
        if plant_changes:
            changes["params"] = plant.params.replace(**plant_changes)
        if bench_changes:
            if not isinstance(plant, BenchPlant):
                raise ValueError(f"{', '.join(bench_changes)}: bench parameters need the bench plant")
            base = plant.bench
            if "coulomb_force" in bench_changes and "static_force" not in bench_changes \
                    and base.coulomb_force > 0:
                ratio = base.static_force / base.coulomb_force
                bench_changes["static_force"] = bench_changes["coulomb_force"] * ratio
            changes["bench"] = dataclasses.replace(base, **bench_changes)
        return dataclasses.replace(plant, **changes) if changes else plant

    def to_dict(self) -> list[dict[str, Any]]:
        """JSON form (SI)."""
        return [f.to_dict() for f in self.factors]

    def spec(self) -> str:
        """The items as typed, comma separated."""
        return ",".join(f.text for f in self.factors)


def _split_items(text: str) -> list[str]:
    """Split at commas outside parentheses."""
    items, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [item.strip() for item in items if item.strip()]


def _value(name: str, text: str, default_unit: str = "") -> float:
    """A value of parameter ``name`` typed with its unit (SI float)."""
    unit_si = FIELD_UNITS[name][1]
    match = _SPLIT_NUMBER.fullmatch(text)
    if match is None:
        raise ValueError(f"{name}: {text!r} is not a number with a unit")
    number, unit = match.group(1), match.group(2) or default_unit
    kind = _KIND_OF_UNIT.get(unit_si)
    if kind is not None:
        return parse_quantity(f"{number}{unit}" if kind != "dimensionless" else number + unit,
                              kind, name=name)
    if unit != unit_si:
        raise ValueError(f"{name}: write the value in {unit_si} (SI), e.g. {number}{unit_si}, "
                         f"or as a percentage (got {number + unit!r})")
    return parse_quantity(number, "dimensionless", name=name)


def _percent(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{name}: {text!r}% is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: the percentage must be > 0 (got {text}%)")
    return value / 100.0


def parse_factor(name: str, text: str, nominal: float) -> Factor:
    """One item ``name=text`` of the grammar (module docstring), ``nominal`` its base value."""
    if name not in FIELD_UNITS:
        flag = " (a switch, not a number)" if name in BENCH_FLAGS else ""
        raise ValueError(f"{name}: not a variable parameter{flag}; known: {', '.join(sorted(FIELD_UNITS))}")
    target = FIELD_UNITS[name][0]
    item = f"{name}={text}"
    pct = _PERCENT.fullmatch(text)
    if pct:
        rel = _percent(name, pct.group(1))
        if rel >= 1.0:
            raise ValueError(f"{name}: ±{pct.group(1)}% reaches zero; use a percentage below 100")
        lo, hi = sorted((nominal * (1.0 - rel), nominal * (1.0 + rel)))
        if lo == hi:
            raise ValueError(f"{name}: ±% of a zero nominal value is no range; give a..b")
        return Factor(name, target, "uniform", lo, hi, item)
    normal = _NORMAL.fullmatch(text)
    if normal:
        args = [a.strip() for a in normal.group(1).split(",")]
        if len(args) == 1 and args[0].endswith("%"):
            mean, sigma_text = nominal, args[0]
        elif len(args) == 2:
            mean, sigma_text = _value(name, args[0]), args[1]
        else:
            raise ValueError(f"{name}: write normal(MEAN, SIGMA), normal(MEAN, N%) or normal(N%) (got {text!r})")
        sigma = (_percent(name, sigma_text[:-1]) * abs(mean) if sigma_text.endswith("%")
                 else _value(name, sigma_text))
        return Factor(name, target, "normal", mean, sigma, item)
    if ".." in text:
        left, _, right = text.partition("..")
        right_match = _SPLIT_NUMBER.fullmatch(right)
        unit = right_match.group(2) if right_match else ""
        return Factor(name, target, "uniform", _value(name, left, unit), _value(name, right), item)
    raise ValueError(f"{name}: {text!r} is not a range; write ±N%, A..B with units, "
                     f"normal(MEAN, SIGMA) or normal(N%)")


def _nominal(name: str, params: SystemParameters, bench: BenchParameters | None) -> float:
    if FIELD_UNITS[name][0] == "plant":
        return getattr(params, name)
    if bench is None:
        raise ValueError(f"{name}: is a bench parameter; it needs --plant bench")
    return getattr(bench, name)


def _space(items: Mapping[str, str], params: SystemParameters, bench: BenchParameters | None,
           source: str) -> UncertaintySpace:
    factors = []
    for name, text in items.items():
        if not isinstance(text, str):
            raise ValueError(f"{source}: {name}: must be a string such as \"±30%\" (got {text!r})")
        try:
            nominal = _nominal(name, params, bench) if name in FIELD_UNITS else math.nan
            factors.append(parse_factor(name, text, nominal))
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
    return UncertaintySpace(tuple(factors))


def parse_vary(text: str, params: SystemParameters, bench: BenchParameters | None = None,
               *, source: str = "--vary") -> UncertaintySpace:
    """Parse a ``--vary`` string against the base parameters (nominal values).

    Raises ``ValueError`` starting with ``source`` and naming the parameter.
    """
    items: dict[str, str] = {}
    for item in _split_items(text):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name or not value.strip():
            raise ValueError(f"{source}: malformed item {item!r}; write name=range, e.g. mt=20..60kg")
        if name in items:
            raise ValueError(f"{source}: {name} given twice")
        items[name] = value.strip()
    if not items:
        raise ValueError(f"{source}: no parameter given")
    return _space(items, params, bench, source)


def uncertainty_table(table: Mapping[str, Any] | None, params: SystemParameters,
                      bench: BenchParameters | None = None, *, source: str = "[uncertainty]") -> UncertaintySpace:
    """The space of an ``[uncertainty]`` table (``read_params_file(...)["uncertainty"]``; None: empty)."""
    if table is None:
        return UncertaintySpace(())
    if not isinstance(table, Mapping):
        raise ValueError(f"{source}: must be a table")
    return _space(table, params, bench, source)
