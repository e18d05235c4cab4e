"""The actuator-path stage (dead-band inverse, integral action) in the exported controller C.

* the C dead-band inverse equals the numba one (``ehservo.sim.actuator.deadband_inverse``) bit
  for bit on random inputs, inside and outside the band;
* PID, SMC and DSVSC with the bench's observer and 12-bit DAQ with delay, on a bench with an
  overlapped spool, with the dead-band inverse and integral action (small clamp, so that the
  clamp and the anti-windup engage): the compiled C replays ehservo's runs (the paper's step
  and sine, random references with sensor noise that saturate and change sign) and returns
  every logged command bit for bit; the stage demonstrably changes the commands;
* ``export controller`` takes ``--deadband-inverse`` / ``--integral`` and a tuned file's
  ``[actuator]`` table, and its own ``make check`` passes;
* the controller FMU with the stage closes the loop with the bench FMU as ehservo does.
"""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from export_support import HERE, same_bits
from test_export import CONTROLLERS, Exported, _slave, _setup
from test_fmu_plant import cli
from ehservo.export.build import compile_shared
from ehservo.export.controller import ControllerSetup, controller_sources, record_golden
from ehservo.export.csource import layout_header, template
from ehservo.export.fmu import controller_fmu_model, plant_fmu_model, validate, write_fmu
from ehservo.model.bench import BenchPlant
from ehservo.model.bench_parameters import BenchParameters
from ehservo.sim.actuator import Actuator, deadband_inverse, lap_voltage
from ehservo.sim.daq import Daq
from ehservo.sim.signals import SampledReference, Sine, Step
from ehservo.sim.simulation import _reference_table, simulate

LAPPED = BenchPlant(bench=BenchParameters(spool_lap=0.02))


def _stage() -> Actuator:
    b = LAPPED.bench
    return Actuator(deadband=lap_voltage(b.spool_lap, b.rated_current, LAPPED.params.Ka), ki=4.0,
                    integral_limit=0.3)


def _with_stage(name: str) -> ControllerSetup:
    s = _setup(name, plant=LAPPED)
    return ControllerSetup(s.controller, s.plant, s.estimator, s.daq, s.model, s.ts, _stage())


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dbi")
    (folder / "ehs_kernels.h").write_text(template("ehs_kernels.h"))
    (folder / "ehs_layout.h").write_text(layout_header())
    (folder / "dbi.c").write_text('#include "ehs_kernels.h"\n'
                                  "double dbi(double u, double lap, double band)"
                                  " { return ehs_deadband_inverse(u, lap, band); }\n")
    lib = ctypes.CDLL(str(compile_shared([folder / "dbi.c"], folder / "libdbi.so", include=[folder])))
    lib.dbi.restype = ctypes.c_double
    lib.dbi.argtypes = [ctypes.c_double] * 3
    return lib


@settings(max_examples=300, deadline=None)
@given(u=st.floats(-20, 20, allow_nan=False), lap=st.floats(1e-4, 2.0), frac=st.floats(1e-3, 3.0))
def test_deadband_inverse_c_equals_numba(probe, u, lap, frac):
    band = lap * frac
    assert same_bits(np.array([probe.dbi(u, lap, band)]), np.array([deadband_inverse(u, lap, band)]))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return {n: Exported(_with_stage(n), tmp_path_factory.mktemp(f"stage_{n}")) for n in CONTROLLERS}


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("case", ["step", "sine"])
def test_controller_c_with_the_stage_replays_the_paper_cases(exported, name, case):
    ex = exported[name]
    ref = Step(final=0.02, at=0.1) if case == "step" else Sine(amplitude=0.02, omega=0.4 * np.pi)
    rows = record_golden(ex.setup, ref, duration=1.0)
    assert same_bits(ex.replay(rows), rows[:, 5])
    plain = simulate(LAPPED, ex.setup.controller, ref, duration=1.0, ts=1e-3, estimator=ex.setup.estimator,
                     daq=ex.setup.daq, model=ex.setup.model, rng=0)
    assert np.max(np.abs(plain.u - rows[:, 5])) > 0.05  # the stage is on: the commands differ


@settings(max_examples=6, deadline=None)
@given(name=st.sampled_from(CONTROLLERS), seed=st.integers(0, 2**31), noise=st.sampled_from([10.0 / 4096, 0.05]))
def test_controller_c_with_the_stage_replays_random_runs(exported, name, seed, noise):
    ex = exported[name]
    setup = ex.setup
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, 0.54, 0.03)
    values = rng.uniform(-0.08, 0.08, times.size)
    values[0] = 0.0
    ref = SampledReference(times, values)
    res = simulate(setup.plant, setup.controller, ref, duration=0.5, ts=setup.ts, estimator=setup.estimator,
                   daq=Daq(**{**setup.daq.to_dict(), "noise_rms": noise}), model=setup.model, rng=seed,
                   actuator=setup.actuator)
    rows = np.column_stack([_reference_table(ref, 0.5, setup.ts), res.signals["y_meas"], res.u])
    assert same_bits(ex.replay(rows), res.u)
    assert np.any(res.u > 0) and np.any(res.u < 0)


def test_export_cli_with_the_stage_and_make_check(tmp_path, capsys):
    params = tmp_path / "tuned.toml"
    params.write_text("[bench]\nspool_lap = 0.02\n[controller]\nkind = \"smc\"\n[actuator]\nki = 3.0\n")
    code, out, err = cli(capsys, "export", "controller", "--params", str(params), "--plant", "bench",
                         "--deadband-inverse", "auto", "--out", str(tmp_path / "c"))
    assert code == 0, err
    assert "and the actuator stage" in out and "bitwise equal" in out
    header = (tmp_path / "c" / "ehservo_controller.h").read_text()
    assert "dead-band inverse u_lap = " in header and "integral action ki = 3.0 1/s" in header
    proc = subprocess.run(["make", "-s", "check"], cwd=tmp_path / "c", capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert all(line.endswith("ok") for line in proc.stdout.splitlines())
    code, out, err = cli(capsys, "export", "controller", "--plant", "linear3", "--deadband-inverse", "auto",
                         "--out", str(tmp_path / "d"))
    assert code == 2 and err.startswith("error: --deadband-inverse: auto") and err.count("\n") == 1
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("name", ["pid", "dsvsc"])
def test_controller_fmu_with_the_stage_closes_the_loop(tmp_path, name):
    """The Gauss-Seidel master of test_export on the lapped bench, no noise: bit for bit."""
    daq = Daq(delay_samples=1, adc_bits=12, dac_bits=12)
    s = _setup(name, plant=LAPPED, daq=daq)
    setup = ControllerSetup(s.controller, s.plant, s.estimator, daq, s.model, s.ts, _stage())
    ctrl_fmu = write_fmu(controller_fmu_model(setup, controller_sources(setup)), tmp_path / "ctrl.fmu")
    plant_fmu = write_fmu(plant_fmu_model(LAPPED, 1e-3), tmp_path / "bench.fmu")
    assert validate(ctrl_fmu) == []
    ref = Step(final=0.02, at=0.1)
    res = simulate(LAPPED, setup.controller, ref, duration=0.6, ts=1e-3, estimator=setup.estimator, daq=daq,
                   actuator=setup.actuator, integrator="rk4")  # the bench FMU integrates with RK4 x10
    table = _reference_table(ref, 0.6, 1e-3)
    p, pv = _slave(plant_fmu, "plant")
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
    for sl in (p, c):
        sl.terminate()
        sl.freeInstance()
    assert same_bits(ys, res.y) and same_bits(us, res.u)
