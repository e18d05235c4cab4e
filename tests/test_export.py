"""Exported controllers (C99) and FMUs against ehservo's own closed loop.

* the controller C, compiled with gcc -std=c99 -Wall -Werror -ffp-contract=off, replays the
  reference and measured positions of ehservo runs (the paper's step and sine, random references
  that hit the actuator limit and change sign) and returns ehservo's logged commands bit for bit;
* the plant FMUs, simulated by fmpy with the commands of an ehservo run (ideal DAQ), give its
  x_pos bit for bit (bench and linear5), and pass fmpy's validation;
* the controller FMU and the bench FMU co-simulated (a small Gauss-Seidel master over fmpy's
  FMU2Slave) give ehservo's closed loop bit for bit.
Everything is exported and compiled once per session.
"""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from export_support import HERE, ptr, same_bits
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave

from ehservo.control import make_controller
from ehservo.control.defaults import plant_defaults
from ehservo.export.build import compile_shared
from ehservo.export.controller import ControllerSetup, controller_sources, export_controller, record_golden
from ehservo.export.fmu import controller_fmu_model, plant_fmu_model, validate, write_fmu
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear5Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Observer
from ehservo.sim.signals import SampledReference, Sine, Step
from ehservo.sim.simulation import _reference_table, default_daq, default_estimator, simulate


CONTROLLERS = ("pid", "smc", "dsvsc")


def _setup(name: str, plant=None, daq=None) -> ControllerSetup:
    plant = plant or BenchPlant()
    ctrl = make_controller(name, plant_defaults(plant.name, name) or {})
    return ControllerSetup(ctrl, plant, default_estimator(plant), daq or default_daq(plant), plant.params, 1e-3)


class Exported:
    def __init__(self, setup, folder):
        self.setup, self.folder = setup, folder
        export_controller(setup, folder, duration=1.0)
        lib = compile_shared([HERE / "c" / "ehs_run.c", folder / "ehservo_controller.c"], folder / "libctrl.so",
                             include=[folder])
        self.lib = ctypes.CDLL(str(lib))
        self.lib.ehs_run.argtypes = [ctypes.c_long] + [ctypes.POINTER(ctypes.c_double)] * 3

    def replay(self, rows: np.ndarray) -> np.ndarray:
        ref = np.ascontiguousarray(rows[:, :4])
        y = np.ascontiguousarray(rows[:, 4])
        u = np.zeros(rows.shape[0])
        self.lib.ehs_run(rows.shape[0], ptr(ref), ptr(y), ptr(u))
        return u


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """pid, smc and dsvsc with the bench's observer and 12-bit DAQ with delay, compiled."""
    return {n: Exported(_setup(n), tmp_path_factory.mktemp(f"c_{n}")) for n in CONTROLLERS}


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("case", ["step", "sine"])
def test_controller_c_replays_the_paper_cases(exported, name, case):
    ex = exported[name]
    ref = Step(final=0.02, at=0.1) if case == "step" else Sine(amplitude=0.02, omega=0.4 * np.pi)
    rows = record_golden(ex.setup, ref, duration=1.0)
    assert same_bits(ex.replay(rows), rows[:, 5])


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(CONTROLLERS), seed=st.integers(0, 2**31), spacing=st.sampled_from([0.02, 0.05]),
       noise=st.sampled_from([0.0, 10.0 / 4096, 0.05]))
def test_controller_c_replays_random_runs(exported, name, seed, spacing, noise):
    """Random references (fast splines to +/-0.8 stroke) and sensor noise: the command saturates and
    changes sign; the C still returns every logged command bit for bit."""
    ex = exported[name]
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, 0.5 + spacing, spacing)
    values = rng.uniform(-0.08, 0.08, times.size)
    values[0] = 0.0
    setup = ex.setup
    res = simulate(setup.plant, setup.controller, SampledReference(times, values), duration=0.5, ts=setup.ts,
                   estimator=setup.estimator, daq=Daq(**{**setup.daq.to_dict(), "noise_rms": noise}),
                   model=setup.model, rng=seed)
    rows = np.column_stack([_reference_table(SampledReference(times, values), 0.5, setup.ts),
                            res.signals["y_meas"], res.u])
    u = ex.replay(rows)
    assert same_bits(u, res.u)
    assert np.any(np.abs(res.u) == setup.model.u0) or name == "dsvsc"  # the limit was hit (DSVSC avoids it)
    assert np.any(res.u > 0) and np.any(res.u < 0)


def test_make_check_runs_the_golden_vectors(exported):
    """The export's own Makefile: the double build bitwise, the float build within its tolerance."""
    folder = exported["smc"].folder
    proc = subprocess.run(["make", "-s", "check"], cwd=folder, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 6 and all(line.endswith("ok") for line in lines)
    assert all(" 0 not bitwise equal" in line for line in lines[:3])


def test_make_check_fails_on_a_wrong_golden_vector(exported, tmp_path):
    import shutil

    folder = tmp_path / "c"
    shutil.copytree(exported["pid"].folder, folder)
    lines = (folder / "golden.txt").read_text().splitlines()
    row = lines[200].split()
    row[5] = repr(float(row[5]) + 1e-12)
    lines[200] = " ".join(row)
    (folder / "golden.txt").write_text("\n".join(lines) + "\n")
    proc = subprocess.run(["make", "-s", "check"], cwd=folder, capture_output=True, text=True)
    assert proc.returncode != 0 and "FAIL" in proc.stdout


def test_header_declares_the_api(exported):
    text = (exported["dsvsc"].folder / "ehservo_controller.h").read_text()
    assert "void ehs_controller_init(ehs_controller *c);" in text
    assert "double ehs_controller_step(ehs_controller *c, const double ref[4], double y_meas);" in text
    assert "#define EHS_TS 0.001" in text and "[V/V, V s/V, V s^2/V]" in text


# ------------------------------------------------------------------------------- plant FMUs
@pytest.fixture(scope="session")
def plant_fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu")
    return {p.name: write_fmu(plant_fmu_model(p, 1e-3), folder / f"{p.name}.fmu")
            for p in (BenchPlant(), Linear5Plant(SystemParameters()))}


@pytest.mark.parametrize("name", ["bench", "linear5"])
def test_plant_fmu_is_valid_and_reproduces_ehservo(plant_fmus, name):
    path = plant_fmus[name]
    assert validate(path) == []
    plant = BenchPlant() if name == "bench" else Linear5Plant(SystemParameters())
    res = simulate(plant, make_controller("pid", {"kp": 5.0}), Sine(amplitude=0.02, omega=2 * np.pi),
                   duration=1.0, ts=1e-3, estimator=Observer(), daq=Daq(), integrator="rk4")  # the FMU's
    u = np.zeros(res.t.size, dtype=[("time", np.float64), ("u", np.float64)])
    u["time"], u["u"] = res.t, res.u
    out = simulate_fmu(str(path), start_time=0.0, stop_time=float(res.t[-1]), step_size=1e-3, output_interval=1e-3,
                       input=u, output=["x_pos"])
    assert np.allclose(out["time"], res.t, rtol=0, atol=1e-12)
    assert same_bits(out["x_pos"], res.y)  # bitwise (-ffp-contract=off), so also within 1e-9 m


def test_plant_fmu_model_description(plant_fmus):
    md = read_model_description(str(plant_fmus["bench"]))
    by = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "output"] == list(BenchPlant.state_names)
    assert by["u"].causality == "input" and by["u"].unit == "V" and by["F_load"].unit == "N"
    assert by["Ps"].variability == "tunable" and by["Ps"].unit == "Pa" and float(by["Ps"].start) == \
        BenchPlant().params.Ps
    assert md.coSimulation is not None and md.modelExchange is None
    assert float(md.defaultExperiment.stepSize) == 1e-3


def _slave(path, name):
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, vr


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_fmu_closes_the_loop_with_the_bench_fmu(plant_fmus, tmp_path, name):
    """Gauss-Seidel master: controller step at t_k from x_pos(t_k), then the plant over [t_k, t_k+ts]
    with the delayed command (u_applied); the bench's 12-bit DAQ with one sample of delay, no noise."""
    daq = Daq(delay_samples=1, adc_bits=12, dac_bits=12)
    setup = _setup(name, daq=daq)
    ctrl_fmu = write_fmu(controller_fmu_model(setup, controller_sources(setup)), tmp_path / "ctrl.fmu")
    assert validate(ctrl_fmu) == []
    ref = Step(final=0.02, at=0.1)
    res = simulate(setup.plant, setup.controller, ref, duration=1.0, ts=1e-3, estimator=setup.estimator, daq=daq,
                   integrator="rk4")  # the bench FMU integrates with RK4 x10
    table = _reference_table(ref, 1.0, 1e-3)
    p, pv = _slave(plant_fmus["bench"], "plant")
    c, cv = _slave(ctrl_fmu, "controller")
    ys, us = np.zeros(res.t.size), np.zeros(res.t.size)
    for k in range(res.t.size):
        t = k * 1e-3
        ys[k] = p.getReal([pv["x_pos"]])[0]
        c.setReal([cv["r"], cv["r_dot"], cv["r_ddot"], cv["r_dddot"], cv["y_meas"]], [*map(float, table[k]), ys[k]])
        c.doStep(t, 1e-3)
        us[k], ua = c.getReal([cv["u"], cv["u_applied"]])
        p.setReal([pv["u"]], [ua])
        p.doStep(t, 1e-3)
    for s in (p, c):
        s.terminate()
        s.freeInstance()
    assert same_bits(ys, res.y) and same_bits(us, res.u)
