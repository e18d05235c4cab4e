"""The fit's free parameters by hand (issue 25, mutation testing): ``identify/parameters.py``.

``parse_bounds`` (the ``--bounds`` grammar: units, a unit written once, unit-less SI
numbers, signed parameters), ``free_parameters`` (start values, default boxes, refusals)
and ``apply_values`` (the copy of the plant, the static friction's ratio). Expected values
are written out by hand, messages compared whole.
"""

from __future__ import annotations

import math

import pytest

from ehservo.identify.parameters import (DEFAULT_FACTOR, SIGNED, SIGNED_DEFAULT_BOUNDS, UNITS, FreeParameter,
                                         apply_values, free_parameters, parameter_names, parse_bounds)
from ehservo.model.bench import BenchParameters, BenchPlant
from ehservo.model.linear import Linear3Plant

SYSTEM = ["Ps", "beta_e", "stroke", "Ap", "Vt", "Ctp", "mt", "Bp", "Kc", "Ksv", "omega_sv", "xi_sv", "Kf", "Ka",
          "u0"]


def _message(call, *args):
    with pytest.raises(ValueError) as info:
        call(*args)
    return str(info.value)


# --------------------------------------------------------------------------- parse_bounds
def test_bounds_with_units_a_unit_written_once_and_bare_si_numbers():
    assert parse_bounds("mt=10..100kg") == {"mt": (10.0, 100.0)}  # the unit after the upper bound: both
    assert parse_bounds(" mt = 10 ..100 kg ") == {"mt": (10.0, 100.0)}
    assert parse_bounds("beta_e=300MPa..1.5GPa") == {"beta_e": (3e8, 1.5e9)}
    assert parse_bounds("Ps=40bar..6MPa") == {"Ps": (4e6, 6e6)}
    assert parse_bounds("mt=10kg..100kg,, ,Bp=100..1000") == {"mt": (10.0, 100.0), "Bp": (100.0, 1000.0)}
    # units ehservo.core.units does not know: a bare number or the number and the SI unit
    assert parse_bounds("Ksv=0.003..1e-2") == {"Ksv": (0.003, 0.01)}
    assert parse_bounds("Ksv=3e-3 m^3/(s A)..0.01m^3/(sA)") == {"Ksv": (0.003, 0.01)}
    assert parse_bounds("Ksv=.003..+0.01") == {"Ksv": (0.003, 0.01)}
    assert parse_bounds("xi_sv=0.2..1.") == {"xi_sv": (0.2, 1.0)}
    # a unit that starts with a digit, written once: not glued to the lower bound's digits (a bug:
    # '0.2..1.5 1' read the lower bound as 0.21, '5..500 1/s' was refused as '51/s')
    assert parse_bounds("spool_rate_limit=5..500 1/s") == {"spool_rate_limit": (5.0, 500.0)}
    assert parse_bounds("xi_sv=0.2..1.5 1") == {"xi_sv": (0.2, 1.5)}
    assert parse_bounds("") == {}
    # every unit ehservo.core.units knows takes its prefixes: force, length, time as well
    assert parse_bounds("coulomb_force=0.05..0.25kN") == {"coulomb_force": (50.0, 250.0)}
    assert parse_bounds("stroke=5cm..10cm") == {"stroke": (0.05, 0.1)}
    assert parse_bounds("supply_time_constant=1..100ms") == {"supply_time_constant": (0.001, 0.1)}
    assert parse_bounds("omega_sv=20..200Hz")["omega_sv"] == pytest.approx((2 * math.pi * 20, 2 * math.pi * 200))
    assert parse_bounds("u0=500mV..10V") == {"u0": (0.5, 10.0)}


@pytest.mark.parametrize("text, message", [
    ("mt", "bounds: malformed item 'mt'; write name=low..high with units, e.g. mt=10..100kg"),
    ("mt=10-100kg", "bounds: malformed item 'mt=10-100kg'; write name=low..high with units, e.g. mt=10..100kg"),
    ("mt=10kg..100kg,mt=1kg..2kg", "bounds: mt given twice"),
    ("mt=10..100", "mt: '10' has no unit; write e.g. 25kg"),
    ("Ksv=0.003..0.01kg", "Ksv: '0.003 kg' is not a number in m^3/(s A)"),
    ("Ksv=abc..0.01", "Ksv: 'abc' is not a number in m^3/(s A)"),
    ("Ksv=0.003..abc", "Ksv: 'abc' is not a number in m^3/(s A)"),  # no number above: no unit to share
    ("Ksv=0.003..1e999", "Ksv: '1e999' is not finite"),
    ("Bp=500..100", "bounds: Bp: need 0 < low < high (got 500.0..100.0 N s/m)"),
    ("Bp=0..100", "bounds: Bp: need 0 < low < high (got 0.0..100.0 N s/m)"),
    ("Bp=100..100", "bounds: Bp: need 0 < low < high (got 100.0..100.0 N s/m)"),
    ("spool_lap=-1..0.5", "bounds: spool_lap: need -1 < low < high < 1 (got -1.0..0.5)"),
    ("spool_lap=-0.5..1", "bounds: spool_lap: need -1 < low < high < 1 (got -0.5..1.0)"),
    ("spool_lap=0.1..0.1", "bounds: spool_lap: need -1 < low < high < 1 (got 0.1..0.1)"),
])
def test_bad_bounds_are_one_exact_message(text, message):
    assert _message(parse_bounds, text) == message


def test_an_unknown_name_lists_every_parameter():
    known = sorted(SYSTEM + [n for n in UNITS if n not in SYSTEM])
    assert _message(parse_bounds, "zeta=1..2") == f"bounds: zeta: not a parameter; known: {', '.join(known)}"


def test_signed_bounds_may_be_negative():
    assert SIGNED == {"spool_lap": (-1.0, 1.0)} and SIGNED_DEFAULT_BOUNDS == {"spool_lap": (-0.05, 0.1)}
    assert parse_bounds("spool_lap=-0.99..0.99") == {"spool_lap": (-0.99, 0.99)}


# --------------------------------------------------------------------------- free_parameters
def test_default_boxes_are_a_factor_three_around_the_start():
    assert DEFAULT_FACTOR == 3.0
    mt, ps = free_parameters(Linear3Plant(), [" mt ", "", "Ps"])
    assert mt == FreeParameter("mt", "plant", 25.0, 25.0 / 3.0, 75.0, "kg", 0.0)
    assert ps == FreeParameter("Ps", "plant", 5e6, 5e6 / 3.0, 1.5e7, "Pa", 0.0)
    assert not mt.signed
    (cf,) = free_parameters(BenchPlant(), ["coulomb_force"])
    assert cf == FreeParameter("coulomb_force", "bench", 100.0, 100.0 / 3.0, 300.0, "N", 0.0)


def test_given_bounds_keep_a_start_inside_and_replace_one_outside():
    plant = BenchPlant()
    assert free_parameters(plant, ["mt"], {"mt": (25.0, 100.0)})[0].start == 25.0  # on the edge: kept
    assert free_parameters(plant, ["mt"], {"mt": (10.0, 25.0)})[0].start == 25.0
    par = free_parameters(plant, ["mt"], {"mt": (30.0, 120.0)})[0]
    assert (par.start, par.low, par.high) == (60.0, 30.0, 120.0)  # sqrt(30 * 120)
    assert free_parameters(plant, ["mt"], {"mt": (1.0, 4.0)})[0].start == 2.0
    # a parameter that is 0 in the start plant needs bounds; with them it starts at their geometric mean
    assert (_message(free_parameters, plant, ["air_fraction"])
            == "free: air_fraction is 0 in the start plant; give --bounds with a positive range")
    assert free_parameters(plant, ["air_fraction"], {"air_fraction": (1e-4, 1e-2)})[0].start == pytest.approx(
        1e-3, rel=1e-15)


def test_a_signed_parameter_moves_with_its_offset():
    (lap,) = free_parameters(BenchPlant(), ["spool_lap"])
    assert lap == FreeParameter("spool_lap", "bench", 0.0, -0.05, 0.1, "1", 1.0) and lap.signed
    (lap,) = free_parameters(BenchPlant(), ["spool_lap"], {"spool_lap": (0.01, 0.2)})
    # outside the box: the geometric mean of low + 1 and high + 1, minus 1
    assert lap.start == pytest.approx(math.sqrt(1.01 * 1.2) - 1.0, rel=1e-14)
    assert (lap.low, lap.high, lap.offset) == (0.01, 0.2, 1.0)
    (lap,) = free_parameters(BenchPlant(), ["spool_lap"], {"spool_lap": (0.0, 0.2)})
    assert lap.start == 0.0  # on the edge: kept
    (lap,) = free_parameters(BenchPlant(), ["spool_lap"], {"spool_lap": (-0.2, 0.0)})
    assert lap.start == 0.0  # on the upper edge too


def test_free_parameter_refusals():
    plant = BenchPlant()
    assert _message(free_parameters, plant, []) == "free: name at least one parameter to fit"
    assert _message(free_parameters, plant, [" ", ""]) == "free: name at least one parameter to fit"
    assert _message(free_parameters, plant, ["mt", " mt"]) == "free: a parameter is named twice"
    assert (_message(free_parameters, plant, ["mt"], {"Ps": (1e6, 2e6), "Bp": (1.0, 2.0)})
            == "bounds: Bp, Ps not among the free parameters")
    assert (_message(free_parameters, Linear3Plant(), ["coulomb_force"])
            == "free: coulomb_force is a bench parameter; the plant 'linear3' has none")
    known = ", ".join(sorted(UNITS))
    assert _message(free_parameters, plant, ["zeta"]) == f"free: zeta: not a parameter; known: {known}"


def test_a_free_parameter_is_frozen():
    from dataclasses import FrozenInstanceError

    with pytest.raises(FrozenInstanceError):
        FreeParameter("mt", "plant", 25.0, 10.0, 50.0, "kg").start = 30.0


def test_parameter_names_of_the_linear_and_the_bench_plant():
    assert parameter_names(Linear3Plant()) == SYSTEM
    bench = parameter_names(BenchPlant())
    assert bench[:15] == SYSTEM and "coulomb_force" in bench and "spool_lap" in bench
    assert "friction" not in bench and len(bench) == len(UNITS)  # the switches are not parameters


# --------------------------------------------------------------------------- apply_values
def test_apply_values_sets_plant_and_bench_fields_on_a_copy():
    plant = BenchPlant()
    free = free_parameters(plant, ["mt", "xi_sv", "stribeck_velocity"])
    new = apply_values(plant, free, [40, 0.7, 0.02])
    assert (new.params.mt, new.params.xi_sv, new.bench.stribeck_velocity) == (40.0, 0.7, 0.02)
    assert type(new.params.mt) is float
    assert (plant.params.mt, plant.bench.stribeck_velocity) == (25.0, 0.01)  # the original is unchanged
    assert new.params.Ps == plant.params.Ps and new.bench.coulomb_force == 100.0
    assert apply_values(plant, [], []) is plant


def test_coulomb_friction_carries_the_static_friction_with_its_ratio():
    plant = BenchPlant()  # static 130 N, Coulomb 100 N
    free = free_parameters(plant, ["coulomb_force"])
    new = apply_values(plant, free, [200.0])
    assert (new.bench.coulomb_force, new.bench.static_force) == (200.0, 260.0)
    both = free_parameters(plant, ["coulomb_force", "static_force"])
    new = apply_values(plant, both, [200.0, 210.0])
    assert (new.bench.coulomb_force, new.bench.static_force) == (200.0, 210.0)
    # no Coulomb friction in the start plant: the ratio is 1
    frictionless = BenchPlant(bench=BenchParameters(coulomb_force=0.0, static_force=0.0))
    new = apply_values(frictionless, [FreeParameter("coulomb_force", "bench", 0.0, 0.0, 1.0, "N")], [50.0])
    assert (new.bench.coulomb_force, new.bench.static_force) == (50.0, 50.0)
    # a Coulomb friction below 1 N still sets the ratio (0.5 N, static 1 N: ratio 2)
    light = BenchPlant(bench=BenchParameters(coulomb_force=0.5, static_force=1.0))
    new = apply_values(light, [FreeParameter("coulomb_force", "bench", 0.5, 0.1, 20.0, "N")], [10.0])
    assert (new.bench.coulomb_force, new.bench.static_force) == (10.0, 20.0)
    # a plant field alone leaves the bench as it was
    new = apply_values(plant, free_parameters(plant, ["mt"]), [30.0])
    assert new.bench is plant.bench and new.params.mt == 30.0
