"""``--plant fmu:PATH``: co-simulation FMUs as plants, and the errors of bad input.

* an exported ehservo bench FMU as ``--plant fmu:`` gives ehservo's compiled closed loop bit for
  bit (the same controller and observer kernels and DAQ around the same plant);
* a toy cylinder FMU written here in C (tests/c/toy_cylinder.c, its own hand-written FMI code and
  model description) runs in ``simulate`` and in a small ``tune`` with ``--fmu-io`` mapping its
  variables, and the closed loop agrees with an independent computation of the same loop;
* bad input gives one ``error:`` line each: not an FMU, an FMU without the mapped variables, a
  model-exchange-only FMU, no C compiler for ``export``.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from export_support import HERE, same_bits
from ehservo.cli import main
from ehservo.control import PID, SMC
from ehservo.export.build import compile_shared
from ehservo.export.fmu import FMI_HEADERS, _fmi_headers, plant_fmu_model, write_fmu
from ehservo.export.fmu_plant import FmuIO, FmuPlant, simulate_fmu_plant
from ehservo.model.bench import BenchPlant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.estimators import FiniteDifference
from ehservo.sim.signals import Step
from ehservo.sim.simulation import default_daq, simulate
from ehservo.sim.timeseries import read_timeseries_csv

TOY_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="toy_cylinder" guid="{{8c4e810f-3df3-4a00-8276-176fa3c9f000}}"
  generationTool="hand-written" numberOfEventIndicators="0">
  {interface}
  <ModelVariables>
    <ScalarVariable name="rod_pos" valueReference="0" causality="output" variability="continuous" initial="exact"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="rod_vel" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="valve_cmd" valueReference="2" causality="input" variability="continuous"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="kv" valueReference="3" causality="parameter" variability="fixed"><Real start="0.1"/></ScalarVariable>
    <ScalarVariable name="tau" valueReference="4" causality="parameter" variability="fixed"><Real start="0.01"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1" dependencies=""/><Unknown index="2" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>
"""
CS = '<CoSimulation modelIdentifier="toy_cylinder" canHandleVariableCommunicationStepSize="true"/>'
ME = '<ModelExchange modelIdentifier="toy_cylinder"/>'
IO = "u=valve_cmd,y=rod_pos"


def _toy(folder: Path, interface: str, name: str) -> Path:
    for h, text in _fmi_headers().items():
        (folder / h).write_text(text)
    so = folder / "toy_cylinder.so"
    if not so.exists():
        compile_shared([HERE / "c" / "toy_cylinder.c"], so, include=[folder])
    path = folder / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", TOY_XML.format(interface=interface))
        z.write(so, "binaries/linux64/toy_cylinder.so")
    return path


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmus")
    return {"toy": _toy(folder, CS, "toy.fmu"), "me": _toy(folder, ME, "toy_me.fmu"),
            "bench": write_fmu(plant_fmu_model(BenchPlant(), 1e-3), folder / "bench.fmu")}


def cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_bench_fmu_as_plant_reproduces_the_compiled_loop(fmus):
    """SMC with the observer, the bench's 12-bit DAQ with noise and delay: bit for bit."""
    plant = BenchPlant()
    ref = Step(final=0.02, at=0.1)
    res = simulate(plant, SMC(), ref, duration=1.0, ts=1e-3, daq=default_daq(plant), rng=5,
                   integrator="rk4")  # the bench FMU integrates with RK4 x10
    fmu = simulate_fmu_plant(FmuPlant(fmus["bench"], params=plant.params), SMC(), ref, duration=1.0, ts=1e-3,
                             daq=default_daq(plant), rng=5)
    assert same_bits(fmu.y, res.y) and same_bits(fmu.u, res.u)
    assert same_bits(fmu.signals["y_meas"], res.signals["y_meas"])


def _toy_loop(kp: float, kf: float, u0: float, ts: float, n: int, r: float, at: int, kv=0.1, tau=0.01):
    """The toy plant under P control with the finite-difference state source, written out here:
    e = Kf (r - y) (FD's y is the measurement itself), u = clip(kp e), exact lag step."""
    x = v = 0.0
    ys, us = [], []
    for k in range(n):
        rk = r if k >= at else 0.0
        u = min(max(kp * (kf * rk - kf * x), -u0), u0)
        ys.append(x)
        us.append(u)
        vinf, e = kv * u, math.exp(-ts / tau)
        x, v = x + vinf * ts + (v - vinf) * tau * (1.0 - e), vinf + (v - vinf) * e
    return np.array(ys), np.array(us)


def test_toy_fmu_closed_loop_against_an_independent_loop(fmus):
    fp = FmuPlant(fmus["toy"], FmuIO(u="valve_cmd", y="rod_pos"))
    res = simulate_fmu_plant(fp, PID(kp=2.0), Step(final=0.02, at=0.1), duration=1.0, ts=1e-3,
                             estimator=FiniteDifference())
    m = SystemParameters()
    y, u = _toy_loop(2.0, m.Kf, m.u0, 1e-3, res.t.size, 0.02, 100)
    assert np.max(np.abs(res.y - y)) < 1e-12 and np.max(np.abs(res.u - u)) < 1e-9
    assert abs(res.y[-1] - 0.02) < 1e-4  # it tracks the step


def test_simulate_and_tune_with_the_toy_fmu(fmus, tmp_path, capsys):
    code, out, err = cli(capsys, "simulate", "--plant", f"fmu:{fmus['toy']}", "--fmu-io", IO, "--controller", "pid",
                         "--gains", "kp=2", "--duration", "1", "--reference", "step:final=20mm,at=0.1s",
                         "--out", str(tmp_path / "sim"))
    assert code == 0, err
    cols, _ = read_timeseries_csv(tmp_path / "sim" / "timeseries.csv")
    assert abs(cols["y"][-1] - 0.02) < 1e-4 and "rod_pos" in cols
    assert json.loads((tmp_path / "sim" / "run.json").read_text())["plant"]["kind"] == "fmu"
    code, out, err = cli(capsys, "tune", "--controller", "pid", "--plant", f"fmu:{fmus['toy']}", "--fmu-io", IO,
                         "--agents", "3", "--iterations", "2", "--duration", "1.5", "--quiet",
                         "--out", str(tmp_path / "tune"))
    assert code == 0, err
    assert "6 candidates" in out and "--plant fmu:" in out.splitlines()[-1]
    assert (tmp_path / "tune" / "tuned.toml").is_file()


@pytest.mark.parametrize("case", ["not_fmu", "missing_vars", "model_exchange", "bad_io"])
def test_bad_fmu_input_is_one_error_line(fmus, tmp_path, capsys, case):
    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    plant, io, words = {
        "not_fmu": (junk, [], "not an FMU"),
        "missing_vars": (fmus["toy"], [], "has no real input 'u'"),
        "model_exchange": (fmus["me"], ["--fmu-io", IO], "model-exchange-only"),
        "bad_io": (fmus["toy"], ["--fmu-io", "q=1"], "--fmu-io: unknown key 'q'"),
    }[case]
    code, out, err = cli(capsys, "simulate", "--plant", f"fmu:{plant}", *io, "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: ") and words in err, err
    assert not (tmp_path / "o").exists()


def test_missing_compiler_is_one_error_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no gcc, no cc
    monkeypatch.delenv("CC", raising=False)
    code, out, err = cli(capsys, "export", "fmu", "--plant", "bench", "--out", str(tmp_path / "b.fmu"))
    assert code == 2 and err.count("\n") == 1 and "install gcc" in err and "apt-get install gcc" in err
    code, out, err = cli(capsys, "export", "controller", "--plant", "bench", "--out", str(tmp_path / "c"))
    assert code == 2 and "install gcc" in err and not (tmp_path / "c").exists()


def test_export_cli_writes_valid_fmus_and_checked_c(tmp_path, capsys):
    code, out, err = cli(capsys, "export", "fmu", "--plant", "linear5", "--ts", "2ms", "--out", str(tmp_path / "l5.fmu"))
    assert code == 0, err
    assert "fmpy validation passed" in out
    from fmpy import read_model_description

    md = read_model_description(str(tmp_path / "l5.fmu"))
    assert float(md.defaultExperiment.stepSize) == 2e-3
    code, out, err = cli(capsys, "export", "controller", "--controller", "pid", "--plant", "linear3",
                         "--target", "fmu", "--out", str(tmp_path / "c"))
    assert code == 0, err
    assert "observer state source" in out and "bitwise equal" in out
    assert (tmp_path / "c" / "ehservo_pid_controller.fmu").is_file() and (tmp_path / "c" / "Makefile").is_file()
    names = zipfile.ZipFile(tmp_path / "c" / "ehservo_pid_controller.fmu").namelist()
    assert {f"sources/{h}" for h in FMI_HEADERS} <= set(names) and "sources/ehservo_controller.c" in names
    assert "binaries/linux64/ehservo_pid_controller.so" in names


def test_substeps_in_params_are_not_silently_ignored_on_an_fmu(fmus, tmp_path, capsys):
    """The FMU integrates with its exported sub-steps; a params file's [simulation] substeps
    cannot reach it: one warning line, and the run goes on."""
    params = tmp_path / "p.toml"
    params.write_text("[simulation]\nsubsteps = 40\n")
    code, out, err = cli(capsys, "simulate", "--plant", f"fmu:{fmus['toy']}", "--fmu-io", IO, "--controller", "pid",
                         "--gains", "kp=2", "--duration", "0.2", "--params", str(params),
                         "--out", str(tmp_path / "sim"))
    assert code == 0, err
    assert err.startswith(f"warning: --params: {params} [simulation] substeps is ignored on an FMU plant"), err
    assert err.count("\n") == 1


@pytest.mark.parametrize("command", ["simulate", "tune"])
def test_an_actuator_stage_on_an_fmu_plant_is_refused_not_dropped(fmus, tmp_path, capsys, command):
    """The FMU plant's master loop has no actuator stage: a dead-band inverse or integral
    action asked for must be refused in one line, not silently left out of every run."""
    params = tmp_path / "p.toml"
    params.write_text("[actuator]\ndeadband = 0.8\n")
    words = {"simulate": ["simulate", "--controller", "pid", "--gains", "kp=2", "--duration", "0.2"],
             "tune": ["tune", "--controller", "pid", "--agents", "3", "--iterations", "1", "--duration", "1.5",
                      "--quiet"]}[command]
    code, out, err = cli(capsys, *words, "--plant", f"fmu:{fmus['toy']}", "--fmu-io", IO, "--params", str(params),
                         "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: ") and "actuator" in err, err
    assert not (tmp_path / "o").exists()
