"""Model structures of ``identify --structures`` by hand (issue 25, mutation testing).

``identify/structures.py``: the elements' boxes (the module's table), the names a text
parses to and every refusal's whole message, the free names and boxes of a structure,
the extensions ``auto`` tries, the information criteria (Schwarz 1978) by hand and the
ranking's tie rule.
"""

from __future__ import annotations

import math

import pytest

from ehservo.identify import structures
from ehservo.identify.structures import (AUTO, BY_NAME_ONLY, ELEMENTS, EXTEND_ROUNDS, Candidate, Structure,
                                         extensions, information_criteria, parse_structures, rank)


def _message(call, *args):
    with pytest.raises(ValueError) as info:
        call(*args)
    return str(info.value)


def test_the_elements_are_the_documented_boxes():
    # the table of the module docstring (and docs/identify.md), in SI
    assert list(ELEMENTS) == ["lap", "friction", "spool", "air", "supply", "rate"]
    assert ELEMENTS["lap"] == (("spool_lap", -0.05, 0.1),)
    assert ELEMENTS["friction"] == (("friction_asymmetry", 0.5, 2.0), ("stribeck_velocity", 0.002, 0.05))
    assert ELEMENTS["spool"] == (("omega_sv", 2 * math.pi * 20.0, 2 * math.pi * 200.0), ("xi_sv", 0.2, 1.5))
    assert ELEMENTS["air"] == (("air_fraction", 1e-4, 0.02),)
    assert ELEMENTS["supply"] == (("supply_drop", 1e4, 2e6), ("supply_time_constant", 1e-3, 0.1))
    assert ELEMENTS["rate"] == (("spool_rate_limit", 5.0, 500.0),)
    assert BY_NAME_ONLY == {"rate"} and EXTEND_ROUNDS == 2
    assert AUTO == ("default", "lap", "friction", "spool", "air", "lap+friction", "lap+spool",
                    "lap+friction+spool")


def test_parse_structures_names_in_the_written_order():
    got = parse_structures(" default , lap + friction,, spool+lap ")
    assert got == [Structure("default", ()), Structure("lap+friction", ("lap", "friction")),
                   Structure("spool+lap", ("spool", "lap"))]
    assert parse_structures("auto") == [Structure(n, () if n == "default" else tuple(n.split("+"))) for n in AUTO]
    assert parse_structures("rate") == [Structure("rate", ("rate",))]


def test_parse_structures_refusals():
    known = "known: default, lap, friction, spool, air, supply, rate (join with +), or auto"
    assert _message(parse_structures, "") == "structures: name at least one structure, or auto"
    assert _message(parse_structures, " , ") == "structures: name at least one structure, or auto"
    assert _message(parse_structures, "gravity") == f"structures: 'gravity' is not a structure element; {known}"
    assert _message(parse_structures, "auto,lap") == f"structures: 'auto' is not a structure element; {known}"
    assert _message(parse_structures, "lap+lap") == "structures: 'lap+lap' names an element twice"
    assert _message(parse_structures, "lap,lap") == "structures: lap given twice"
    assert _message(parse_structures, "default,default") == "structures: default given twice"
    assert _message(parse_structures, "lap, lap ") == "structures: lap given twice"


def test_an_element_whose_fields_the_model_lacks_is_refused_and_never_an_extension(monkeypatch):
    fields = structures._model_fields()
    assert {"spool_lap", "air_fraction", "mt", "omega_sv", "spool_rate_limit"} <= fields
    monkeypatch.setattr(structures, "_model_fields", lambda: fields - {"air_fraction", "supply_drop"})
    assert (_message(parse_structures, "lap+air")
            == "structures: air needs the bench field(s) air_fraction, which this ehservo's model does not have")
    assert (_message(parse_structures, "supply") == "structures: supply needs the bench field(s) supply_drop, "
            "which this ehservo's model does not have")
    assert [s.name for s in extensions(Structure("default"), set())] == ["lap", "friction", "spool"]
    monkeypatch.setattr(structures, "_model_fields", lambda: fields - {"friction_asymmetry", "stribeck_velocity"})
    assert (_message(parse_structures, "friction") == "structures: friction needs the bench field(s) "
            "friction_asymmetry, stribeck_velocity, which this ehservo's model does not have")


def test_a_structure_is_frozen():
    from dataclasses import FrozenInstanceError

    with pytest.raises(FrozenInstanceError):
        Structure("lap", ("lap",)).elements = ()


def test_free_names_and_boxes_of_a_structure():
    s = Structure("spool+lap", ("spool", "lap"))
    assert s.extra() == [("omega_sv", 2 * math.pi * 20.0, 2 * math.pi * 200.0), ("xi_sv", 0.2, 1.5),
                         ("spool_lap", -0.05, 0.1)]
    assert s.free(["mt", "xi_sv"]) == ["mt", "xi_sv", "omega_sv", "spool_lap"]  # no name twice
    # the boxes of the extra fields not already free, then --bounds of any free name
    assert s.bounds(["mt", "xi_sv"], None) == {"omega_sv": (2 * math.pi * 20.0, 2 * math.pi * 200.0),
                                               "spool_lap": (-0.05, 0.1)}
    assert s.bounds(["mt", "xi_sv"], {"mt": (10.0, 60.0), "spool_lap": (0.0, 0.05), "Ps": (1e6, 2e6)}) == {
        "omega_sv": (2 * math.pi * 20.0, 2 * math.pi * 200.0), "spool_lap": (0.0, 0.05), "mt": (10.0, 60.0)}
    assert Structure("default").extra() == [] and Structure("default").free(["mt"]) == ["mt"]
    assert Structure("default").bounds(["mt"], {}) == {}


def test_extensions_add_each_lacking_element_in_table_order():
    got = extensions(Structure("spool", ("spool",)), {"spool+air"})
    assert got == [Structure("lap+spool", ("lap", "spool")), Structure("friction+spool", ("friction", "spool")),
                   Structure("spool+supply", ("spool", "supply"))]
    assert [s.name for s in extensions(Structure("default"), set())] == ["lap", "friction", "spool", "air",
                                                                       "supply"]
    assert extensions(Structure("x", ("lap", "friction", "spool", "air", "supply")), set()) == []


def test_information_criteria_by_hand():
    # one channel, n = 2: core = 2 log(mse); AIC + 2k, BIC + k log n
    ic = information_criteria({"y": math.e ** 3}, 2, 1)
    assert ic == {"aic": pytest.approx(6.0 + 2.0, rel=1e-15), "bic": pytest.approx(6.0 + math.log(2.0), rel=1e-15)}
    # a zero mean square counts as 1e-300 (no log of 0)
    ic = information_criteria({"y": 0.0, "p": 1.0}, 1, 0)
    assert ic == {"aic": pytest.approx(-300 * math.log(10.0), rel=1e-15),
                  "bic": pytest.approx(-300 * math.log(10.0), rel=1e-15)}
    assert _message(information_criteria, {"y": 1.0}, 0, 1) == "n, k: need n >= 1, k >= 0 (got 0, 1)"
    assert _message(information_criteria, {"y": 1.0}, 5, -1) == "n, k: need n >= 1, k >= 0 (got 5, -1)"


def test_candidate_dict():
    c = Candidate("lap", True, -90.5, -95.25, 97.0, 96.5, 6)
    assert c.failures == [] and c.wall_time == 0.0
    assert c.to_dict() == {"name": "lap", "adequate": True, "validation_fit": 97.0, "estimation_fit": 96.5,
                           "bic": -90.5, "aic": -95.25, "n_free": 6, "failures": [], "wall_time_s": 0.0}


def test_rank_adequate_first_then_bic_rounded_then_validation_fit():
    a = Candidate("a", False, -500.0, 0.0, 99.0, 99.0, 5)  # best BIC, not adequate: last
    b = Candidate("b", True, -100.4, 0.0, 90.0, 90.0, 5)
    c = Candidate("c", True, -99.6, 0.0, 95.0, 95.0, 5)  # rounds to the same -100: the better fit first
    d = Candidate("d", True, -120.0, 0.0, None, 80.0, 5)
    assert [x.name for x in rank([a, b, c, d])] == ["d", "c", "b", "a"]
    # no (or no finite) validation fit ranks behind any finite one at the same rounded BIC
    e = Candidate("e", True, -100.0, 0.0, None, 99.0, 5)
    f = Candidate("f", True, -100.0, 0.0, math.nan, 99.0, 5)
    g = Candidate("g", True, -100.0, 0.0, -1e8, 99.0, 5)
    assert [x.name for x in rank([e, f, g])] == ["g", "e", "f"]
    assert [x.name for x in rank([f, e, g])] == ["g", "f", "e"]  # a stable sort among the equal keys


def test_a_candidate_is_frozen_and_a_missing_fit_counts_as_minus_1e9():
    from dataclasses import FrozenInstanceError

    with pytest.raises(FrozenInstanceError):
        Candidate("a", True, 0.0, 0.0, None, 0.0, 1).bic = 1.0
    none = Candidate("none", True, -100.0, 0.0, None, 0.0, 5)
    awful = Candidate("awful", True, -100.0, 0.0, -1.5e9, 0.0, 5)  # a finite fit below the sentinel -1e9
    assert [c.name for c in rank([awful, none])] == ["none", "awful"]
