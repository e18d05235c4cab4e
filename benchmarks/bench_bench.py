"""Cost of a 10-s run on the virtual bench, against scipy's solve_ivp on the same RHS.

The case: ``--plant bench`` with its defaults (all effects on, 10 RK4 sub-steps
per 1-ms period, bench DAQ: 12-bit converters, noise, one sample delay;
Kalman observer), PID controller, 20-mm step at 1 s, 10 s. Measured in one
process:

1. ``simulate`` (one run, everything from Python objects to the result), and
   the compiled loop alone (``_execute`` on prepared arrays);
2. ``simulate_batch`` of 30 runs (30 controller gains), log off, as tuning uses it;
3. ``scipy.integrate.solve_ivp`` on the same compiled right-hand side
   (``bench_rhs``) and the same held command sequence (the applied commands of
   run 1), period by period: Radau with rtol 1e-9 (the accuracy reference of
   the tests) and RK45 with its default tolerances (the cheapest honest
   comparison). solve_ivp is timed on the first ``--ivp-seconds`` of the run
   and scaled to 10 s (it is linear in the number of periods); the position
   difference to the compiled run is printed as a check.

Targets (issue 3): < 20 ms for one 10-s run; >= 50x faster than solve_ivp.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_bench.py [--repeat 15] [--ivp-seconds 1]

(On a shared 2-core machine OpenBLAS threads can slow scipy's linear algebra
by 10-50x; one thread keeps the observer design and Radau honest.)
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from scipy.integrate import solve_ivp

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.model.bench import BenchPlant, bench_rhs
from ehservo.control import PID
from ehservo.sim.signals import Step
from ehservo.sim.simulation import _execute, _prepare, simulate, simulate_batch


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def solve_ivp_run(plant: BenchPlant, x0: np.ndarray, t: np.ndarray, u_applied: np.ndarray, method: str,
                  rtol: float | None) -> tuple[np.ndarray, int]:
    """Integrate period by period with the command held; returns positions and RHS calls."""
    pp = plant.pack(plant.params, 0.0)
    dx = np.empty(7)
    x = x0.copy()
    pos = [x[0]]
    nfev = 0
    kw = {} if rtol is None else {"rtol": rtol, "atol": np.array([1e-12, 1e-10, 1e-3, 1e-3, 1e-10, 1e-8, 1e-3])}
    for k in range(t.size - 1):
        u = float(u_applied[k])

        def f(_t, y):
            bench_rhs(pp, y, u, 0.0, dx)
            return dx.copy()

        sol = solve_ivp(f, (t[k], t[k + 1]), x, method=method, **kw)
        nfev += sol.nfev
        x = sol.y[:, -1]
        pos.append(x[0])
    return np.array(pos), nfev


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--ivp-seconds", type=float, default=1.0, help="simulated seconds given to solve_ivp")
    args = ap.parse_args()

    plant = BenchPlant()
    ref = Step(final=0.02, at=1.0)
    ctrl = PID(kp=5.0)
    est, daq = default_estimator(plant), default_daq(plant)
    kw = dict(duration=10.0, ts=1e-3, estimator=est, daq=daq)
    res = simulate(plant, ctrl, ref, **kw)  # compile / load the cache
    batch = [PID(kp=k) for k in np.linspace(2.0, 8.0, 30)]
    simulate_batch(plant, batch, ref, **kw)

    t_single = best_of(lambda: simulate(plant, ctrl, ref, **kw), args.repeat)
    prep = _prepare([plant], [ctrl], ref, duration=10.0, ts=1e-3, substeps=None, estimator=est, daq=daq,
                    models=[plant.params], load=None, x0=None, rng=0)
    t_loop = best_of(lambda: _execute(prep, len(ctrl.signal_names), False), args.repeat)
    t_batch = best_of(lambda: simulate_batch(plant, batch, ref, **kw), max(3, args.repeat // 3))

    # the same command sequence the plant received (after DAC and the one-sample delay)
    u_applied = np.concatenate((np.zeros(daq.delay_samples), res.u[: res.u.size - daq.delay_samples]))
    x = np.column_stack([res.signals[n] for n in plant.state_names])
    # solve_ivp over a window that contains the step (the expensive part) and rest before it
    k0 = max(0, int(round((ref.at - 0.25) / 1e-3)))
    n = int(round(args.ivp_seconds / 1e-3))
    window = slice(k0, k0 + n + 1)
    t_w, u_w = res.t[window], u_applied[window]
    ivp = {}
    for method, rtol in (("Radau", 1e-9), ("RK45", None)):
        t0 = time.perf_counter()
        pos, nfev = solve_ivp_run(plant, x[k0], t_w, u_w, method, rtol)
        elapsed = time.perf_counter() - t0
        ivp[method] = (elapsed * 10.0 / args.ivp_seconds, nfev, np.max(np.abs(pos - x[window, 0])))

    rk4_evals = 10_000 * plant.default_substeps * 4
    print(f"ehservo bench benchmark  ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)")
    print(f"case: bench defaults, PID, 20-mm step, 10 s at 1 ms, {plant.default_substeps} RK4 sub-steps, "
          f"{daq.adc_bits}-bit DAQ, {est.name} (order {est.order})")
    print(f"  simulate(), one 10-s run          {t_single * 1e3:8.2f} ms   (target < 20 ms)")
    print(f"  compiled loop only                {t_loop * 1e3:8.2f} ms   ({t_loop / rk4_evals * 1e9:.1f} ns per RHS call)")
    print(f"  simulate_batch, 30 runs           {t_batch * 1e3:8.2f} ms   ({t_batch / 30 * 1e3:.2f} ms per run)")
    for method, (elapsed, nfev, err) in ivp.items():
        print(f"  solve_ivp {method:5s} (scaled to 10 s) {elapsed:8.2f} s    {nfev * 10 / args.ivp_seconds:9.0f} RHS calls, "
              f"max |x - x_rk4| = {err * 1e6:.3g} um over {args.ivp_seconds:g} s")
    for method, (elapsed, _, _) in ivp.items():
        print(f"  ratio solve_ivp {method:5s} / simulate: {elapsed / t_single:8.0f}x   "
              f"/ batch per run: {elapsed / (t_batch / 30):8.0f}x   (target >= 50x)")


if __name__ == "__main__":
    main()
