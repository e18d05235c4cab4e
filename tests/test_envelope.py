"""The identification's envelope (issue 20): identify measures what its data exercised,
and simulate / tune / robustness say when a run leaves it (ehservo.sim.envelope, ehservo.identify.envelope)."""

from __future__ import annotations

import csv
import json
import tomllib

import numpy as np
import pytest

from ehservo.cli import main
from ehservo.sim.envelope import MARGIN, Envelope, exceeded, messages
from ehservo.sim.config import read_params_file


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def column(path, name):
    with open(path, newline="") as f:
        rows = list(csv.reader(row for row in f if not row.startswith("#")))
    head = [h.split(" [")[0] for h in rows[0]]
    return np.array([float(r[head.index(name)]) for r in rows[1:]])


TIGHT = "[envelope]\ncommand = 2.0\nspool_position = 0.2\nspool_speed = 5.0\npiston_speed = 0.05\n"
WIDE = "[envelope]\ncommand = 1e3\nspool_position = 1e3\nspool_speed = 1e6\npiston_speed = 1e3\n"


# ------------------------------------------------------------------------------------------ unit
def test_exceeded_uses_the_margin_and_marks_unexercised_quantities():
    env = Envelope(command=2.0, spool_position=0.0, spool_speed=5.0, piston_speed=0.05)
    out = exceeded(env, {"command": 2.0 * MARGIN, "spool_speed": 5.0 * MARGIN * 1.001})
    assert list(out) == ["spool_speed"] and out["spool_speed"]["identified"] == 5.0
    assert out["spool_speed"]["ratio"] == pytest.approx(MARGIN * 1.001, rel=1e-12)
    out = exceeded(env, {"spool_position": 0.3, "piston_speed": 0.0})
    assert out == {"spool_position": {"run": 0.3, "identified": 0.0, "ratio": None}}
    (line,) = messages(out)
    assert "spool opening 0.3 (never exercised)" in line
    assert messages({}) == []


@pytest.mark.parametrize("table, match", [
    ("[envelope]\ncommand = 2.0\n", r"\[envelope\]: missing key\(s\) piston_speed, spool_position, spool_speed"),
    (TIGHT.replace("5.0", "-5.0"), r"\[envelope\].*spool_speed: must be >= 0 \(got -5.0\)"),
    (TIGHT + "torque = 3.0\n", r"\[envelope\].*unknown key"),
])
def test_bad_envelope_tables_are_refused_naming_the_key(tmp_path, table, match):
    path = tmp_path / "p.toml"
    path.write_text(table)
    with pytest.raises(ValueError, match=match):
        read_params_file(path)


# ------------------------------------------------------------------------------------------ identify
def test_identify_writes_the_envelope_its_records_exercised(tmp_path, capsys):
    """command = max |u| of the record (read back with csv), spool and piston peaks = the
    states of the run that made the record (the identified model is the true one here up
    to beta_e, which leaves the spool and piston speeds of a position loop unchanged)."""
    rec = tmp_path / "rec"
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--controller", "pid", "--gains", "kp=4,ki=0.5",
                           "--estimator", "fd", "--reference", "sine:amp=10mm,omega=4pi", "--duration", "0.6",
                           "--out", rec)
    assert code == 0, err
    series = rec / "timeseries.csv"
    fit = tmp_path / "fit"
    code, _, err = run_cli(capsys, "identify", "--plant", "bench", "--controller", "pid", "--gains",
                           "kp=4,ki=0.5", "--estimator", "fd", "--quiet", "--data", series, "--free", "beta_e",
                           "--iterations", "0", "--max-evals", "4", "--no-pressures", "--out", fit)
    assert code == 0, err
    env = tomllib.loads((fit / "identified.toml").read_text())["envelope"]
    assert env == json.loads((fit / "fit.json").read_text())["envelope"]
    assert env["command"] == pytest.approx(np.max(np.abs(column(series, "u"))), rel=1e-9)
    assert env["spool_speed"] == pytest.approx(np.max(np.abs(column(series, "spool_vel"))), rel=0.05)
    assert env["spool_position"] == pytest.approx(np.max(np.abs(column(series, "spool_pos"))), rel=0.05)
    assert env["piston_speed"] == pytest.approx(np.max(np.abs(column(series, "x_vel"))), rel=0.05)
    assert 0.0 < env["spool_speed"] and 0.0 < env["piston_speed"]
    # the identification's own loop stays inside: simulate --params identified.toml does not warn
    again = tmp_path / "again"
    code, _, err = run_cli(capsys, "simulate", "--params", fit / "identified.toml", "--controller", "pid",
                           "--gains", "kp=4,ki=0.5", "--estimator", "fd", "--reference", "sine:amp=10mm,omega=4pi",
                           "--duration", "0.6", "--out", again)
    assert code == 0, err
    assert "envelope" not in err
    assert json.loads((again / "metrics.json").read_text())["envelope_exceeded"] == {}


# ------------------------------------------------------------------------------------------ readers
def test_simulate_warns_when_the_run_leaves_the_envelope(tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[bench]\ncoulomb_force = 100.0\n" + TIGHT)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "simulate", "--params", params, "--controller", "smc", "--reference",
                           "step:final=20mm,at=0.02s", "--duration", "0.3", "--out", out)
    assert code == 0, err
    lines = [line for line in err.splitlines() if "envelope" in line]
    assert len(lines) == 1 and lines[0].startswith("warning: the run leaves the identified envelope: ")
    excess = json.loads((out / "metrics.json").read_text())["envelope_exceeded"]
    series = out / "timeseries.csv"
    peak = np.max(np.abs(column(series, "spool_vel")))
    assert excess["spool_speed"]["run"] == pytest.approx(peak, rel=1e-9)
    assert excess["spool_speed"]["ratio"] == pytest.approx(peak / 5.0, rel=1e-9) and peak > 5.0 * MARGIN
    assert f"spool speed {peak:.3g} 1/s" in lines[0]
    wide = tmp_path / "wide.toml"
    wide.write_text("[bench]\ncoulomb_force = 100.0\n" + WIDE)
    code, _, err = run_cli(capsys, "simulate", "--params", wide, "--controller", "smc", "--reference",
                           "step:final=20mm,at=0.02s", "--duration", "0.3", "--out", tmp_path / "wide")
    assert code == 0 and "envelope" not in err


def test_tune_carries_the_envelope_and_warns_for_the_tuned_controller(tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[bench]\ncoulomb_force = 100.0\n" + TIGHT)
    out = tmp_path / "tune"
    code, _, err = run_cli(capsys, "tune", "--controller", "pid", "--params", params, "--agents", "3",
                           "--iterations", "1", "--duration", "1.3s", "--quiet", "--out", out)
    assert code == 0, err
    tuned = tomllib.loads((out / "tuned.toml").read_text())
    assert tuned["envelope"] == tomllib.loads(TIGHT)["envelope"]
    assert read_params_file(out / "tuned.toml")["envelope"] == Envelope(2.0, 0.2, 5.0, 0.05)
    warned = [line for line in err.splitlines() if "leaves the identified envelope" in line]
    assert warned and all(line.startswith("warning: the tuned pid on scenario ") for line in warned)


def test_robustness_warns_for_its_nominal_run(tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[bench]\ncoulomb_force = 100.0\n[controller]\nkind = \"smc\"\n" + TIGHT)
    code, _, err = run_cli(capsys, "robustness", "--params", params, "--vary", "mt=±10%", "--samples", "2",
                           "--duration", "0.3", "--reference", "step:final=20mm,at=0.02s", "--workers", "1",
                           "--quiet", "--out", tmp_path / "rob")
    assert code == 0, err
    assert [line for line in err.splitlines() if line.startswith(
        "warning: the study's nominal run leaves the identified envelope: ")]
