"""identify -> uncertainty.toml -> robustness / tune: the intervals handed off (issue 20, item 6).

The items are checked against the interval bounds given (the robustness grammar parses them
back to exactly those numbers), against the parameters' own rules, and end to end: a file
identify wrote is read by ``robustness --uncertainty`` and ``tune --vary @FILE``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.cli import main
from ehservo.robust.handoff import format_range, uncertainty_items
from ehservo.model.bench import BenchPlant
from ehservo.robust.uncertainty import read_uncertainty_file, uncertainty_table


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


@settings(max_examples=40, deadline=None)
@given(low=st.floats(1.0, 1e3), width=st.floats(1e-3, 10.0))
def test_a_range_parses_back_to_its_bounds(low, width):
    """The grammar reads the written text back as exactly the same uniform bounds."""
    plant = BenchPlant()
    high = low * (1.0 + width)
    space = uncertainty_table({"mt": format_range(low, high, "kg")}, plant.params, plant.bench)
    (factor,) = space.factors
    assert factor.dist == "uniform"
    assert (factor.a, factor.b) == (low, high)


def test_items_of_bench_and_plant_fields_with_their_units():
    plant = BenchPlant()
    est = {"beta_e": 7.0e8, "mt": 25.0, "spool_lap": 0.02, "coulomb_force": 100.0}
    lo = {"beta_e": 6.5e8, "mt": 23.0, "spool_lap": 0.015, "coulomb_force": 80.0}
    hi = {"beta_e": 7.6e8, "mt": 27.5, "spool_lap": 0.026, "coulomb_force": 125.0}
    handed = uncertainty_items(est, lo, hi, plant)
    assert handed.skipped == {}
    assert handed.items == {"beta_e": "650000000.0..760000000.0Pa", "mt": "23.0..27.5kg",
                            "spool_lap": "0.015..0.026", "coulomb_force": "80.0..125.0N"}
    space = uncertainty_table(handed.items, plant.params, plant.bench)
    bounds = {f.name: (f.a, f.b) for f in space.factors}
    for name in est:
        assert bounds[name] == (lo[name], hi[name])


def test_unidentifiable_and_impossible_intervals_are_left_out_or_clipped():
    plant = BenchPlant()
    est = {"mt": 25.0, "Bp": 400.0, "spool_lap": 0.01}
    lo = {"mt": -5.0, "Bp": math.nan, "spool_lap": -1.5}
    hi = {"mt": 60.0, "Bp": 500.0, "spool_lap": 0.2}
    handed = uncertainty_items(est, lo, hi, plant)
    assert "Bp" in handed.skipped and "not identifiable" in handed.skipped["Bp"]
    assert "spool_lap" in handed.skipped and "invalid value" in handed.skipped["spool_lap"]
    (factor,) = uncertainty_table(handed.items, plant.params, plant.bench).factors
    assert factor.name == "mt" and factor.a == pytest.approx(0.06) and factor.b == pytest.approx(60.0)


def _record(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--estimator", "fd", "--controller", "pid",
                           "--gains", "kp=4,ki=0.5", "--reference", "sine:amp=10mm,omega=4pi",
                           "--duration", "0.6", "--seed", 3, "--out", out)
    assert code == 0, err
    return out / "timeseries.csv"


@pytest.mark.slow
def test_identify_writes_a_file_robustness_and_tune_read(tmp_path, capsys):
    data = _record(tmp_path, capsys)
    fit_dir = tmp_path / "fit"
    code, _, err = run_cli(capsys, "identify", "--data", data, "--plant", "bench", "--controller", "pid",
                           "--gains", "kp=4,ki=0.5", "--estimator", "fd", "--free", "beta_e,mt",
                           "--iterations", "0", "--max-evals", "6", "--no-pressures", "--out", fit_dir)
    assert code == 0, err
    table = read_uncertainty_file(fit_dir / "uncertainty.toml")
    fit = json.loads((fit_dir / "fit.json").read_text())
    assert set(table) == {"beta_e", "mt"}
    nominal = BenchPlant()
    space = uncertainty_table(table, nominal.params, nominal.bench)
    for factor in space.factors:  # the bounds are the fit's 95 % interval (with the model-error part)
        entry = fit["parameters"][factor.name]
        assert factor.dist == "uniform"
        assert (factor.a, factor.b) == (entry["ci95"][0], entry["ci95"][1])
    rob = tmp_path / "rob"
    code, _, err = run_cli(capsys, "robustness", "--params", fit_dir / "identified.toml", "--uncertainty",
                           fit_dir / "uncertainty.toml", "--controller", "pid", "--gains", "kp=4",
                           "--samples", 8, "--duration", "0.3", "--workers", 1, "--quiet", "--out", rob)
    assert code == 0, err
    import pyarrow.parquet as pq

    rows = pq.read_table(rob / "samples.parquet").to_pydict()
    assert len(rows["mt"]) == 8
    for factor in space.factors:  # every sample inside the handed-off interval, and it is used
        values = np.asarray(rows[factor.name], dtype=float)
        assert np.all((values >= factor.a) & (values <= factor.b))
        assert np.ptp(values) > 0.5 * (factor.b - factor.a)
    tuned = tmp_path / "tuned"
    code, _, err = run_cli(capsys, "tune", "--controller", "pid", "--params", fit_dir / "identified.toml",
                           "--vary", f"@{fit_dir / 'uncertainty.toml'}", "--robust-samples", 2,
                           "--agents", 3, "--iterations", 1, "--duration", "1.2", "--out", tuned)
    assert code == 0, err
    assert (tuned / "tuned.toml").exists()
