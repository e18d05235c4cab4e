"""The command line: files written, repeatability, one-line errors with exit 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

from ehservo.cli import main
from ehservo.sim.timeseries import read_timeseries_csv


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_simulate_writes_all_files(tmp_path, capsys):
    code, out, err = run_cli(capsys, "simulate", "--plant", "linear5", "--controller", "pid",
                             "--gains", "kp=6", "--reference", "sine:amp=20mm,omega=0.4pi",
                             "--duration", "6", "--ts", "1ms", "--out", str(tmp_path))
    assert code == 0, err
    assert err == ""
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t [s]", "r [m]", "y [m]", "u [V]", "e [m]"]
    assert "x_pos [m]" in header and "i_valve [A]" in header
    data = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    assert data.shape == (6001, len(header))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert {"amplitude_attenuation_pct", "phase_lag_deg", "iae", "ise", "itae", "rmse_m",
            "max_abs_error_m", "control_total_variation_v", "chattering_index"} == set(metrics)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["controller"]["gains"]["kp"] == 6.0 and run["ts_s"] == 0.001 and run["duration_s"] == 6.0
    assert (tmp_path / "response.png").stat().st_size > 10_000


def test_step_metrics_keys_and_config_repeat(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    code, *_ = run_cli(capsys, "simulate", "--reference", "step:final=20mm,at=1s", "--duration", "3",
                       "--out", str(first))
    assert code == 0
    metrics = json.loads((first / "metrics.json").read_text())
    assert {"rise_time_s", "peak_time_s", "overshoot_pct", "settling_time_s", "steady_state_value_m",
            "steady_state_error_m"} <= set(metrics)
    assert "phase_lag_deg" not in metrics
    code, *_ = run_cli(capsys, "simulate", "--config", str(first / "run.json"), "--out", str(second))
    assert code == 0
    assert (first / "timeseries.csv").read_bytes() == (second / "timeseries.csv").read_bytes()
    # an explicit option overrides the stored configuration
    third = tmp_path / "c"
    code, *_ = run_cli(capsys, "simulate", "--config", str(first / "run.json"), "--gains", "kp=2",
                       "--out", str(third))
    assert code == 0
    assert json.loads((third / "run.json").read_text())["controller"]["gains"]["kp"] == 2.0


def test_params_file(tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text('[plant]\nmt = 50.0\n[controller]\nkind = "pid"\ngains = { kp = 3.0 }\n')
    code, *_ = run_cli(capsys, "simulate", "--params", str(params), "--duration", "1", "--out", str(tmp_path / "o"))
    assert code == 0
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["plant"]["parameters"]["mt"] == 50.0 and run["controller"]["gains"]["kp"] == 3.0


@pytest.mark.parametrize("args, fragment", [
    (["--plant", "linear7"], "--plant: unknown plant 'linear7'"),
    (["--controller", "lqr"], "--controller: unknown controller 'lqr'"),
    (["--reference", "step:final=20,at=1s"], "final: '20' has no unit"),
    (["--reference", "ramp:final=20mm"], "--reference"),
    (["--reference", "sine:amp=20mm"], "omega"),
    (["--duration", "0"], "--duration"),
    (["--duration", "ten"], "--duration"),
    (["--ts", "3ms"], "does not divide"),
    (["--gains", "kp=-1"], "kp: must be >= 0"),
    (["--gains", "kp"], "--gains: gains: malformed item"),
    (["--gains", "gain=3"], "unknown gain(s) gain"),
    (["--estimator", "kalmanfoo"], "--estimator: unknown estimator 'kalmanfoo'"),
    (["--params", "/nonexistent/p.toml"], "cannot read"),
    (["--config", "/nonexistent/run.json"], "cannot read"),
    (["--bogus"], "No such option"),
])
def test_errors_are_one_line_exit_2(tmp_path, capsys, args, fragment):
    code, out, err = run_cli(capsys, "simulate", "--duration", "1", *args, "--out", str(tmp_path / "o"))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert fragment in lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("content, fragment", [
    ("[plant]\nmt = -3\n", "[plant]: mt: must be > 0"),
    ("[plant]\nmass = 3\n", "unknown parameter(s) mass"),
    ("[plnt]\n", "unknown table(s) plnt"),
    ("[plant\n", "not valid TOML"),
    ('[controller]\nkind = "pid"\ngains = { kp = "x" }\n', "kp: must be a real number"),
    ('[controller]\nkind = "pid"\ngains = 3\n', "[controller]: gains must be a table"),
    ('[estimator]\nkind = "kalman"\n', "[estimator]: kind must be one of"),
    ('[estimator]\nkind = "observer"\noptions = 3\n', "[estimator]: options must be a table"),
    ('[estimator]\nkind = "fd"\norder = 3\n', "[estimator]: unknown key(s) order"),
])
def test_bad_params_file_names_file_and_key(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    code, _, err = run_cli(capsys, "simulate", "--params", str(path), "--out", str(tmp_path / "o"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "bad.toml" in err and fragment in err


def test_console_script_entry_point(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ehservo.cli", "simulate", "--reference", "step:final=1",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: ") and len(proc.stderr.strip().splitlines()) == 1


def test_help_and_version(capsys):
    code, out, _ = run_cli(capsys, "--help")
    assert code == 0 and "simulate" in out
    code, out, _ = run_cli(capsys, "--version")
    assert code == 0 and "ehservo" in out


def test_bench_load_round_trips_through_run_json(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--load", "step:final=1.5kN,at=0.5s",
                           "--duration", "1", "--out", str(first))
    assert code == 0, err
    run = json.loads((first / "run.json").read_text())
    assert run["load_n"] == {"kind": "step", "final": 1500.0, "at": 0.5, "initial": 0.0}
    columns, units = read_timeseries_csv(first / "timeseries.csv")
    f_l, t = columns["F_L"], columns["t"]
    assert units["F_L"] == "N" and units["t"] == "s"
    np.testing.assert_array_equal(f_l, np.where(t >= 0.5, 1500.0, 0.0))
    code, *_ = run_cli(capsys, "simulate", "--config", str(first / "run.json"), "--out", str(second))
    assert code == 0
    assert (first / "timeseries.csv").read_bytes() == (second / "timeseries.csv").read_bytes()


@pytest.mark.parametrize("load", ["5kg", "500", "step:final=2mm"])
def test_bad_load_is_one_line_error(tmp_path, capsys, load):
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--load", load, "--out", str(tmp_path))
    assert code == 2 and err.startswith("error: --load:") and len(err.strip().splitlines()) == 1


def test_bench_table_in_params_file(tmp_path, capsys):
    params = tmp_path / "b.toml"
    params.write_text("[plant]\nmt = 30.0\n[bench]\nfriction = false\ncoulomb_force = 150.0\nstatic_force = 190.0\n")
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--params", str(params), "--duration", "1",
                           "--out", str(tmp_path / "o"))
    assert code == 0, err
    plant = json.loads((tmp_path / "o" / "run.json").read_text())["plant"]
    assert plant["bench"]["friction"] is False and plant["bench"]["coulomb_force"] == 150.0
    assert plant["parameters"]["mt"] == 30.0
    code, _, err = run_cli(capsys, "simulate", "--plant", "linear3", "--params", str(params),
                           "--out", str(tmp_path / "p"))
    assert code == 2 and "[bench] table applies to the bench plant only" in err
    params.write_text("[bench]\nfrixion = false\n")
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--params", str(params),
                           "--out", str(tmp_path / "q"))
    assert code == 2 and "b.toml [bench]: unknown key(s) frixion" in err and len(err.strip().splitlines()) == 1


def test_tuned_flag_uses_the_shipped_gains(tmp_path, capsys):
    import tomllib
    from importlib.resources import files

    shipped = tomllib.loads(files("ehservo.study").joinpath("data/tuned.toml").read_text())
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--controller", "dsvsc", "--tuned",
                           "--duration", "2", "--out", str(tmp_path / "t"))
    assert code == 0, err
    gains = json.loads((tmp_path / "t" / "run.json").read_text())["controller"]["gains"]
    assert gains.pop("feedforward") is True  # the default switch (issue 21), not a tuned gain
    assert gains == pytest.approx(shipped["dsvsc"]["gains"])
    # the class defaults are designed on the linear model and chatter on the bench (issue 10): without
    # gains the bench selects its own DSVSC default (ehservo.control.defaults), which does not
    from ehservo.control.defaults import plant_defaults

    code, *_ = run_cli(capsys, "simulate", "--plant", "bench", "--controller", "dsvsc", "--duration", "2",
                       "--out", str(tmp_path / "d"))
    assert code == 0
    default_gains = json.loads((tmp_path / "d" / "run.json").read_text())["controller"]["gains"]
    assert default_gains.pop("feedforward") is True
    assert default_gains == pytest.approx(plant_defaults("bench", "dsvsc"))
    tv_tuned = json.loads((tmp_path / "t" / "metrics.json").read_text())["control_total_variation_v"]
    tv_default = json.loads((tmp_path / "d" / "metrics.json").read_text())["control_total_variation_v"]
    with capsys.disabled():
        print(f"\nbench, 20 mm step, 2 s: control TV tuned {tv_tuned:.1f} V, bench default {tv_default:.1f} V")
    assert tv_tuned < 500.0 and tv_default < 500.0  # the class defaults: about 12,600 V over 3 s
    code, _, err = run_cli(capsys, "simulate", "--controller", "pid", "--tuned", "--out", str(tmp_path / "p"))
    assert code == 2 and "no shipped tuned gains for 'pid'" in err
