"""Parsing and formatting of user-typed physical quantities.

Everything inside ehservo is SI (docs/equations.md §1). Units appear only where a
human types or reads a number: command-line options, scenario files, reference
specs such as ``step:final=20mm``. This module turns such text into SI floats
and back.

Rules
-----
* A length, time, angle or angular frequency typed **without a unit is
  rejected**: ``20`` could mean 20 mm or 20 m.
* Whitespace between number and unit is allowed; scientific notation is
  allowed (``2e-2m``).
* Decimal prefixes (``mm``, ``ms``, ``kN`` ...) are applied exactly, in decimal,
  before the single rounding to float: ``"20mm"`` gives the same float as
  ``"0.02m"``.
* Angular frequencies and angles accept a ``pi`` factor: ``0.4pi``,
  ``0.4*pi``, ``0.4pi rad/s``, ``pi``. A pi factor with no unit implies rad/s
  (or rad for an angle).
* Non-finite values (``nan``, ``inf``, overflow) are rejected.

:func:`format_quantity` writes the canonical form (``repr`` of the float plus
the SI unit), which :func:`parse_quantity` reads back bit-exactly.

Examples
--------
>>> parse_quantity("20mm", "length")
0.02
>>> parse_quantity("5 ms", "time")
0.005
>>> parse_quantity("0.5Hz", "angular_frequency") == math.pi
True
>>> parse_quantity("20", "length", name="amp")
Traceback (most recent call last):
...
ValueError: amp: '20' has no unit; write e.g. 20mm or 0.02m
>>> format_quantity(0.02, "length")
'0.02m'
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass
from decimal import Context, Decimal, InvalidOperation
from types import MappingProxyType
from typing import Mapping

__all__ = [
    "KINDS",
    "SI_UNIT_KINDS",
    "accepted_units",
    "format_quantity",
    "parse_field_value",
    "parse_quantity",
    "parse_time_option",
    "with_units",
]


@dataclass(frozen=True)
class _Unit:
    """A unit: SI value = float(number * 10**exp10) * factor."""

    exp10: int = 0
    factor: float = 1.0


# Units per kind, in the order they are listed in error messages.  The first
# unit is the canonical SI unit used by ``format_quantity`` ("" = bare number).
_UNITS: Mapping[str, Mapping[str, _Unit]] = MappingProxyType(
    {
        "length": MappingProxyType(
            {
                "m": _Unit(0),
                "cm": _Unit(-2),
                "mm": _Unit(-3),
                "um": _Unit(-6),
                "\u00b5m": _Unit(-6),  # micro sign
                "\u03bcm": _Unit(-6),  # Greek small letter mu
            }
        ),
        "time": MappingProxyType(
            {
                "s": _Unit(0),
                "ms": _Unit(-3),
                "us": _Unit(-6),
                "\u00b5s": _Unit(-6),
                "\u03bcs": _Unit(-6),
            }
        ),
        "angular_frequency": MappingProxyType(
            {"rad/s": _Unit(0), "Hz": _Unit(0, 2.0 * math.pi)}
        ),
        "angle": MappingProxyType({"rad": _Unit(0), "deg": _Unit(0, math.pi / 180.0)}),
        "force": MappingProxyType({"N": _Unit(0), "kN": _Unit(3)}),
        "voltage": MappingProxyType({"V": _Unit(0), "mV": _Unit(-3)}),
        "pressure": MappingProxyType(
            {"Pa": _Unit(0), "kPa": _Unit(3), "MPa": _Unit(6), "GPa": _Unit(9), "bar": _Unit(5)}
        ),
        "mass": MappingProxyType({"kg": _Unit(0), "g": _Unit(-3)}),
        "dimensionless": MappingProxyType({"": _Unit(0)}),
    }
)

#: The quantity kinds understood by :func:`parse_quantity`.
KINDS: tuple[str, ...] = tuple(_UNITS)

# Kinds that accept a ``pi`` factor, with the unit the factor implies.
_PI_UNIT: Mapping[str, str] = MappingProxyType(
    {"angular_frequency": "rad/s", "angle": "rad"}
)

# Example shown when a number is typed without its unit.
_EXAMPLES: Mapping[str, str] = MappingProxyType(
    {
        "length": "20mm or 0.02m",
        "time": "5ms or 1s",
        "angular_frequency": "0.4pi, 1.2566rad/s or 0.2Hz",
        "angle": "0.5pi, 1.5708rad or 90deg",
        "force": "2kN or 2000N",
        "voltage": "10V or 500mV",
        "pressure": "5MPa or 50bar",
        "mass": "25kg",
    }
)

_NUMBER = re.compile(
    r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan)",
    re.IGNORECASE,
)
_PI = re.compile(r"(\*\s*)?(pi|\u03c0)")
_BARE_NUMBER = re.compile(rf"\s*{_NUMBER.pattern}\s*", re.IGNORECASE)

# Enough precision that scaling by a power of ten never rounds.
_EXACT = Context(prec=1000, Emin=-10**6, Emax=10**6)


def accepted_units(kind: str) -> tuple[str, ...]:
    """Return the unit symbols accepted for `kind`.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.

    Returns
    -------
    tuple of str
        Unit symbols; the first is the SI unit. ``("",)`` for
        ``"dimensionless"``.

    Examples
    --------
    >>> accepted_units("time")
    ('s', 'ms', 'us', 'µs', 'μs')
    """
    return tuple(_units_of(kind))


def parse_quantity(text: str, kind: str, *, name: str = "value") -> float:
    """Parse a number with its unit and return the value in SI units.

    Parameters
    ----------
    text : str
        The typed quantity, e.g. ``"20mm"``, ``"2e-2 m"``, ``"0.4pi"``.
    kind : str
        One of :data:`KINDS`: ``"length"`` (m, cm, mm, um/µm), ``"time"``
        (s, ms, us/µs), ``"angular_frequency"`` (rad/s, Hz, pi factor),
        ``"angle"`` (rad, deg, pi factor), ``"force"`` (N, kN), ``"voltage"``
        (V, mV), ``"pressure"`` (Pa, kPa, MPa, GPa, bar), ``"mass"`` (kg, g)
        or ``"dimensionless"`` (a bare number only).
    name : str, optional
        Name of the option or key being parsed; it starts every error message.

    Returns
    -------
    float
        The value in SI units (m, s, rad/s, rad, N, V, Pa, kg).

    Raises
    ------
    ValueError
        On a missing number, a missing unit (except for dimensionless), an
        unknown unit, a misplaced pi factor, or a non-finite value.
    TypeError
        If `text` is not a string.

    Examples
    --------
    >>> parse_quantity("2e-2m", "length")
    0.02
    >>> parse_quantity("250 um", "length")
    0.00025
    >>> parse_quantity("0.4pi", "angular_frequency") == 0.4 * math.pi
    True
    >>> parse_quantity("0.4*pi rad/s", "angular_frequency") == 0.4 * math.pi
    True
    >>> parse_quantity("90deg", "angle") == math.pi / 2
    True
    >>> parse_quantity("2kN", "force")
    2000.0
    >>> parse_quantity("3", "dimensionless")
    3.0
    >>> parse_quantity("20 in", "length", name="amp")
    Traceback (most recent call last):
    ...
    ValueError: amp: unknown length unit 'in' in '20 in'; accepted units: m, cm, mm, um, µm, μm
    """
    units = _units_of(kind)
    if not isinstance(text, str):
        raise TypeError(f"{name}: expected a string, got {type(text).__name__}")
    stripped = text.strip()
    if not stripped:
        raise ValueError(f"{name}: empty {_kind_label(kind)}; write e.g. {_example(kind)}")

    number_match = _NUMBER.match(stripped)
    number_text = number_match.group(0) if number_match else ""
    rest = stripped[len(number_text):].lstrip()
    sign = ""
    if not number_text and rest[:1] in ("+", "-"):
        # a signed bare pi factor: "-pi", "+ pi"
        unsigned = rest[1:].lstrip()
        signed_pi = _PI.match(unsigned)
        if signed_pi is not None and not signed_pi.group(1):
            sign, rest = rest[0], unsigned

    pi_match = _PI.match(rest)
    has_pi = pi_match is not None
    if has_pi:
        if pi_match.group(1) and not number_text:
            raise ValueError(f"{name}: {text!r} has '*' but no number before 'pi'")
        rest = rest[pi_match.end():].lstrip()
    unit = rest

    if not number_text and not has_pi:
        raise ValueError(
            f"{name}: {text!r} does not start with a number; write e.g. {_example(kind)}"
        )
    if has_pi and kind not in _PI_UNIT:
        raise ValueError(
            f"{name}: {text!r}: a pi factor is only allowed for an angle or an "
            f"angular frequency, not a {_kind_label(kind)}"
        )
    if has_pi and unit == "":
        unit = _PI_UNIT[kind]
    if has_pi and unit != _PI_UNIT[kind]:
        raise ValueError(
            f"{name}: {text!r}: a pi factor goes only with {_PI_UNIT[kind]!r}, "
            f"not {unit!r}"
        )

    if unit == "" and kind != "dimensionless":
        raise ValueError(f"{name}: {text!r} has no unit; write e.g. {_example(kind)}")
    if unit not in units:
        if kind == "dimensionless":
            raise ValueError(
                f"{name}: {text!r} must be a bare number (dimensionless), "
                f"found {unit!r} after the number"
            )
        raise ValueError(
            f"{name}: unknown {_kind_label(kind)} unit {unit!r} in {text!r}; "
            f"accepted units: {', '.join(units)}"
        )

    spec = units[unit]
    number = _decimal(number_text or sign + "1", text=text, name=name)
    if not number.is_finite():
        raise ValueError(f"{name}: {text!r} is not finite; a finite number is required")
    try:
        value = float(number.scaleb(spec.exp10, context=_EXACT)) * spec.factor
    except ArithmeticError:  # decimal overflow of an absurd exponent
        value = math.inf
    if has_pi:
        value *= math.pi
    if not math.isfinite(value):
        raise ValueError(
            f"{name}: {text!r} overflows to {value}; a finite number is required"
        )
    return value


def format_quantity(value: float, kind: str) -> str:
    """Write `value` (SI) as the canonical string of its kind.

    The number is the shortest repr that round-trips (``repr(float)``) with a
    trailing ``.0`` dropped, followed by the SI unit, so that
    ``parse_quantity(format_quantity(v, kind), kind)`` returns exactly `v`.

    Parameters
    ----------
    value : float
        Finite value in SI units.
    kind : str
        One of :data:`KINDS`.

    Returns
    -------
    str
        E.g. ``"0.02m"``, ``"1s"``, ``"1.2566370614359172rad/s"``, ``"4"``.

    Raises
    ------
    ValueError
        If `value` is not a finite real number or `kind` is unknown.

    Examples
    --------
    >>> format_quantity(0.02, "length")
    '0.02m'
    >>> format_quantity(1.0, "time")
    '1s'
    >>> format_quantity(0.4 * math.pi, "angular_frequency")
    '1.2566370614359172rad/s'
    >>> format_quantity(1e-05, "time")
    '1e-05s'
    >>> format_quantity(4.0, "dimensionless")
    '4'
    """
    si_unit = next(iter(_units_of(kind)))
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"value: expected a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"value: {number!r} is not finite; a finite number is required")
    text = repr(number)
    if text.endswith(".0"):
        text = text[:-2]
    return text + si_unit


def parse_time_option(text: str, *, name: str = "time") -> float:
    """Parse a CLI time option whose name already says seconds.

    For options such as ``--duration 10`` or ``--ts 1ms`` a bare number means
    seconds (the option's documented unit), and an explicit unit is honoured.

    Parameters
    ----------
    text : str
        The typed value, e.g. ``"10"``, ``"1ms"``, ``"2.5 s"``.
    name : str, optional
        Option name used in error messages, e.g. ``"--ts"``.

    Returns
    -------
    float
        The time in seconds, finite and > 0.

    Raises
    ------
    ValueError
        If the text does not parse, or the value is not finite and > 0.

    Examples
    --------
    >>> parse_time_option("10")
    10.0
    >>> parse_time_option("1ms", name="--ts")
    0.001
    >>> parse_time_option("0", name="--duration")
    Traceback (most recent call last):
    ...
    ValueError: --duration: must be > 0 s, got '0'
    """
    if not isinstance(text, str):
        raise TypeError(f"{name}: expected a string, got {type(text).__name__}")
    if _BARE_NUMBER.fullmatch(text):
        number = _decimal(text.strip(), text=text, name=name)
        if not number.is_finite():
            raise ValueError(f"{name}: {text!r} is not finite; a finite time is required")
        value = float(number)
        if not math.isfinite(value):
            raise ValueError(f"{name}: {text!r} overflows; a finite time is required")
    else:
        value = parse_quantity(text, "time", name=name)
    if not value > 0.0:
        raise ValueError(f"{name}: must be > 0 s, got {text!r}")
    return value


def _units_of(kind: str) -> Mapping[str, _Unit]:
    """Return the unit table of `kind` or raise naming the accepted kinds."""
    try:
        return _UNITS[kind]
    except (KeyError, TypeError):
        raise ValueError(
            f"kind: unknown quantity kind {kind!r}; accepted: {', '.join(KINDS)}"
        ) from None


def _kind_label(kind: str) -> str:
    """Human-readable kind, e.g. 'angular frequency'."""
    return kind.replace("_", " ")


def _example(kind: str) -> str:
    """Example text for error messages."""
    return _EXAMPLES.get(kind, "3")


def _decimal(number_text: str, *, text: str, name: str) -> Decimal:
    """Exact decimal value of a number already matched by ``_NUMBER``."""
    try:
        return Decimal(number_text)
    except InvalidOperation:  # pragma: no cover - the regex admits only valid numbers
        raise ValueError(f"{name}: {text!r} is not a number") from None


# --------------------------------------------------------------------------- values of named fields
#: SI unit of a field -> the quantity kind whose units it accepts (``parse_quantity``); a field
#: with another SI unit (``m^2``, ``m^3/(s Pa)`` ...) is written as a bare number or in exactly
#: that unit (``"0.001 m^2"``)
SI_UNIT_KINDS: Mapping[str, str] = MappingProxyType({
    "Pa": "pressure", "kg": "mass", "m": "length", "N": "force", "V": "voltage",
    "rad/s": "angular_frequency", "s": "time", "rad": "angle",
})

_SPLIT_VALUE = re.compile(r"\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*$")


def parse_field_value(value: object, si_unit: str, *, name: str = "value") -> object:
    """A field value from a parameter file or option: a number is SI as it stands, text carries a unit.

    One rule for the command line and the files: ``mt = 30`` and ``mt = "30kg"``
    are the same 30 kg, ``Ps = "5MPa"`` is 5e6 Pa; text without a unit, or with
    a unit of another kind, is refused. Values that are neither numbers nor
    text (``true``) are returned unchanged for the field's own check.

    Examples
    --------
    >>> parse_field_value("30kg", "kg", name="mt"), parse_field_value("5MPa", "Pa", name="Ps")
    (30.0, 5000000.0)
    >>> parse_field_value(25, "kg"), parse_field_value("0.001 m^2", "m^2", name="Ap")
    (25, 0.001)
    >>> parse_field_value("30", "kg", name="mt")
    Traceback (most recent call last):
    ...
    ValueError: mt: '30' has no unit; write e.g. 25kg (or a bare number, in kg)
    """
    if not isinstance(value, str):
        return value
    kind = SI_UNIT_KINDS.get(si_unit)
    match = _SPLIT_VALUE.fullmatch(value)
    if kind is not None:
        if match is not None and not match.group(2):
            raise ValueError(f"{name}: {value!r} has no unit; write e.g. {_EXAMPLES.get(kind, si_unit)} "
                             f"(or a bare number, in {si_unit})")
        return parse_quantity(value, kind, name=name)
    if match is None or match.group(2).replace(" ", "") != si_unit.replace(" ", ""):
        unit = si_unit if si_unit != "1" else "no unit"
        raise ValueError(f"{name}: write {value!r} as a number in {unit} (SI)"
                         + (f", e.g. \"{match.group(1)} {si_unit}\"" if match is not None and si_unit != "1" else ""))
    return parse_quantity(match.group(1), "dimensionless", name=name)


def with_units(data: Mapping[str, object], units: Mapping[str, str], source: str) -> dict[str, object]:
    """``data`` with every text value of a field in ``units`` parsed by :func:`parse_field_value`.

    Errors start with ``source`` (a file and table). Keys not in ``units`` are
    left alone (the caller refuses unknown keys).
    """
    if not isinstance(data, Mapping):
        return data  # type: ignore[return-value]  # the caller's own check names the problem
    out = dict(data)
    for key, value in data.items():
        if isinstance(value, str) and key in units:
            try:
                out[key] = parse_field_value(value, units[key], name=key)
            except ValueError as exc:
                raise ValueError(f"{source}: {exc}") from None
    return out
