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

A normal is truncated at ``NORMAL_TRUNCATION`` = 3 standard deviations (its inverse CDF
maps the unit interval onto mean +/- 3 sigma), so every distribution has a bounded
support. Every value of that support must be a valid parameter: the endpoints (and, for
several factors, the corners of the box they span) are checked at parse time by
constructing ``SystemParameters`` / ``BenchParameters`` with them, so the rules stay
those classes' own (``check_support``). ``mt=-5..10kg`` is refused with one message
naming the parameter and the rule, instead of becoming failed samples.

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
from ehservo.model.fields import BENCH_UNITS as _FIELD_BENCH_UNITS

__all__ = [
    "vary_items",
    "Factor",
    "UncertaintySpace",
    "parse_vary",
    "parse_factor",
    "uncertainty_table",
    "BENCH_UNITS",
    "FIELD_UNITS",
    "NORMAL_TRUNCATION",
    "check_support",
    "read_uncertainty_file",
    "split_files",
    "combined_space",
]

#: a normal factor is truncated at mean +/- this many standard deviations
NORMAL_TRUNCATION = 3.0

#: SI unit of every variable ``BenchParameters`` field (the one table: ``ehservo.model.fields``)
BENCH_UNITS: dict[str, str] = _FIELD_BENCH_UNITS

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
    unit : str
        The SI unit of a parameter outside ``FIELD_UNITS`` (an FMU's, target ``"fmu"``);
        empty for ehservo's own fields, whose unit is ``FIELD_UNITS``'.
    """

    name: str
    target: str
    dist: str
    a: float
    b: float
    text: str = ""
    unit: str = ""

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
        """Values at the unit-interval points ``u`` (the inverse CDF).

        A normal is truncated at ``mean +/- NORMAL_TRUNCATION sigma``: ``u`` is mapped
        onto ``[Phi(-3), Phi(3)]`` before the normal's inverse CDF (the inverse CDF of
        the truncated normal, ``scipy.stats.truncnorm``).
        """
        u = np.asarray(u, dtype=float)
        if self.dist == "uniform":
            return self.a + u * (self.b - self.a)
        from scipy.stats import norm

        lo, hi = norm.cdf(-NORMAL_TRUNCATION), norm.cdf(NORMAL_TRUNCATION)
        values = norm.ppf(lo + np.clip(u, 0.0, 1.0) * (hi - lo), loc=self.a, scale=self.b)
        return np.clip(values, *self.bounds)  # rounding at the ends stays inside the support

    @property
    def bounds(self) -> tuple[float, float]:
        """The support: the range, or mean +/- ``NORMAL_TRUNCATION`` sigma (also the range of
        sensitivity analysis)."""
        if self.dist == "uniform":
            return (self.a, self.b)
        return (self.a - NORMAL_TRUNCATION * self.b, self.a + NORMAL_TRUNCATION * self.b)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (SI)."""
        keys = ("low", "high") if self.dist == "uniform" else ("mean", "sigma")
        return {"name": self.name, "target": self.target, "dist": self.dist,
                keys[0]: self.a, keys[1]: self.b,
                "unit": self.unit or FIELD_UNITS.get(self.name, ("", ""))[1], "text": self.text}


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
        if any(f.target == "bench" for f in self.factors) and not isinstance(plant, BenchPlant):
            names = ", ".join(f.name for f in self.factors if f.target == "bench")
            raise ValueError(f"{names}: bench parameters need the bench plant")
        params, bench = self.changed(plant.params, getattr(plant, "bench", None), values)
        changes: dict[str, Any] = {}
        if params is not plant.params:
            changes["params"] = params
        if bench is not getattr(plant, "bench", None):
            changes["bench"] = bench
        return dataclasses.replace(plant, **changes) if changes else plant

    def changed(self, params: SystemParameters, bench: BenchParameters | None,
                values: Sequence[float]) -> tuple[SystemParameters, BenchParameters | None]:
        """The parameter objects with the factors set to ``values`` (the same objects when
        nothing of theirs varies); ``ValueError`` from their own validation if invalid.

        When ``coulomb_force`` varies and ``static_force`` does not, the static force
        follows at the nominal ratio (module docstring).
        """
        plant_changes: dict[str, float] = {}
        bench_changes: dict[str, float] = {}
        for f, v in zip(self.factors, values):
            (plant_changes if f.target == "plant" else bench_changes)[f.name] = float(v)
        if plant_changes:
            params = params.replace(**plant_changes)
        if bench_changes:
            if bench is None:
                raise ValueError(f"{', '.join(bench_changes)}: bench parameters need the bench plant")
            if "coulomb_force" in bench_changes and "static_force" not in bench_changes \
                    and bench.coulomb_force > 0:
                ratio = bench.static_force / bench.coulomb_force
                bench_changes["static_force"] = bench_changes["coulomb_force"] * ratio
            bench = dataclasses.replace(bench, **bench_changes)
        return params, bench

    def to_dict(self) -> list[dict[str, Any]]:
        """JSON form (SI)."""
        return [f.to_dict() for f in self.factors]

    def spec(self) -> str:
        """The items as typed, comma separated."""
        return ",".join(f.text for f in self.factors)


def vary_items(text: str, source: str, *, example: str = "mt=20..60kg") -> dict[str, str]:
    """The ``name=range`` items of a ``--vary`` text, by name (commas inside parentheses kept).

    Raises ``ValueError`` starting with ``source`` for a malformed item (quoting ``example``)
    or a name given twice.

    Examples
    --------
    >>> vary_items("mt=20..60kg, beta_e=normal(0.7GPa, 5%)", "--vary")
    {'mt': '20..60kg', 'beta_e': 'normal(0.7GPa, 5%)'}
    """
    items: dict[str, str] = {}
    for item in _split_items(text):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name or not value.strip():
            raise ValueError(f"{source}: malformed item {item!r}; write name=range, e.g. {example}")
        if name in items:
            raise ValueError(f"{source}: {name} given twice")
        items[name] = value.strip()
    return items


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


def _declared_value(name: str, text: str, unit: str, default_unit: str = "") -> float:
    """A value of a parameter declared outside ehservo (an FMU's) in its own unit ``unit``:
    a bare number or the number followed by exactly that unit."""
    match = _SPLIT_NUMBER.fullmatch(text)
    if match is None:
        raise ValueError(f"{name}: {text!r} is not a number")
    number, given = match.group(1), match.group(2) or default_unit
    if given and given != unit:
        raise ValueError(f"{name}: write the value as a bare number in {unit or 'its unit'}"
                         f"{f' or as {number}{unit}' if unit else ''} (got '{number}{given}')")
    return parse_quantity(number, "dimensionless", name=name)


def parse_factor(name: str, text: str, nominal: float, *, target: str | None = None, unit: str = "") -> Factor:
    """One item ``name=text`` of the grammar (module docstring), ``nominal`` its base value.

    ``target`` None: ``name`` is a field of ``FIELD_UNITS`` with its units. Any other target
    (``"fmu"``: an FMU's parameter, ``ehservo.robust.fmu``) takes the name as given, values as
    bare numbers in ``unit`` (or followed by exactly ``unit``), ranges and percentages as for
    the fields.
    """
    if target is None:
        if name not in FIELD_UNITS:
            flag = " (a switch, not a number)" if name in BENCH_FLAGS else ""
            raise ValueError(f"{name}: not a variable parameter{flag}; known: {', '.join(sorted(FIELD_UNITS))}")
        target = FIELD_UNITS[name][0]

        def value(t: str, default_unit: str = "") -> float:
            return _value(name, t, default_unit)
    else:
        def value(t: str, default_unit: str = "") -> float:
            return _declared_value(name, t, unit, default_unit)
    item = f"{name}={text}"
    pct = _PERCENT.fullmatch(text)
    if pct:
        rel = _percent(name, pct.group(1))
        if rel >= 1.0:
            raise ValueError(f"{name}: ±{pct.group(1)}% reaches zero; use a percentage below 100")
        lo, hi = sorted((nominal * (1.0 - rel), nominal * (1.0 + rel)))
        if lo == hi:
            raise ValueError(f"{name}: ±% of a zero nominal value is no range; give a..b")
        return Factor(name, target, "uniform", lo, hi, item, unit)
    normal = _NORMAL.fullmatch(text)
    if normal:
        args = [a.strip() for a in normal.group(1).split(",")]
        if len(args) == 1 and args[0].endswith("%"):
            mean, sigma_text = nominal, args[0]
        elif len(args) == 2:
            mean, sigma_text = value(args[0]), args[1]
        else:
            raise ValueError(f"{name}: write normal(MEAN, SIGMA), normal(MEAN, N%) or normal(N%) (got {text!r})")
        sigma = (_percent(name, sigma_text[:-1]) * abs(mean) if sigma_text.endswith("%")
                 else value(sigma_text))
        return Factor(name, target, "normal", mean, sigma, item, unit)
    if ".." in text:
        left, _, right = text.partition("..")
        right_match = _SPLIT_NUMBER.fullmatch(right)
        right_unit = right_match.group(2) if right_match else ""
        return Factor(name, target, "uniform", value(left, right_unit), value(right), item, unit)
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
    space = UncertaintySpace(tuple(factors))
    check_support(space, params, bench, source=source)
    return space


#: up to this many factors every corner of their box is checked (2**12 constructions, ~20 ms)
_MAX_CORNER_FACTORS = 12


def _si(name: str, value: float) -> str:
    unit = FIELD_UNITS[name][1]
    return f"{value:.6g}" + ("" if unit == "1" else f" {unit}")


def check_support(space: UncertaintySpace, params: SystemParameters, bench: BenchParameters | None = None,
                  *, source: str = "--vary") -> None:
    """Refuse a space whose support holds invalid parameter values (``ValueError``, one line).

    Each factor's support endpoints (``Factor.bounds``) are set, the others at their
    nominal values, by constructing the parameter objects (``UncertaintySpace.changed``):
    the rules are ``SystemParameters`` / ``BenchParameters``' own validation. The
    message names the item, the endpoint and the rule broken. Then, for up to
    ``_MAX_CORNER_FACTORS`` factors, every corner of the box the supports span is
    checked the same way (rules that couple two fields, e.g. ``static_force >=
    coulomb_force``). The rules of these classes are intervals in each field, so a
    valid box is valid inside.
    """
    for f in space.factors:
        one = UncertaintySpace((f,))
        for end in f.bounds:
            try:
                one.changed(params, bench, [end])
            except ValueError as exc:
                what = "support (mean ± 3 sigma)" if f.dist == "normal" else "range"
                raise ValueError(
                    f"{source}: {f.text or f.name}: its {what} {_si(f.name, f.bounds[0])}..{_si(f.name, f.bounds[1])} "
                    f"reaches {_si(f.name, end)}, an invalid value ({exc})") from None
    if 1 < space.dim <= _MAX_CORNER_FACTORS:
        import itertools

        for corner in itertools.product(*(f.bounds for f in space.factors)):
            try:
                space.changed(params, bench, corner)
            except ValueError as exc:
                at = ", ".join(f"{f.name}={_si(f.name, v)}" for f, v in zip(space.factors, corner))
                raise ValueError(f"{source}: the combination {at} is invalid ({exc}); "
                                 f"narrow the ranges") from None


def split_files(text: str) -> tuple[list[str], str]:
    """The ``@FILE`` items of a ``--vary`` text and the other items (comma separated again).

    Examples
    --------
    >>> split_files("@u.toml,mt=20..60kg,Bp=normal(400N s/m, 10%)")
    (['u.toml'], 'mt=20..60kg,Bp=normal(400N s/m, 10%)')
    """
    files, rest = [], []
    for item in _split_items(text):
        if item.startswith("@"):
            files.append(item[1:].strip())
        else:
            rest.append(item)
    return files, ",".join(rest)


def combined_space(params: SystemParameters, bench: BenchParameters | None = None, *,
                   table: Mapping[str, Any] | None = None, table_source: str = "[uncertainty]",
                   file: Any = None, vary: str | None = None, vary_source: str = "--vary") -> UncertaintySpace:
    """The uncertainty of a command from its three sources, lowest precedence first.

    1. ``table``: the ``[uncertainty]`` table of the parameter file (``--params``);
    2. ``file``: an uncertainty file (``--uncertainty FILE``, or an ``@FILE`` item of
       ``--vary``: the same thing), a TOML file holding one ``[uncertainty]`` table;
    3. ``vary``: the ``name=range`` items of ``--vary`` (after its ``@FILE`` item).

    A source replaces the lower ones' factor of the same parameter and adds the others
    (the more explicit wins); within ``--vary`` a parameter named twice is an error, and
    so is a second uncertainty file. The merged space's support is checked once more
    (``check_support``), for the couplings between parameters of different sources.
    """
    space = uncertainty_table(table, params, bench, source=table_source)
    files, items = split_files(vary) if vary else ([], "")
    if file is not None:
        files = [str(file)] + files
    if len(files) > 1:
        raise ValueError(f"{vary_source}: one uncertainty file only (got {', '.join(files)}: --uncertainty and "
                         f"--vary @FILE name the same thing)")
    if files:
        space = space.merged(uncertainty_table(read_uncertainty_file(files[0]), params, bench,
                                               source=f"{files[0]} [uncertainty]"))
    if items:
        space = space.merged(parse_vary(items, params, bench, source=vary_source))
    check_support(space, params, bench, source=vary_source if items or files else table_source)
    return space


def read_uncertainty_file(path) -> dict[str, Any]:
    """The raw ``[uncertainty]`` table of a TOML file holding only that table
    (``ehservo robustness --uncertainty FILE``, ``ehservo tune --vary @FILE``).

    Raises ``ValueError`` naming the file when it cannot be read, has no
    ``[uncertainty]`` table or holds other tables (a plant is given with
    ``--params``, not here: its values would otherwise be silently ignored).
    """
    from pathlib import Path

    from ehservo.core.toml import read_toml

    path = Path(path)
    data = read_toml(path)
    if "uncertainty" not in data or not isinstance(data["uncertainty"], Mapping):
        raise ValueError(f"{path}: has no [uncertainty] table")
    others = sorted(set(data) - {"uncertainty"})
    if others:
        raise ValueError(f"{path}: holds [{'], ['.join(others)}] besides [uncertainty]; only the [uncertainty] "
                         f"table is read here (give a plant with --params)")
    return dict(data["uncertainty"])


def parse_vary(text: str, params: SystemParameters, bench: BenchParameters | None = None,
               *, source: str = "--vary") -> UncertaintySpace:
    """Parse a ``--vary`` string against the base parameters (nominal values).

    Raises ``ValueError`` starting with ``source`` and naming the parameter.
    """
    items = vary_items(text, source)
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
