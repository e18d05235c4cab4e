"""Tests of ehservo.core.units against independently computed values."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ehservo.core.units import (
    KINDS,
    accepted_units,
    format_quantity,
    parse_quantity,
    parse_time_option,
)

UNIT_KINDS = ("length", "time", "angular_frequency", "angle", "force", "voltage")


def bits(x: float) -> bytes:
    """Bit pattern of a float (distinguishes -0.0 from 0.0)."""
    return struct.pack("<d", x)


# --- accepted units ---------------------------------------------------------

@pytest.mark.parametrize(
    ("text", "kind", "expected"),
    [
        ("1m", "length", 1.0),
        ("2cm", "length", 0.02),
        ("20mm", "length", 0.02),
        ("250um", "length", 0.00025),
        ("250\u00b5m", "length", 0.00025),  # micro sign
        ("250\u03bcm", "length", 0.00025),  # Greek mu
        ("0.3mm", "length", 0.0003),  # prefix applied in decimal: one rounding
        ("1s", "time", 1.0),
        ("5ms", "time", 0.005),
        ("20us", "time", 2e-05),
        ("20\u00b5s", "time", 2e-05),
        ("20\u03bcs", "time", 2e-05),
        ("1.2566rad/s", "angular_frequency", 1.2566),
        ("1rad", "angle", 1.0),
        ("5N", "force", 5.0),
        ("2kN", "force", 2000.0),
        ("2.5kN", "force", 2500.0),
        ("10V", "voltage", 10.0),
        ("500mV", "voltage", 0.5),
        ("3", "dimensionless", 3.0),
        ("2.5e1", "dimensionless", 25.0),
        ("-4", "dimensionless", -4.0),
    ],
)
def test_each_unit(text: str, kind: str, expected: float) -> None:
    assert parse_quantity(text, kind) == expected


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (" 20 mm ", 0.02),
        ("20\tmm", 0.02),
        ("2e-2m", 0.02),
        ("2E-2 m", 0.02),
        ("2e+1mm", 0.02),
        ("+3mm", 0.003),
        ("-3mm", -0.003),
        (".5m", 0.5),
        ("5.m", 5.0),
    ],
)
def test_number_forms(text: str, expected: float) -> None:
    assert parse_quantity(text, "length") == expected


def test_hz_is_two_pi_f() -> None:
    assert math.isclose(parse_quantity("0.2Hz", "angular_frequency"), 0.4 * math.pi,
                        rel_tol=1e-15)
    assert math.isclose(parse_quantity("50 Hz", "angular_frequency"), 314.1592653589793,
                        rel_tol=1e-15)


@pytest.mark.parametrize(
    "text", ["0.4pi", "0.4*pi", "0.4 * pi", "0.4pi rad/s", "0.4*pi rad/s", "0.4\u03c0",
             " 0.4 pi rad/s "],
)
def test_pi_forms_angular_frequency(text: str) -> None:
    assert math.isclose(parse_quantity(text, "angular_frequency"), 1.2566370614359172,
                        rel_tol=1e-15)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("pi", math.pi), ("-pi", -math.pi), ("+ pi", math.pi), ("2pi", 2 * math.pi),
     ("pi rad/s", math.pi), ("4e-1pi", 1.2566370614359172)],
)
def test_pi_alone_and_signed(text: str, expected: float) -> None:
    assert math.isclose(parse_quantity(text, "angular_frequency"), expected, rel_tol=1e-15)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("0.5pi", math.pi / 2), ("0.5*pi rad", math.pi / 2), ("90deg", math.pi / 2),
     ("-45 deg", -math.pi / 4), ("180deg", math.pi), ("1.5708rad", 1.5708)],
)
def test_angles(text: str, expected: float) -> None:
    assert math.isclose(parse_quantity(text, "angle"), expected, rel_tol=1e-15)


# --- rejections ---------------------------------------------------------------

@pytest.mark.parametrize("kind", UNIT_KINDS)
@pytest.mark.parametrize("text", ["20", "0", "-1.5", "2e-2"])
def test_bare_number_rejected(kind: str, text: str) -> None:
    with pytest.raises(ValueError, match=r"^amp: .* has no unit; write e\.g\. ") as info:
        parse_quantity(text, kind, name="amp")
    assert repr(text) in str(info.value)


def test_bare_length_message_exact() -> None:
    with pytest.raises(ValueError) as info:
        parse_quantity("20", "length", name="amp")
    assert str(info.value) == "amp: '20' has no unit; write e.g. 20mm or 0.02m"


@pytest.mark.parametrize(
    ("text", "kind", "listed"),
    [
        ("20in", "length", ["m", "cm", "mm", "um"]),
        ("20 M", "length", ["m", "mm"]),
        ("20 mm mm", "length", ["mm"]),
        ("1min", "time", ["s", "ms", "us"]),
        ("1 hz", "angular_frequency", ["rad/s", "Hz"]),
        ("1rpm", "angular_frequency", ["rad/s", "Hz"]),
        ("10grad", "angle", ["rad", "deg"]),
        ("3lbf", "force", ["N", "kN"]),
        ("3kV", "voltage", ["V", "mV"]),
    ],
)
def test_unknown_unit_lists_accepted(text: str, kind: str, listed: list[str]) -> None:
    with pytest.raises(ValueError, match=r"^x: unknown .* unit .*accepted units: ") as info:
        parse_quantity(text, kind, name="x")
    accepted = str(info.value).split("accepted units: ")[1].split(", ")
    for unit in listed:
        assert unit in accepted


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("number", ["nan", "NaN", "inf", "-inf", "Infinity", "1e999",
                                    "-1e400"])
def test_non_finite_rejected(kind: str, number: str) -> None:
    unit = next(iter(accepted_units(kind)))
    with pytest.raises(ValueError, match=r"^q: .*finite"):
        parse_quantity(number + unit, kind, name="q")


def test_prefix_overflow_rejected() -> None:
    with pytest.raises(ValueError, match="finite"):
        parse_quantity("1e308kN", "force")
    with pytest.raises(ValueError, match="finite"):
        parse_quantity("1e99999999999mm", "length")


@pytest.mark.parametrize(
    ("text", "kind", "pattern"),
    [
        ("", "length", "empty"),
        ("   ", "time", "empty"),
        ("mm", "length", "does not start with a number"),
        ("rad/s", "angular_frequency", "does not start with a number"),
        ("- 2mm", "length", "does not start with a number"),
        ("*pi", "angle", r"'\*' but no number"),
        ("2pi m", "length", "pi factor is only allowed"),
        ("pi", "time", "pi factor is only allowed"),
        ("2pi", "dimensionless", "pi factor is only allowed"),
        ("0.1pi Hz", "angular_frequency", "pi factor goes only with 'rad/s'"),
        ("0.5pi deg", "angle", "pi factor goes only with 'rad'"),
        ("0.5pi rad/s", "angle", "pi factor goes only with 'rad'"),
        ("4m", "dimensionless", "bare number"),
        ("4 x", "dimensionless", "bare number"),
    ],
)
def test_malformed_rejected(text: str, kind: str, pattern: str) -> None:
    with pytest.raises(ValueError, match=r"^key: .*" + pattern):
        parse_quantity(text, kind, name="key")


def test_unknown_kind_rejected() -> None:
    with pytest.raises(ValueError, match=r"^kind: unknown quantity kind 'charge'; accepted: length"):
        parse_quantity("1C", "charge")
    with pytest.raises(ValueError, match="^kind: "):
        format_quantity(1.0, "charge")


def test_non_string_rejected() -> None:
    with pytest.raises(TypeError, match="^amp: expected a string"):
        parse_quantity(0.02, "length", name="amp")  # type: ignore[arg-type]


def test_default_name_is_value() -> None:
    with pytest.raises(ValueError, match="^value: "):
        parse_quantity("3", "length")


# --- formatting and round trips ---------------------------------------------------

@pytest.mark.parametrize(
    ("value", "kind", "expected"),
    [
        (0.02, "length", "0.02m"),
        (1.0, "time", "1s"),
        (0.4 * math.pi, "angular_frequency", "1.2566370614359172rad/s"),
        (0.0, "angle", "0rad"),
        (-0.0, "length", "-0m"),
        (1e-05, "time", "1e-05s"),
        (1e16, "force", "1e+16N"),
        (12.5, "voltage", "12.5V"),
        (4.0, "dimensionless", "4"),
        (3, "length", "3m"),
    ],
)
def test_format_quantity(value: float, kind: str, expected: str) -> None:
    assert format_quantity(value, kind) == expected


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "1", None, True])
def test_format_rejects_non_finite_and_non_numbers(value: object) -> None:
    with pytest.raises(ValueError, match="^value: "):
        format_quantity(value, "length")  # type: ignore[arg-type]


@given(value=st.floats(allow_nan=False, allow_infinity=False),
       kind=st.sampled_from(KINDS))
def test_format_parse_round_trip_bit_exact(value: float, kind: str) -> None:
    text = format_quantity(value, kind)
    assert bits(parse_quantity(text, kind)) == bits(value)


@given(mantissa=st.integers(-10**20, 10**20), exponent=st.integers(-300, 280),
       prefix=st.sampled_from([("m", 0), ("cm", -2), ("mm", -3), ("um", -6)]))
def test_prefix_is_exact_decimal_shift(mantissa: int, exponent: int,
                                       prefix: tuple[str, int]) -> None:
    unit, shift = prefix
    parsed = parse_quantity(f"{mantissa}e{exponent}{unit}", "length")
    # Python's float() rounds a decimal string correctly: one rounding only.
    assert bits(parsed) == bits(float(f"{mantissa}e{exponent + shift}"))


@given(mantissa=st.integers(-10**6, 10**6), scale=st.integers(0, 6))
def test_time_prefixes_match_seconds(mantissa: int, scale: int) -> None:
    number = f"{mantissa}e-{scale}"
    assert parse_quantity(number + "ms", "time") == float(f"{mantissa}e-{scale + 3}")
    assert parse_quantity(number + "us", "time") == float(f"{mantissa}e-{scale + 6}")


def test_accepted_units() -> None:
    assert accepted_units("length")[0] == "m"
    assert accepted_units("angular_frequency") == ("rad/s", "Hz")
    assert accepted_units("dimensionless") == ("",)
    assert set(KINDS) == {"length", "time", "angular_frequency", "angle", "force",
                          "voltage", "pressure", "mass", "dimensionless"}
    assert accepted_units("pressure")[0] == "Pa" and accepted_units("mass")[0] == "kg"


@pytest.mark.parametrize(("text", "kind", "si"), [
    ("300MPa", "pressure", 3e8), ("0.7GPa", "pressure", 7e8), ("50bar", "pressure", 5e6),
    ("2.5kPa", "pressure", 2500.0), ("25kg", "mass", 25.0), ("500g", "mass", 0.5)])
def test_mass_and_pressure_units(text, kind, si) -> None:
    assert parse_quantity(text, kind) == si
    assert parse_quantity(format_quantity(si, kind), kind) == si


# --- parse_time_option ---------------------------------------------------------

@pytest.mark.parametrize(
    ("text", "expected"),
    [("10", 10.0), (" 2.5 ", 2.5), ("1e-3", 0.001), ("1ms", 0.001), ("2.5 s", 2.5),
     ("100us", 0.0001), ("+7", 7.0)],
)
def test_parse_time_option(text: str, expected: float) -> None:
    assert parse_time_option(text) == expected


@pytest.mark.parametrize(
    ("text", "pattern"),
    [("0", "must be > 0"), ("-1", "must be > 0"), ("0ms", "must be > 0"),
     ("-2ms", "must be > 0"), ("1e-400", "must be > 0"), ("nan", "finite"),
     ("inf", "finite"), ("1e999", "finite"), ("abc", "does not start with a number"),
     ("3 min", "unknown time unit"), ("", "empty")],
)
def test_parse_time_option_rejects(text: str, pattern: str) -> None:
    with pytest.raises(ValueError, match=r"^--ts: .*" + pattern):
        parse_time_option(text, name="--ts")
