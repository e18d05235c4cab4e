"""Chattering, tracking and cost of the sliding mode controllers (issue 4).

Prints, for the default gains of every sliding mode controller on the 20 mm step
and the paper's 20 mm / 0.4 pi rad/s sine (linear third-order model, 1 ms):
step metrics, control total variation, chattering index, sine attenuation and
phase lag; then the same step on the fifth-order model (valve dynamics the
design ignores); then the wall time of a 10 s run and of a batch, which is
what a GWO tuner pays per candidate.

Run::

    python benchmarks/bench_smc_chattering.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from ehservo.control import IntegralSMC, SMC, SuperTwistingSMC, TerminalSMC
from ehservo.analysis.metrics import chattering_index, sine_metrics, step_metrics, total_variation
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import simulate, simulate_batch

CONTROLLERS = {
    "smc sign (paper)": SMC(),
    "smc sat": SMC(switching="sat"),
    "smc tanh": SMC(switching="tanh"),
    "stsmc": SuperTwistingSMC(),
    "ismc tanh": IntegralSMC(),
    "ismc sign": IntegralSMC(switching="sign"),
    "tsmc tanh": TerminalSMC(),
    "tsmc sign": TerminalSMC(switching="sign"),
}
STEP = Step(final=0.02, at=0.5)
SINE = Sine(amplitude=0.02, omega=0.4 * math.pi)


def table(plant) -> None:
    print(f"\n{plant.name}, ts = 1 ms, 20 mm step at 0.5 s (3 s run) and the paper's sine (10 s run)")
    print(f"{'controller':18s} {'rise s':>7s} {'OS %':>6s} {'settle s':>8s} {'TV V':>9s} {'CI':>8s} "
          f"{'clamp':>5s} {'|u|max':>6s} {'u p2p':>7s} {'e p2p um':>9s} {'att %':>8s} {'lag deg':>8s}")
    for name, ctrl in CONTROLLERS.items():
        b = simulate_batch(plant, ctrl, STEP, duration=3.0, log=True)
        if b.failed[0]:
            print(f"{name:18s} diverged at {b.fail_time[0]:.4g} s")
            continue
        r = b[0]
        m = step_metrics(r.t, r.y, final_value=0.02, t0=0.5)
        tail = r.t > 2.0
        tv = total_variation(r.u)
        ci = chattering_index(r.u, 1e-3)
        rs = simulate(plant, ctrl, SINE, duration=10.0)
        ms = sine_metrics(rs.t, rs.y, amplitude=SINE.amplitude, omega=SINE.omega)
        fmt = lambda v, f: "   none" if v is None else format(v, f)  # noqa: E731
        print(f"{name:18s} {fmt(m.rise_time_s, '7.4f')} {m.overshoot_pct:6.2f} "
              f"{fmt(m.settling_time_s, '8.4f')} {tv:9.2f} {ci:8.5f} {int(r.signals['clamped'].sum()):5d} "
              f"{np.abs(r.u).max():6.2f} {np.ptp(r.u[tail]):7.4f} {np.ptp(r.e[tail]) * 1e6:9.3f} "
              f"{ms.amplitude_attenuation_pct:8.4f} {ms.phase_lag_deg:8.5f}")


def timing() -> None:
    plant = Linear3Plant()
    simulate(plant, SMC(), STEP, duration=1.0)  # load / compile
    n = 20
    t0 = time.perf_counter()
    for _ in range(n):
        simulate_batch(plant, SMC(), SINE, duration=10.0)
    single = (time.perf_counter() - t0) / n
    ctrls = [SMC(c1=c1, c2=2 * math.sqrt(c1)) for c1 in np.linspace(400, 1600, 64)]
    simulate_batch(plant, ctrls[:2], SINE, duration=10.0)
    t0 = time.perf_counter()
    simulate_batch(plant, ctrls, SINE, duration=10.0)
    batch = time.perf_counter() - t0
    print(f"\n10 s run (10001 samples), log=False: {single * 1e3:.2f} ms; "
          f"batch of 64: {batch * 1e3:.1f} ms ({batch / 64 * 1e3:.2f} ms per member)")


if __name__ == "__main__":
    table(Linear3Plant())
    table(Linear5Plant())
    timing()
