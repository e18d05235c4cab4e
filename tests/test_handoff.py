"""The hand-off from identification to tuning and robustness (issue 20, item 6).

identified.toml -> tune -> tuned.toml -> simulate runs the same plant; [simulation] substeps;
--uncertainty FILE / --vary @FILE and how the uncertainty sources combine; --vary ranges with
physically impossible values refused at parse time.
"""

import json
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.cli import main
from ehservo.cli.robustness import uncertainty_space
from ehservo.model.bench import BenchPlant
from ehservo.model.bench_parameters import BenchParameters
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.optimize.tuning import make_problem, tune, write_tuned_toml
from ehservo.optimize.tuning.problem import Scenario
from ehservo.robust.uncertainty import combined_space, parse_vary
from ehservo.sim.actuator import Actuator
from ehservo.sim.config import build_plant, daq_for, read_params_file, read_run_json
from ehservo.sim.signals import Step

P0, B0 = SystemParameters(), BenchParameters()

IDENTIFIED = """\
[plant]
mt = 31.5
beta_e = 5.2e8
Ksv = 0.0061
[bench]
coulomb_force = 80.0
static_force = 110.0
stribeck_velocity = 0.008
[daq]
delay_samples = 1
noise_rms = 0.002
adc_bits = 12
dac_bits = 12
[simulation]
substeps = 14
[estimator]
kind = "observer"
"""


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


# --------------------------------------------------------------------------- tuned.toml keeps every table
def test_identified_tune_tuned_simulate_runs_the_same_plant(tmp_path, capsys):
    ident = tmp_path / "identified.toml"
    ident.write_text(IDENTIFIED)
    code, out, err = run_cli(capsys, "tune", "--controller", "pid", "--params", str(ident), "--agents", "1",
                             "--iterations", "1", "--duration", "2", "--integral", "ki=1", "--quiet",
                             "--out", str(tmp_path / "T"))
    assert code in (0, None), err
    tuned = tmp_path / "T" / "tuned.toml"
    raw = tomllib.loads(tuned.read_text())
    assert {"plant", "bench", "daq", "simulation", "estimator", "actuator", "controller"} <= set(raw)
    assert raw["tuning"]["plant"] == "bench"  # the plant follows from the [bench] table
    code, out, err = run_cli(capsys, "simulate", "--params", str(tuned), "--duration", "0.5",
                             "--out", str(tmp_path / "S"))
    assert code in (0, None), err
    spec = read_run_json(tmp_path / "S" / "run.json")
    # the plant, path and stage that simulate ran, against the identified file read on its own
    given = read_params_file(ident)
    expected = build_plant("bench", given["params"], given["bench"])
    assert spec.plant == expected and spec.plant.bench.coulomb_force == 80.0
    assert spec.plant.params.mt == 31.5 and spec.plant.params.Ksv == 0.0061
    assert spec.substeps == 14
    assert spec.daq == daq_for(expected, given["daq"])
    assert spec.estimator == given["estimator"]
    assert spec.actuator == Actuator(ki=1.0)
    assert spec.controller.gains() == raw["controller"]["gains"]


def test_simulate_reads_the_substeps_and_the_bench_of_identified_toml(tmp_path, capsys):
    ident = tmp_path / "identified.toml"
    ident.write_text(IDENTIFIED)
    code, _, err = run_cli(capsys, "simulate", "--params", str(ident), "--duration", "0.3",
                           "--out", str(tmp_path / "S"))
    assert code in (0, None), err
    run = json.loads((tmp_path / "S" / "run.json").read_text())
    assert run["substeps"] == 14 and run["plant"]["kind"] == "bench"
    assert run["plant"]["bench"]["coulomb_force"] == 80.0
    # --substeps beats the file
    code, _, err = run_cli(capsys, "simulate", "--params", str(ident), "--duration", "0.3", "--substeps", "20",
                           "--out", str(tmp_path / "S2"))
    assert json.loads((tmp_path / "S2" / "run.json").read_text())["substeps"] == 20


@pytest.mark.parametrize("table, fragment", [
    ("[simulation]\nsubsteps = 0\n", "substeps: must be an integer >= 1"),
    ("[simulation]\nsubsteps = 2.5\n", "substeps: must be an integer >= 1"),
    ("[simulation]\nsub_steps = 4\n", "unknown key(s) sub_steps"),
    ("[actuator]\nki = -1.0\n", "ki: must be >= 0"),
])
def test_bad_simulation_and_actuator_tables(tmp_path, capsys, table, fragment):
    path = tmp_path / "p.toml"
    path.write_text(table)
    code, out, err = run_cli(capsys, "simulate", "--params", str(path), "--out", str(tmp_path / "S"))
    assert code == 2 and err.startswith("error: ") and fragment in err and err.count("\n") == 1
    assert not (tmp_path / "S").exists()


def test_write_tuned_toml_carries_the_tables_it_read(tmp_path):
    plant = BenchPlant(P0.replace(mt=28.0), bench=BenchParameters(coulomb_force=60.0, static_force=70.0))
    problem = make_problem("pid", plant, scenarios=(Scenario(Step(0.01, at=0.05), 0.2, name="step"),),
                           substeps=11, actuator=Actuator(deadband=0.05, band=0.01))
    result = tune(problem, "random", n_agents=2, n_iter=1, rng=1)
    table = {"mt": "±10%", "beta_e": "0.5..0.8GPa"}
    path = write_tuned_toml(result, tmp_path / "tuned.toml", carry={"uncertainty": table})
    back = read_params_file(path)
    assert back["params"] == plant.params and back["bench"] == plant.bench
    assert back["substeps"] == 11 and back["actuator"] == Actuator(deadband=0.05, band=0.01)
    assert back["uncertainty"] == table and back["plant"] == "bench"


# --------------------------------------------------------------------------- uncertainty sources
def _write(path, text):
    path.write_text(text)
    return path


def test_uncertainty_sources_combine_the_explicit_one_wins(tmp_path):
    params = _write(tmp_path / "p.toml", '[plant]\nmt = 30.0\n[uncertainty]\nmt = "±10%"\nBp = "±20%"\n')
    unc = _write(tmp_path / "u.toml", '[uncertainty]\nmt = "20..40kg"\nPs = "4..6MPa"\n')
    file = read_params_file(params)
    plant = Linear3Plant(file["params"])
    for space in (uncertainty_space(None, file, params, plant, unc),
                  uncertainty_space(f"@{unc}", file, params, plant)):
        f = {x.name: x for x in space.factors}
        assert set(f) == {"mt", "Bp", "Ps"}
        assert (f["mt"].a, f["mt"].b) == (20.0, 40.0)  # the file beats --params' table
        assert f["Bp"].a == pytest.approx(320.0) and (f["Ps"].a, f["Ps"].b) == (4e6, 6e6)
    space = uncertainty_space(f"@{unc},mt=25..26kg", file, params, plant)
    f = {x.name: x for x in space.factors}
    assert (f["mt"].a, f["mt"].b) == (25.0, 26.0) and f["Ps"].b == 6e6  # --vary items beat both
    with pytest.raises(Exception, match="one uncertainty file only"):
        uncertainty_space(f"@{unc}", file, params, plant, unc)


def test_merged_sources_are_checked_together():
    # each source valid alone; together static_force may fall below coulomb_force
    with pytest.raises(ValueError, match="combination"):
        combined_space(P0, B0, table={"coulomb_force": "100..200N"}, vary="static_force=120..300N")


@pytest.mark.parametrize("text, fragment", [
    ("[plant]\nmt = 3.0\n[uncertainty]\nmt = \"±1%\"\n", "holds [plant] besides [uncertainty]"),
    ("[plant]\nmt = 3.0\n", "has no [uncertainty] table"),
    ("[uncertainty]\nmt = \"-5..10kg\"\n", "mt: must be > 0"),
])
def test_uncertainty_file_errors(tmp_path, capsys, text, fragment):
    unc = _write(tmp_path / "u.toml", text)
    code, out, err = run_cli(capsys, "robustness", "--uncertainty", str(unc), "--out", str(tmp_path / "R"))
    assert code == 2 and err.startswith("error: ") and fragment in err and err.count("\n") == 1, err
    assert not (tmp_path / "R").exists()


# --------------------------------------------------------------------------- impossible ranges
@pytest.mark.parametrize("plant, vary, name, rule", [
    ("linear3", "mt=-5..10kg", "mt", "mt: must be > 0"),
    ("linear3", "beta_e=±150%", "beta_e", "below 100"),
    ("linear3", "Bp=normal(400N s/m, 50%)", "Bp", "Bp: must be >= 0"),
    ("bench", "coulomb_force=-50..100N", "coulomb_force", "coulomb_force: must be >= 0"),
    ("bench", "mt=20..60kg,static_force=50..300N", "static_force", "static_force: must be >= coulomb_force"),
    ("linear3", "Ps=0..6MPa", "Ps", "Ps: must be > 0"),
])
def test_impossible_vary_ranges_are_refused_before_any_run(tmp_path, capsys, plant, vary, name, rule):
    for command in (["robustness", "--samples", "10"], ["tune", "--controller", "pid"]):
        out_dir = tmp_path / command[0]
        code, out, err = run_cli(capsys, *command, "--plant", plant, "--vary", vary, "--out", str(out_dir))
        assert code == 2, err
        assert err.startswith("error: --vary: ") and err.count("\n") == 1 and name in err and rule in err
        assert not out_dir.exists()


@settings(max_examples=60, deadline=None)
@given(lo=st.floats(-50.0, 50.0), width=st.floats(0.1, 50.0))
def test_a_mass_range_parses_exactly_when_every_value_is_positive(lo, width):
    """The rule by hand (a mass is > 0: PARAMETER_DOC, Table 1's physics), against the parser."""
    text = f"mt={lo!r}kg..{lo + width!r}kg"
    if lo > 0:
        assert parse_vary(text, P0).factors[0].a == lo
    else:
        with pytest.raises(ValueError, match="mt: must be > 0"):
            parse_vary(text, P0)


@settings(max_examples=60, deadline=None)
@given(mean=st.floats(1.0, 100.0), rel=st.floats(0.01, 0.6))
def test_a_normal_parses_exactly_when_its_truncated_support_is_valid(mean, rel):
    text = f"mt=normal({mean!r}kg, {rel * 100!r}%)"
    if mean * (1 - 3 * rel) > 0:
        space = parse_vary(text, P0)
        lo, hi = space.factors[0].bounds
        assert lo == pytest.approx(mean * (1 - 3 * rel)) and hi == pytest.approx(mean * (1 + 3 * rel))
    elif mean * (1 - 3 * rel) < -1e-9 * mean:
        with pytest.raises(ValueError, match="support"):
            parse_vary(text, P0)


def test_valid_ranges_still_give_no_failed_rows():
    """The paper's own uncertainty passes the check, and every sampled plant is valid."""
    from ehservo.robust.design import sample_design

    plant = BenchPlant()
    space = parse_vary("beta_e=±30%,mt=20..60kg,Ps=4..6MPa,coulomb_force=50..250N", plant.params, plant.bench)
    design = sample_design(space, 64, seed=3)
    for row in design.values:
        assert space.apply(plant, row).params.mt == row[1]  # apply raises on an invalid draw
