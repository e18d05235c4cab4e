"""Speed of the compiled closed loop against python-control and a plain Python loop.

One run is the issue's reference case: a 10-s, 1-ms closed loop of the
fifth-order linear plant with a PI(D) controller and the +/-10 V clamp. The
same loop is run (1) by ehservo's compiled loop, single and as a batch of 30,
(2) by python-control's ``input_output_response`` on the identical sampled-data
interconnection (ZOH plant + discrete PI with anti-windup and clamp), and (3) by
the plain-Python reference loop ``ehservo.sim.reference_loop``. All three outputs
are compared, then timed in the same process, and ratios printed.

It also measures JIT start-up: a new process with an empty numba cache
(compilation) and a second one with the cache filled.

Usage::

    python benchmarks/bench_simulation.py [--repeat 20]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import control
import numpy as np

from ehservo.control import PID
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear5Plant
from ehservo.sim.reference_loop import simulate_python
from ehservo.sim.signals import Step
from ehservo.sim.estimators import FullState
from ehservo.sim.simulation import simulate, simulate_batch

#: the loop feeds back the true state, as the python-control and plain-Python loops it is checked against
FULL = FullState()

KP, KI = 5.0, 2.0


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def python_control_loop(plant: Linear5Plant, ts: float):
    p = plant.params
    plant_d = control.c2d(plant.to_control("position"), ts, method="zoh")
    plant_d = control.ss(plant_d.A, plant_d.B, plant_d.C, plant_d.D, dt=ts, inputs="u", outputs="y", name="plant")

    def err(u):
        return p.Kf * (u[0] - u[1])

    def update(t, x, u, params):
        e = err(u)
        v = KP * e + KI * x[0]
        frozen = (v > p.u0 and e > 0) or (v < -p.u0 and e < 0)
        return x + (0.0 if frozen else e * ts)

    def output(t, x, u, params):
        return np.clip(KP * err(u) + KI * x[0], -p.u0, p.u0)

    ctrl = control.nlsys(update, output, inputs=["r", "y"], outputs=["u"], states=1, dt=ts, name="pid")
    return control.interconnect([plant_d, ctrl], inplist=["pid.r"], outlist=["plant.y"], inputs="r", outputs="y")


def startup_times() -> tuple[float, float]:
    code = (
        "import time; t0 = time.perf_counter();"
        "from ehservo.sim.simulation import simulate; from ehservo.model.linear import Linear5Plant;"
        "from ehservo.control import PID; from ehservo.sim.signals import Step;"
        "from ehservo.sim.estimators import FullState;"
        "simulate(Linear5Plant(), PID(kp=5.0), Step(0.02, at=1.0), duration=10.0, estimator=FullState());"
        "print(time.perf_counter() - t0)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, EHSERVO_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
            out.append(time.perf_counter() - t0)
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()

    ts, duration = 1e-3, 10.0
    plant = Linear5Plant(SystemParameters())
    ctrl = PID(kp=KP, ki=KI)
    ref = Step(final=0.02, at=1.0)

    ours = simulate(plant, ctrl, ref, duration=duration, ts=ts, estimator=FULL)
    sys_pc = python_control_loop(plant, ts)
    t0 = time.perf_counter()
    pc = control.input_output_response(sys_pc, T=ours.t, U=ours.r)
    t_pc = time.perf_counter() - t0
    t0 = time.perf_counter()
    py = simulate_python(plant, ctrl, ref.evaluate(ours.t), ts=ts)
    t_py = time.perf_counter() - t0
    dev_pc = np.max(np.abs(np.squeeze(pc.outputs) - ours.y))
    dev_py = np.max(np.abs(py["y"] - ours.y))

    t_single = best_of(lambda: simulate_batch(plant, ctrl, ref, duration=duration, ts=ts, estimator=FULL), args.repeat)
    t_logged = best_of(lambda: simulate(plant, ctrl, ref, duration=duration, ts=ts, estimator=FULL), args.repeat)
    ctrls = [PID(kp=k, ki=KI) for k in np.linspace(1.0, 12.0, 30)]
    t_batch = best_of(lambda: simulate_batch(plant, ctrls, ref, duration=duration, ts=ts, estimator=FULL), max(3, args.repeat // 4))
    t_30 = best_of(lambda: [simulate_batch(plant, c, ref, duration=duration, ts=ts, estimator=FULL) for c in ctrls], 3)
    first, cached = startup_times()

    print("ehservo closed-loop benchmark: linear5 plant, PI + clamp, 10 s at 1 ms (10001 samples)")
    print(f"  agreement: python-control max |dy| = {dev_pc:.2e} m, plain Python max |dy| = {dev_py:.2e} m")
    print(f"  {'case':46s} {'time':>12s} {'ratio':>10s}")
    rows = [
        ("ehservo single run (simulate_batch, log=False)", t_single, 1.0),
        ("ehservo single run with all signals (simulate)", t_logged, t_logged / t_single),
        ("python-control input_output_response", t_pc, t_pc / t_single),
        ("plain Python loop (reference_loop)", t_py, t_py / t_single),
        ("ehservo batch of 30 (one call, 2 cores)", t_batch, t_batch / t_single),
        ("ehservo 30 single runs in a Python loop", t_30, t_30 / t_single),
    ]
    for name, t, r in rows:
        print(f"  {name:46s} {t * 1e3:9.3f} ms {r:9.1f}x")
    print(f"  speed-up over python-control: {t_pc / t_single:.0f}x (target >= 200x); "
          f"single run {t_single * 1e3:.3f} ms (target < 1 ms)")
    print(f"  batch of 30 / 30 single runs: {t_batch / t_30:.2f} (target <= 1)")
    print(f"  new process, empty JIT cache (compile): {first:.2f} s; with the cache: {cached:.2f} s "
          f"(target: computing within 2 s)")


if __name__ == "__main__":
    main()
