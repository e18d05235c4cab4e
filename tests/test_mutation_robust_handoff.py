"""robust/handoff.py pinned (issue 25): the range text, every reason a parameter is left out
(whole text), the clip of a positive parameter's interval at 1e-3 of its upper end, the table
checked as a whole, and the uncertainty.toml file line by line."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear3Plant
from ehservo.robust.handoff import HandedOff, format_range, uncertainty_items, write_uncertainty
from ehservo.robust.uncertainty import read_uncertainty_file, uncertainty_table


def test_format_range_writes_the_shortest_round_trip_and_the_unit():
    assert format_range(20, 60, "kg") == "20.0..60.0kg"
    assert format_range(0.1 + 0.2, 1.5, "") == "0.30000000000000004..1.5"
    assert format_range(0.01, 0.03, "1") == "0.01..0.03"
    assert format_range(1e9, 2e9, "Pa") == "1000000000.0..2000000000.0Pa"


def test_every_reason_to_leave_a_parameter_out():
    plant = BenchPlant()
    est = {"nope": 1.0, "Bp": 400.0, "Ka": 1.0, "mt": 25.0, "spool_lap": 0.01, "Kf": 1.0}
    lo = {"nope": 0.0, "Bp": float("nan"), "Ka": 2.0, "mt": 25.0, "spool_lap": -1.5, "Kf": float("-inf")}
    hi = {"nope": 2.0, "Bp": 500.0, "Ka": 1.0, "mt": 25.0, "spool_lap": 0.2, "Kf": 1.0}
    handed = uncertainty_items(est, lo, hi, plant)
    assert isinstance(handed, HandedOff) and handed.items == {}
    assert list(handed.skipped) == ["nope", "Bp", "Ka", "mt", "spool_lap", "Kf"]
    assert handed.skipped["nope"] == "not a parameter the robustness grammar varies"
    assert handed.skipped["Bp"] == "interval not finite or empty (nan .. 500): not identifiable"
    assert handed.skipped["Ka"] == "interval not finite or empty (2 .. 1): not identifiable"
    assert handed.skipped["mt"] == "interval not finite or empty (25 .. 25): not identifiable"
    assert handed.skipped["Kf"] == "interval not finite or empty (-inf .. 1): not identifiable"
    with pytest.raises(ValueError) as exc:
        uncertainty_table({"spool_lap": "-1.5..0.2"}, plant.params, plant.bench, source="identify")
    assert handed.skipped["spool_lap"] == f"interval reaches an invalid value ({exc.value})"


def test_a_positive_interval_reaching_zero_is_clipped_at_a_thousandth_of_its_top():
    plant = Linear3Plant()
    handed = uncertainty_items({"mt": 25.0, "Bp": 1.0}, {"mt": -5.0, "Bp": 0.0}, {"mt": 60.0, "Bp": 500.0}, plant)
    # Bp's rule is '>= 0': its interval from 0 is kept as it is
    assert handed.items == {"mt": "0.06..60.0kg", "Bp": "0.0..500.0N s/m"} and handed.skipped == {}
    (factor,) = uncertainty_table({"mt": handed.items["mt"]}, plant.params).factors
    assert (factor.a, factor.b) == (1e-3 * 60.0, 60.0)


def test_the_clip_needs_zero_inside_and_a_positive_rule():
    plant = Linear3Plant()
    # a '> 0' field whose interval lies below zero entirely: not clipped (high <= 0)
    handed = uncertainty_items({"mt": 1.0}, {"mt": -5.0}, {"mt": -1.0}, plant)
    assert list(handed.skipped) == ["mt"] and handed.skipped["mt"].startswith("interval reaches an invalid value (")
    # an interval starting exactly at zero is clipped (low <= 0)
    at_zero = uncertainty_items({"mt": 1.0}, {"mt": 0.0}, {"mt": 4.0}, plant)
    assert at_zero.items == {"mt": "0.004..4.0kg"} and at_zero.skipped == {}
    # and one whose upper end is below 1 (in SI)
    small = uncertainty_items({"mt": 0.5}, {"mt": -0.5}, {"mt": 0.8}, plant)
    assert small.items == {"mt": "0.0008..0.8kg"} and small.skipped == {}


def test_a_clip_that_is_still_invalid_is_left_out():
    plant = BenchPlant()
    # static_force must stay >= coulomb_force (100 N): its clipped range 0.2..200 N still reaches below it
    handed = uncertainty_items({"static_force": 150.0}, {"static_force": -10.0}, {"static_force": 200.0}, plant)
    assert handed.items == {}
    with pytest.raises(ValueError) as exc:
        uncertainty_table({"static_force": "-10.0..200.0N"}, plant.params, plant.bench, source="identify")
    assert handed.skipped == {"static_force": f"interval reaches an invalid value ({exc.value})"}


def test_the_items_are_checked_together():
    plant = BenchPlant()
    # each range alone is valid, together static_force can fall below coulomb_force
    with pytest.raises(ValueError):
        uncertainty_table({"coulomb_force": "90.0..140.0N", "static_force": "120.0..160.0N"}, plant.params,
                          plant.bench, source="identify")
    with pytest.raises(ValueError, match="^identify: "):
        uncertainty_items({"coulomb_force": 100.0, "static_force": 130.0},
                          {"coulomb_force": 90.0, "static_force": 120.0},
                          {"coulomb_force": 140.0, "static_force": 160.0}, plant)


def _fit(est, lo, hi, plant):
    return SimpleNamespace(estimate=est, ci_low=lo, ci_high=hi, plant=plant)


HEAD = ["# 95 % intervals of ehservo identify (with the model-error part), uniform over each;",
        "# read by: ehservo robustness --params identified.toml --uncertainty uncertainty.toml",
        "#          ehservo tune --params identified.toml --vary @uncertainty.toml"]


def test_the_file_lines_and_its_table(tmp_path):
    plant = Linear3Plant()
    fit = _fit({"mt": 25.0, "Bp": 400.0}, {"mt": 20.0, "Bp": float("nan")}, {"mt": 30.0, "Bp": 500.0}, plant)
    path = write_uncertainty(fit, tmp_path / "u.toml", adequate=False)
    assert path == tmp_path / "u.toml"
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines == [*HEAD, "# the structure was NOT adequate: these intervals are conditional on the model",
                     "# Bp left out: interval not finite or empty (nan .. 500): not identifiable",
                     "[uncertainty]", 'mt = "20.0..30.0kg"']
    assert read_uncertainty_file(path) == {"mt": "20.0..30.0kg"}
    (factor,) = uncertainty_table(read_uncertainty_file(path), plant.params).factors
    assert (factor.name, factor.a, factor.b) == ("mt", 20.0, 30.0)
    for adequate in (True, None):
        text = write_uncertainty(fit, tmp_path / "v.toml", adequate=adequate).read_text(encoding="utf-8")
        assert "NOT adequate" not in text and text.splitlines()[:3] == HEAD


def test_a_file_with_nothing_to_vary_is_an_empty_table(tmp_path):
    fit = _fit({"mt": 25.0}, {"mt": float("nan")}, {"mt": 30.0}, Linear3Plant())
    text = write_uncertainty(fit, tmp_path / "u.toml").read_text(encoding="utf-8")
    assert text == "\n".join([*HEAD, "# mt left out: interval not finite or empty (nan .. 30): not identifiable"]) \
        + "\n[uncertainty]\n"


def test_a_clip_that_underflows_to_zero_is_left_out_and_the_next_parameter_kept():
    plant = Linear3Plant()
    # 1e-3 of the smallest subnormal is 0: the clipped range 0..5e-324 is still invalid for mt > 0
    handed = uncertainty_items({"mt": 1.0, "Bp": 400.0}, {"mt": -1.0, "Bp": 300.0}, {"mt": 5e-324, "Bp": 500.0},
                               plant)
    with pytest.raises(ValueError) as exc:
        uncertainty_table({"mt": "-1.0..5e-324kg"}, plant.params, None, source="identify")
    assert handed.skipped == {"mt": f"interval reaches an invalid value ({exc.value})"}
    assert handed.items == {"Bp": "300.0..500.0N s/m"}


def test_handed_off_is_frozen():
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        HandedOff({}, {}).items = {"a": "1"}
