"""identify on the command line: bad input (one error line, nothing written), the DAQ of
--params, several records, [simulation] substeps carried into simulate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ehservo.cli import main
from ehservo.identify.parameters import free_parameters, parse_bounds
from ehservo.model.bench import BenchPlant
from ehservo.sim.config import read_params_file


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _record(path, *, ts=1e-3, n=600, pressures=True, seed=0):
    gen = np.random.default_rng(seed)
    t = np.arange(n) * ts
    r = 0.01 * np.sin(2 * np.pi * 1.0 * t)
    cols = {"t [s]": t, "u [V]": 0.2 * np.sin(2 * np.pi * t), "y [m]": r + 1e-5 * gen.standard_normal(n),
            "r [m]": r}
    if pressures:
        cols["P1 [Pa]"] = 2.5e6 + 1e4 * gen.standard_normal(n)
        cols["P2 [Pa]"] = 2.5e6 + 1e4 * gen.standard_normal(n)
    np.savetxt(path, np.column_stack(list(cols.values())), delimiter=",", header=",".join(cols), comments="")
    return path


BASE = ["identify", "--plant", "bench", "--controller", "pid", "--gains", "kp=4,ki=0.5", "--estimator", "fd",
        "--quiet"]


@pytest.mark.parametrize("extra, message", [
    (["--free", "beta_e,mass"], "error: --free: free: mass: not a parameter; known: "),
    (["--free", "beta_e,mt", "--bounds", "mt=10..60m"], "error: --bounds: mt"),
    (["--free", "beta_e,mt", "--bounds", "spool_lap=-2..0.1"],
     "error: --bounds: bounds: spool_lap: need -1 < low < high < 1"),
    (["--free", "beta_e,mt", "--structures", "lap+gravity"], "error: --structures: structures: 'gravity'"),
])
def test_bad_options_one_line_nothing_written(tmp_path, capsys, extra, message):
    data = _record(tmp_path / "a.csv")
    out = tmp_path / "fit"
    code, stdout, err = run_cli(capsys, *BASE, "--data", data, *extra, "--out", out)
    assert code == 2
    assert err.startswith(message), err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_records_with_different_sample_rates_refused(tmp_path, capsys):
    a = _record(tmp_path / "a.csv")
    b = _record(tmp_path / "b.csv", ts=2e-3)
    out = tmp_path / "fit"
    code, _, err = run_cli(capsys, *BASE, "--data", a, "--data", b, "--free", "mt", "--out", out)
    assert code == 2 and not out.exists()
    assert err.strip() == (f"error: estimation records: {b} is sampled every 0.002 s, {a} every 0.001 s; estimation "
                           "records must share the sample rate")


def test_records_with_different_columns_refused(tmp_path, capsys):
    a = _record(tmp_path / "a.csv")
    b = _record(tmp_path / "b.csv", pressures=False)
    out = tmp_path / "fit"
    code, _, err = run_cli(capsys, *BASE, "--data", a, "--data", b, "--free", "mt", "--out", out)
    assert code == 2 and not out.exists()
    assert err.strip() == (f"error: estimation records: {b} has columns t, u, y, r, {a} has t, u, y, P1, P2, r; "
                           "estimation records must log the same columns")
    assert len(err.strip().splitlines()) == 1


def test_signed_bounds_and_units():
    box = parse_bounds("spool_lap=-0.05..0.1, mt=10..60kg, omega_sv=20..200Hz")
    assert box["spool_lap"] == (-0.05, 0.1)
    assert box["mt"] == (10.0, 60.0)
    assert box["omega_sv"] == pytest.approx((2 * np.pi * 20, 2 * np.pi * 200))
    with pytest.raises(ValueError, match="spool_lap: need -1 < low < high < 1"):
        parse_bounds("spool_lap=-0.1..1.0")
    with pytest.raises(ValueError, match="mt"):
        parse_bounds("mt=10..60N")
    free = free_parameters(BenchPlant(), ["spool_lap", "Ps", "xi_sv"], {"spool_lap": (-0.05, 0.1)})
    lap = free[0]
    assert lap.offset == 1.0 and lap.low == -0.05 and lap.high == 0.1
    # the default 0 lies inside the box: the fit starts there
    assert lap.start == 0.0
    assert [p.table for p in free] == ["bench", "plant", "plant"]


def test_simulation_substeps_table(tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[plant]\nmt = 30.0\n[simulation]\nsubsteps = 17\n")
    assert read_params_file(params)["substeps"] == 17
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--params", params, "--duration", "0.05",
                           "--out", out)
    assert code == 0, err
    assert json.loads((out / "run.json").read_text())["substeps"] == 17
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\nsubsteps = 0\n")
    with pytest.raises(ValueError, match=r"\[simulation\]: substeps: must be an integer >= 1 \(got 0\)"):
        read_params_file(bad)
    bad.write_text("[simulation]\nsteps = 3\n")
    with pytest.raises(ValueError, match="unknown key"):
        read_params_file(bad)


def test_daq_of_params_two_records_and_substeps_into_simulate(tmp_path, capsys):
    """--params with a [daq] table (it used to crash), two --data records in one fit, and a
    stiff identified plant whose sub-steps identified.toml carries to simulate --params."""
    from ehservo.identify.experiment import rk4_substeps

    rig = tmp_path / "rig.toml"
    rig.write_text("[plant]\nbeta_e = 4.0e9\n[daq]\nnoise_rms = 0.002\ndelay_samples = 1\n")
    runs = []
    for seed in (1, 2):
        out = tmp_path / f"run{seed}"
        code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--params", rig, "--estimator", "fd",
                               "--controller", "pid", "--gains", "kp=4,ki=0.5", "--substeps", "60",
                               "--reference", "sine:amp=10mm,omega=4pi", "--duration", "0.6", "--seed", seed,
                               "--out", out)
        assert code == 0, err
        runs.append(out / "timeseries.csv")
    start = tmp_path / "start.toml"
    start.write_text("[daq]\nnoise_rms = 0.002\ndelay_samples = 1\n")
    fit_dir = tmp_path / "fit"
    code, stdout, err = run_cli(capsys, *BASE, "--data", runs[0], "--data", runs[1], "--params", start,
                                "--free", "beta_e", "--bounds", "beta_e=2..6GPa", "--iterations", "0",
                                "--max-evals", "4", "--no-pressures", "--out", fit_dir)
    assert code == 0, err
    assert "Traceback" not in err
    report = json.loads((fit_dir / "fit.json").read_text())
    assert report["records"] == [str(runs[0]), str(runs[1])]
    assert "adequate" in report and report["structure"] == "default"
    identified = read_params_file(fit_dir / "identified.toml")
    need = rk4_substeps([BenchPlant(identified["params"])], 1e-3)
    assert need > BenchPlant.default_substeps
    assert identified["substeps"] == need == report["substeps"]
    assert "verdict:" in stdout
    out = tmp_path / "again"
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--params", fit_dir / "identified.toml",
                           "--duration", "0.05", "--out", out)
    assert code == 0, err
    assert json.loads((out / "run.json").read_text())["substeps"] == need
