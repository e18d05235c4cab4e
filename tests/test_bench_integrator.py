"""The bench integrators: adaptive Dormand-Prince 5(4) (default) and fixed RK4 (docs/bench.md).

Accuracy is checked against RK4 with many sub-steps (an independent, much finer
integration of the same right-hand side) with the tolerances of issue 23; RK4 against
the period-by-period chain of the unchanged ``bench_step``; determinism across batch
layout and thread count bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ehservo.control import PID, make_controller
from ehservo.control.defaults import plant_defaults
from ehservo.model.bench import BenchPlant
from ehservo.model.bench_adaptive import replay
from ehservo.model.integrator import DEFAULT_TOL, Integrator
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import FullState
from ehservo.sim.signals import Step
from ehservo.sim.simulation import SimulationError, simulate, simulate_batch

ROOT = Path(__file__).resolve().parents[1]
STATES = BenchPlant.state_names


def stiff_plant() -> BenchPlant:
    """Issue 23's stiff plant: beta_e = 1.6 GPa, dead volume 2 cm^3 (orifice eigenvalue 4e5 1/s)."""
    p = BenchPlant()
    return BenchPlant(p.params.replace(beta_e=1.6e9), replace(p.bench, dead_volume=2e-6))


def controller(name: str):
    return PID(kp=5.0) if name == "pid" else make_controller(name, plant_defaults("bench", name))


def states(res) -> np.ndarray:
    return np.column_stack([res.signals[n] for n in STATES])


def applied(res, daq: Daq) -> np.ndarray:
    """The commands the plant received over each period (the loop's delay line)."""
    d = daq.delay_samples
    return np.concatenate((np.zeros(d), res.u))[: res.u.size - 1]


# --------------------------------------------------------------------------- options
def test_integrator_options_resolve_and_refuse_mismatches():
    assert Integrator.resolve(None, None, None) == Integrator("dp54")  # the default (DEFAULT_METHOD)
    assert Integrator.resolve(None, None, 1e-6) == Integrator("dp54", tol=1e-6)  # a tol alone selects dp54
    assert Integrator.resolve(None, 7, None) == Integrator("rk4", 7)
    assert Integrator.resolve("rk4", None, None).substeps_used(10) == 10
    with pytest.raises(ValueError, match="substeps: only with integrator 'rk4'"):
        Integrator.resolve("dp54", 5, None)
    with pytest.raises(ValueError, match="tol: only with integrator 'dp54'"):
        Integrator.resolve("rk4", None, 1e-6)
    with pytest.raises(ValueError, match=r"tol: must be a number in \(0, 0.1\]"):
        Integrator("dp54", tol=0.0)
    with pytest.raises(ValueError, match="integrator: must be one of rk4, dp54"):
        Integrator("euler")
    with pytest.raises(ValueError, match="substeps"):
        simulate(BenchPlant(), PID(), Step(0.01), duration=0.1, substeps=0)


def test_run_config_records_the_integrator_and_tolerance():
    res = simulate(BenchPlant(), PID(kp=5.0), Step(0.01, at=0.01), duration=0.05, tol=3e-7)
    assert (res.config["integrator"], res.config["substeps"], res.config["tol"]) == ("dp54", None, 3e-7)
    res = simulate(BenchPlant(), PID(kp=5.0), Step(0.01, at=0.01), duration=0.05, integrator="rk4")
    assert (res.config["integrator"], res.config["substeps"], res.config["tol"]) == ("rk4", 10, None)


# --------------------------------------------------------------------------- rk4 as before
def test_rk4_is_the_chain_of_the_unchanged_bench_step_bit_for_bit():
    """integrator="rk4" (and substeps alone, the earlier calls) runs bench_step per period."""
    plant = BenchPlant()
    daq = Daq.bench()
    kw = dict(duration=0.4, load=Step(final=800.0, at=0.2))
    res = simulate(plant, PID(kp=5.0), Step(0.03, at=0.05), integrator="rk4", **kw)
    old = simulate(plant, PID(kp=5.0), Step(0.03, at=0.05), substeps=10, **kw)
    np.testing.assert_array_equal(res.y, old.y)
    np.testing.assert_array_equal(res.u, old.u)
    x = plant.initial_state()
    u, load = applied(res, daq), res.signals["F_L"]
    want = [x]
    for k in range(u.size):
        x = plant.step(x, u[k], 1e-3, load=load[k], substeps=10)
        want.append(x)
    np.testing.assert_array_equal(states(res), np.array(want))


def test_rk4_refuses_the_stiff_plant_and_dp54_runs_it():
    ref = Step(0.04, at=0.01)
    with pytest.raises(SimulationError):
        simulate(stiff_plant(), PID(kp=5.0), ref, duration=0.05, integrator="rk4")
    res = simulate(stiff_plant(), PID(kp=5.0), ref, duration=0.3, integrator="dp54")
    assert np.all(np.isfinite(states(res)))
    assert 0.03 < res.y[-1] < 0.04  # on its way to the step (accuracy: the tests below)


# --------------------------------------------------------------------------- accuracy
CASES = {
    "pid": ("pid", "default", 0.04, True),
    "smc": ("smc", "default", 0.04, True),
    "dsvsc": ("dsvsc", "default", 0.04, True),
    "end stop": ("pid", "default", 0.2, False),
    "stiff": ("pid", "stiff", 0.04, True),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_default_integrator_meets_01um_and_1kpa_against_fine_rk4(case):
    """Issue 23: closed loop, ideal DAQ; 40-mm step with a 2-kN load step, a run into the
    end stop, and the stiff plant (reference RK4 with 400 sub-steps, 200 otherwise)."""
    name, which, final, loaded = CASES[case]
    plant = stiff_plant() if which == "stiff" else BenchPlant()
    kw = dict(duration=0.8, daq=Daq(), load=Step(final=2e3, at=0.5) if loaded else None)
    ref = Step(final=final, at=0.05)
    fine = simulate(plant, controller(name), ref, integrator="rk4", substeps=400 if which == "stiff" else 200, **kw)
    res = simulate(plant, controller(name), ref, integrator="dp54", **kw)
    a, b = states(res), states(fine)
    assert np.max(np.abs(a[:, 0] - b[:, 0])) < 1e-7
    assert np.max(np.abs(a[:, 2:4] - b[:, 2:4])) < 1e3
    if which == "default" and not loaded:
        assert np.max(a[:, 0]) == plant.params.stroke  # reached the stop, not beyond


def bang_bang(n: int = 300) -> np.ndarray:
    """Full commands of alternating sign, 4-5 periods each: the piston reverses every few
    milliseconds, a chamber cavitates (P = 0) and the other reaches the supply (P = Ps)."""
    return np.where(np.sin(2.0 * np.pi * np.arange(n) / 9.0) >= 0.0, 10.0, -10.0)


def rk4_chain(plant: BenchPlant, u: np.ndarray, substeps: int) -> np.ndarray:
    """The states over the held commands ``u`` by ``bench_step`` with ``substeps`` RK4 sub-steps."""
    from ehservo.model.bench import bench_step

    pp = plant.pack(plant.params, 1e-3)
    s = tuple(plant.initial_state())
    out = [s]
    for v in u:
        s = bench_step(pp, s, float(v), 0.0, 1e-3, substeps)
        out.append(s)
    return np.array(out)


@pytest.fixture(scope="module")
def bang_bang_reference() -> np.ndarray:
    """RK4 x4000 on ``bang_bang``: x2000 differs from it by 2.6e-4 um and 0.13 Pa (measured)."""
    return rk4_chain(BenchPlant(), bang_bang(), 4000)


def test_pressure_bounds_are_contacts_located_within_the_tolerance(bang_bang_reference):
    """Open loop (no feedback hides an error), full reversing commands: both chambers reach
    both pressure bounds. dp54 redoes a step up to each bound like a stop and holds the
    pressure exactly there: measured 0.114 um / 0.097 kPa at the default tolerance. Before
    the bounds were contacts (projection only, restart of the stages) this run was off by
    98.6 um / 24.6 kPa, worse than RK4 x10 (33 um)."""
    plant = BenchPlant()
    ref = bang_bang_reference
    xs, _, _ = replay(plant.pack(plant.params, 1e-3), plant.initial_state(), bang_bang(), np.zeros(300), 1e-3,
                      DEFAULT_TOL)
    ps = plant.params.Ps
    for j in (2, 3):  # each chamber on each bound, exactly, in several periods
        assert np.sum(xs[:, j] == 0.0) >= 5 and np.sum(xs[:, j] == ps) >= 5
    assert np.max(np.abs(xs[:, 0] - ref[:, 0])) < 0.3e-6
    assert np.max(np.abs(xs[:, 2:4] - ref[:, 2:4])) < 0.3e3


def test_tolerance_controls_the_error(bang_bang_reference):
    """The error follows the tolerance down to the reference's own (the contacts do not put
    a floor under it): measured 0.255, 0.114, 0.0026, 0.0003 um at 1e-6 ... 1e-9."""
    plant = BenchPlant()
    err = []
    for tol in (1e-5, 1e-7, 1e-9):
        xs, _, _ = replay(plant.pack(plant.params, 1e-3), plant.initial_state(), bang_bang(), np.zeros(300), 1e-3,
                          tol)
        err.append(np.max(np.abs(xs[:, 0] - bang_bang_reference[:, 0])))
    assert err[0] > 3.0 * err[1] > 9.0 * err[2]
    assert err[2] < 0.01e-6


# --------------------------------------------------------------------------- the step kernel
command_sequences = st.lists(
    st.tuples(st.floats(-10.0, 10.0), st.integers(1, 60), st.floats(-4e3, 4e3)), min_size=1, max_size=6)


@settings(max_examples=25, deadline=None)
@given(segments=command_sequences, start=st.floats(-0.1, 0.1), stiff=st.booleans())
def test_random_commands_stay_admissible_and_close_to_fine_rk4(segments, start, stiff):
    plant = stiff_plant() if stiff else BenchPlant()
    u = np.concatenate([np.full(n, v) for v, n, _ in segments])
    load = np.concatenate([np.full(n, f) for _, n, f in segments])
    x0 = plant.initial_state(start)
    xs, nf, _ = replay(plant.pack(plant.params, 1e-3), x0, u, load, 1e-3, DEFAULT_TOL)
    assert np.all(np.isfinite(xs)) and nf >= 7 * u.size
    p = plant.params
    assert np.all((xs[:, 2:4] >= 0.0) & (xs[:, 2:4] <= p.Ps))
    assert np.all(np.abs(xs[:, 0]) <= p.stroke) and np.all(np.abs(xs[:, 4]) <= plant.bench.spool_max)
    x = x0
    ref = [x]
    for k in range(u.size):
        x = plant.step(x, u[k], 1e-3, load=load[k], substeps=400)
        ref.append(x)
    ref = np.array(ref)
    # open loop, no feedback to damp a difference: 1 um and 10 kPa over up to 360 periods
    assert np.max(np.abs(xs[:, 0] - ref[:, 0])) < 1e-6
    assert np.max(np.abs(xs[:, 2:4] - ref[:, 2:4])) < 1e4


# --------------------------------------------------------------------------- determinism
def test_batch_members_equal_single_runs_bit_for_bit():
    """Members with different step sequences (plants, gains) in one batch = separate runs."""
    base = BenchPlant()
    plants = [base, stiff_plant(), base.replace(dead_volume=5e-6), BenchPlant(base.params.replace(mt=60.0))]
    ctrls = [PID(kp=k) for k in (5.0, 3.0, 8.0, 4.0)]
    ref = Step(0.03, at=0.05)
    batch = simulate_batch(plants, ctrls, ref, duration=0.4, load=Step(final=1e3, at=0.2), integrator="dp54")
    for i, (p, c) in enumerate(zip(plants, ctrls)):
        one = simulate(p, c, ref, duration=0.4, load=Step(final=1e3, at=0.2), integrator="dp54")
        np.testing.assert_array_equal(batch.y[i], one.y)
        np.testing.assert_array_equal(batch.u[i], one.u)


_THREADS_SCRIPT = """
import hashlib, numpy as np
from dataclasses import replace
from ehservo.control import PID
from ehservo.model.bench import BenchPlant
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate_batch
b = BenchPlant()
plants = [b, BenchPlant(b.params.replace(beta_e=1.6e9), replace(b.bench, dead_volume=2e-6))] * 3
res = simulate_batch(plants, [PID(kp=k) for k in (3.0, 4.0, 5.0, 6.0, 7.0, 8.0)], Step(0.03, at=0.05),
                     duration=0.3, integrator="dp54")
assert not res.failed.any()
print(hashlib.sha256(res.y.tobytes() + res.u.tobytes()).hexdigest())
"""


def test_same_bits_on_one_and_two_threads():
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads, PYTHONPATH=str(ROOT / "src"))
        run = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], env=env, capture_output=True, text=True,
                             timeout=900)
        assert run.returncode == 0, run.stderr
        out.append(run.stdout.strip().splitlines()[-1])
    assert out[0] == out[1] and len(out[0]) == 64


_LAZY_SCRIPT = """
from ehservo.control import PID
from ehservo.model import bench, bench_adaptive
from ehservo.model.bench import BenchPlant
from ehservo.sim import _kernels
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate
simulate(BenchPlant(), PID(kp=3.0), Step(0.01, at=0.0), duration=0.005, integrator="rk4")
print(len(_kernels.run_one__bench_rk4__pid.signatures), len(bench.bench_step.signatures),
      len(bench_adaptive.dp54_period.signatures), len(bench_adaptive._period.signatures),
      len(_kernels.run_one__bench_dp54__pid.signatures))
"""


def test_an_rk4_run_compiles_no_dp54(tmp_path):
    """With an empty kernel cache, an RK4 bench run compiles its loop and RK4, not DP54: the
    dispatchers' signatures are what the process compiled (issue 21: a loop choosing the
    integrator at run time compiled both into every entry point)."""
    env = dict(os.environ, EHSERVO_CACHE_DIR=str(tmp_path), PYTHONPATH=str(ROOT / "src"))
    run = subprocess.run([sys.executable, "-c", _LAZY_SCRIPT], env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["1", "1", "0", "0", "0"]


# --------------------------------------------------------------------------- CLI
def run_cli(capsys, *args):
    from ehservo.cli import main

    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_cli_integrator_options_and_config_repeat(tmp_path, capsys):
    code, _, err = run_cli(capsys, "simulate", "--plant", "bench", "--integrator", "dp54", "--substeps", "4")
    assert code == 2 and err.startswith("error: --substeps: only with --integrator rk4")
    code, _, err = run_cli(capsys, "robustness", "--plant", "bench", "--substeps", "4", "--tol", "1e-6")
    assert code == 2 and err.startswith("error: --tol: only with --integrator dp54")
    args = ["simulate", "--plant", "bench", "--duration", "0.2", "--reference", "step:final=10mm,at=0.05s"]
    code, _, err = run_cli(capsys, *args, "--tol", "2e-7", "--out", str(tmp_path / "a"))
    assert code == 0, err
    run = json.loads((tmp_path / "a" / "run.json").read_text())
    assert (run["integrator"], run["tol"], run["substeps"]) == ("dp54", 2e-7, None)
    code, _, err = run_cli(capsys, "simulate", "--config", str(tmp_path / "a" / "run.json"),
                           "--out", str(tmp_path / "b"))
    assert code == 0, err
    a = (tmp_path / "a" / "timeseries.csv").read_text()
    assert a == (tmp_path / "b" / "timeseries.csv").read_text()
    code, _, err = run_cli(capsys, *args, "--integrator", "rk4", "--substeps", "12", "--out", str(tmp_path / "c"))
    assert code == 0, err
    run = json.loads((tmp_path / "c" / "run.json").read_text())
    assert (run["integrator"], run["tol"], run["substeps"]) == ("rk4", None, 12)
    assert (tmp_path / "c" / "timeseries.csv").read_text() != a


_CHILD_SCRIPT = """
from numba.core import event
from ehservo.sim import precompile
compiled = set()
class Count(event.Listener):
    def on_start(self, ev):
        compiled.add(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", Count())
precompile.compile_split_step()  # the parent's share
compiled.clear()
precompile.main(split_step_elsewhere=False)  # what the child of precompile.background compiles
print(sorted(n for n in compiled if n.startswith(("run_", "bench", "_rk4", "dp54"))))
compiled.clear()
from ehservo.control import DSVSC, SMC
from ehservo.model.bench import BenchPlant
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate_batch
b = BenchPlant()
ref = Step(0.02, at=0.01)
simulate_batch([b, b], [DSVSC(), DSVSC()], ref, duration=0.02, rng=3, log=True, integrator="rk4")
simulate_batch(b, DSVSC(), ref, duration=0.02, log=False, integrator="rk4")
simulate_batch(b, SMC(), ref, duration=0.02, log=True, integrator="rk4")
print(sorted(n for n in compiled if n.startswith(("run_", "bench", "_rk4", "dp54"))))
"""


def test_what_the_background_compiler_compiles_is_what_the_loops_call(tmp_path):
    """ehservo.sim.precompile's parent and child compile the bench's leaf kernels and the
    DSVSC's bench loops with the argument types of the study's runs: the child's bench_step
    reuses the parent's split sub-step, and after both, DSVSC runs compile nothing and an SMC
    run only its own loop (a different type would compile a second specialisation)."""
    env = dict(os.environ, EHSERVO_CACHE_DIR=str(tmp_path), PYTHONPATH=str(ROOT / "src"))
    run = subprocess.run([sys.executable, "-c", _CHILD_SCRIPT], env=env, capture_output=True, text=True,
                         timeout=900)
    assert run.returncode == 0, run.stderr
    child, parent = run.stdout.splitlines()[-2:]
    assert child == str(sorted(["bench_loop_state", "bench_mech", "bench_step", "run_batch__bench_rk4__dsvsc",
                                "run_one__bench_rk4__dsvsc"]))  # not _rk4_call: the parent's, reused
    assert parent == "['run_one__bench_rk4__smc']"


def test_the_first_call_of_a_bench_loop_waits_for_the_child(monkeypatch):
    from ehservo.sim import compile_wait, precompile

    child = [sys.executable, "-c", "import time; time.sleep(0.5); print('ready', flush=True); time.sleep(1.5)"]
    shared = []
    monkeypatch.setattr(precompile, "compile_split_step", lambda: shared.append(1))
    with precompile.background(True, command=child) as proc:
        assert shared == [1]  # this process's share, compiled as the child starts
        compile_wait.before_first_call("run_one__linear3__smc")  # not the child's: no wait
        assert proc.poll() is None and not compile_wait._CHILD[-1].ready
        compile_wait.before_first_call("run_batch__bench_rk4__smc")  # waits for "ready" only
        assert compile_wait._CHILD[-1].ready and proc.poll() is None
        compile_wait.before_first_call("run_one__bench_rk4__dsvsc")  # the child's own: waits for its end
        assert proc.poll() == 0
    assert compile_wait._CHILD == []
    with precompile.background(True, command=[sys.executable, "-c", "import time; time.sleep(30)"]) as proc:
        pass
    assert shared == [1, 1]
    assert proc.returncode is not None  # a child still running at the end is stopped
    compile_wait.before_first_call("run_one__bench_rk4__dsvsc")  # no child: returns at once


def test_the_background_compiler_starts_only_when_it_can_help():
    from ehservo.sim.precompile import worth_starting

    assert worth_starting(["linear3", "bench_rk4"], cores=2)
    assert not worth_starting(["bench_rk4"], cores=1)  # no second core: it would only compete
    assert not worth_starting(["linear3", "linear5"], cores=8)  # no bench loop to compile
    assert not worth_starting([], cores=8)  # a warm cache


def test_the_child_finds_the_parents_split_step_in_the_cache(tmp_path, monkeypatch):
    import threading

    import numba

    from ehservo.sim import precompile

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    (tmp_path / "model_0123").mkdir()
    assert not precompile._wait_for_cache("bench._rk4_call", 0.3)  # not there: gives up at the limit
    (tmp_path / "model_0123" / "bench._other-510.py311.nbi").write_text("")
    assert not precompile._wait_for_cache("bench._rk4_call", 0.3)
    later = threading.Timer(0.3, (tmp_path / "model_0123" / "bench._rk4_call-510.py311.nbi").write_text, ("",))
    later.start()
    assert precompile._wait_for_cache("bench._rk4_call", 30.0)
    later.join()
