"""The bench integrators (issue 23): accuracy and cost of the adaptive "dp54" against RK4.

1. Accuracy, closed loop with an ideal DAQ (``Daq()``, no noise or converters),
   the bench's default state source (Kalman observer), against
   ``integrator="rk4", substeps=200`` (400 on the stiff plant): PID, SMC and
   DSVSC on a 40-mm step at 0.1 s with a 2-kN load step at 1 s; PID into the end
   stop (step to 0.2 m, beyond the 0.1-m stroke); PID on the stiff plant
   (``beta_e = 1.6e9``, ``dead_volume = 2e-6``; RK4 x10 refuses it). Max |dx| [um]
   and max |dP1|, |dP2| [kPa] over ``--duration`` s, for the default and for
   today's RK4 x10; right-hand sides per period and rejected steps of dp54
   (counted by replaying the run's applied commands through
   ``bench_adaptive.replay``, which reproduces the run bit for bit: checked).
2. Against ``scipy.integrate.solve_ivp`` (Radau, rtol 1e-10) on the open-loop
   replay of the logged commands (the harness of tests/test_bench.py, events at
   the stops and pressure bounds): PID, 20-mm step, 500-N load, true state, 2 s.
3. Cost: a 10-s default bench run (PID kp=5, 20-mm step at 1 s, bench DAQ,
   observer), ``simulate_batch(..., log=False)``, dp54 against RK4 x10, in this
   process, interleaved repeats; medians and the load average.

4. ``--only convergence``: the SMC of part 1 (ideal DAQ) with RK4 at 10-200 sub-steps and
   dp54 at tol 1e-7, 1e-6, 3e-6, against RK4 x400 (a small error can flip the switching
   sequence: the error is then the size of a different trajectory, not of a step).

5. ``--only overhead``: where a dp54 run's time goes: ``bench_adaptive.replay`` of the 10-s PID
   run's applied commands (ns per right-hand side) against a compiled loop of the bare
   right-hand side over the replay's states (the same number of evaluations); the
   difference is the method's own work per right-hand side (stage combinations, error
   norm, contact tests, step-size control).

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_integrator.py [--duration 3] [--repeat 21] [--skip-ivp]
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_integrator.py --only convergence
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_integrator.py --only overhead
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from ehservo.control import PID, make_controller  # noqa: E402
from ehservo.control.defaults import plant_defaults  # noqa: E402
from ehservo.model.bench import BenchPlant  # noqa: E402
from ehservo.model.bench_adaptive import replay  # noqa: E402
from ehservo.model.bench_equations import _derivs, _spool_command, _unpack  # noqa: E402
from ehservo.model.integrator import DEFAULT_TOL  # noqa: E402
from ehservo.sim.daq import Daq  # noqa: E402
from ehservo.sim.estimators import FullState  # noqa: E402
from ehservo.sim.signals import Step  # noqa: E402
from ehservo.sim.simulation import SimulationError, simulate, simulate_batch  # noqa: E402

STATES = BenchPlant.state_names


def stiff_plant() -> BenchPlant:
    p = BenchPlant()
    return BenchPlant(p.params.replace(beta_e=1.6e9), replace(p.bench, dead_volume=2e-6))


def controller(name: str):
    return PID(kp=5.0) if name == "pid" else make_controller(name, plant_defaults("bench", name))


def states(res) -> np.ndarray:
    return np.column_stack([res.signals[n] for n in STATES])


def counted(plant, res, daq: Daq, load: np.ndarray, tol: float) -> tuple[float, int, bool]:
    """RHS per period and rejected steps of a dp54 run, by replaying its applied commands."""
    u = np.concatenate((np.zeros(daq.delay_samples), res.u))[: res.u.size - 1]
    xs, nf, nrej = replay(plant.pack(plant.params, 1e-3), plant.initial_state(), u, load[:-1], 1e-3, tol)
    return nf / u.size, nrej, bool(np.array_equal(xs, states(res)))


def accuracy(duration: float, tol: float) -> None:
    print(f"\n1. accuracy: closed loop, Daq() (ideal), observer, {duration:g} s, dp54 tol = {tol:g}")
    print("| case | reference | dp54: max dx [um] | max dP [kPa] | RHS / period | rejected | "
          "replay bit-equal | rk4 x10: max dx [um] | max dP [kPa] |")
    print("|---|---|---:|---:|---:|---:|---|---:|---:|")
    cases = [("PID, 40 mm + 2 kN", "pid", BenchPlant(), 0.04, True, 200),
             ("SMC, 40 mm + 2 kN", "smc", BenchPlant(), 0.04, True, 200),
             ("DSVSC, 40 mm + 2 kN", "dsvsc", BenchPlant(), 0.04, True, 200),
             ("PID into the end stop", "pid", BenchPlant(), 0.2, False, 200),
             ("PID, stiff plant, 40 mm + 2 kN", "pid", stiff_plant(), 0.04, True, 400)]
    daq = Daq()
    worst = [0.0, 0.0]
    for label, name, plant, final, loaded, nref in cases:
        load = Step(final=2e3, at=1.0) if loaded else None
        kw = dict(duration=duration, daq=daq, load=load)
        ref = Step(final=final, at=0.1)
        fine = states(simulate(plant, controller(name), ref, integrator="rk4", substeps=nref, **kw))
        res = simulate(plant, controller(name), ref, tol=tol, **kw)
        x = states(res)
        dx, dp = np.max(np.abs(x[:, 0] - fine[:, 0])), np.max(np.abs(x[:, 2:4] - fine[:, 2:4]))
        worst = [max(worst[0], dx), max(worst[1], dp)]
        f = np.zeros(res.t.size) if load is None else load.evaluate(res.t)[:, 0]
        per, nrej, same = counted(plant, res, daq, f, tol)
        try:
            r4 = states(simulate(plant, controller(name), ref, integrator="rk4", substeps=10, **kw))
            r4s = (f"{np.max(np.abs(r4[:, 0] - fine[:, 0])) * 1e6:.3f} | "
                   f"{np.max(np.abs(r4[:, 2:4] - fine[:, 2:4])) / 1e3:.3f}")
        except SimulationError:
            r4s = "refused (unstable) | -"
        print(f"| {label} | rk4 x{nref} | {dx * 1e6:.4f} | {dp / 1e3:.4f} | {per:.1f} | {nrej} | {same} | {r4s} |",
              flush=True)
    ok = worst[0] < 1e-7 and worst[1] < 1e3
    print(f"worst: {worst[0] * 1e6:.4f} um, {worst[1] / 1e3:.4f} kPa -> "
          f"{'meets' if ok else 'MISSES'} 0.1 um / 1 kPa in every case")


def against_ivp() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import test_bench  # the Radau harness of the tests (events at the stops and bounds)
    from scipy.integrate import solve_ivp

    def radau_1e10(f, span, y0, **kw):
        kw["rtol"] = 1e-10
        return solve_ivp(f, span, y0, **kw)

    test_bench.solve_ivp = radau_1e10
    print("\n2. against solve_ivp Radau rtol 1e-10, open-loop replay of the logged commands "
          "(PID, true state, Daq(), 2 s)")
    print("| run | integrator | max dx [um] | max dP [kPa] |")
    print("|---|---|---:|---:|")
    plant = BenchPlant()
    for label, ref, load in (("20 mm, 500 N", Step(final=0.02, at=0.1), 500.0),
                             ("into the end stop", Step(final=0.12, at=0.1), 0.0)):
        for integ in ("rk4", "dp54"):
            res = simulate(plant, PID(kp=5.0), ref, duration=2.0, estimator=FullState(), daq=Daq(), load=load,
                           integrator=integ)
            x = states(res)
            try:
                ivp, _ = test_bench.integrate_with_solve_ivp(plant, x[0], res.u, res.t, load=load)
            except AssertionError as exc:
                print(f"| {label} | {integ} | Radau failed: {exc} | |")
                continue
            print(f"| {label} | {integ} | {np.max(np.abs(ivp[:, 0] - x[:, 0])) * 1e6:.5f} | "
                  f"{np.max(np.abs(ivp[:, 2:4] - x[:, 2:4])) / 1e3:.4f} |", flush=True)


def cost(repeat: int, tol: float) -> None:
    plant, ctrl, ref = BenchPlant(), PID(kp=5.0), Step(final=0.02, at=1.0)
    cases = {"dp54": dict(tol=tol), "rk4 x10": dict(integrator="rk4", substeps=10)}
    for kw in cases.values():
        simulate_batch(plant, ctrl, ref, **kw)  # load the loop
    times: dict[str, list[float]] = {k: [] for k in cases}
    load0 = os.getloadavg()[0]
    for _ in range(repeat):
        for name, kw in cases.items():
            t0 = time.perf_counter()
            simulate_batch(plant, ctrl, ref, **kw)
            times[name].append(time.perf_counter() - t0)
    load1 = os.getloadavg()[0]
    med = {k: float(np.median(v)) for k, v in times.items()}
    res = simulate_batch(plant, ctrl, ref, tol=tol, log=True)[0]
    per, nrej, same = counted(plant, res, Daq.bench(), np.zeros(res.t.size), tol)
    n = res.t.size - 1
    print(f"\n3. cost: 10-s default bench run (PID, 20-mm step, bench DAQ, observer), simulate_batch log=False, "
          f"{repeat} interleaved repeats, load average {load0:.1f} -> {load1:.1f}")
    print("| integrator | median [ms] | min [ms] | RHS per run | RHS / period |")
    print("|---|---:|---:|---:|---:|")
    print(f"| dp54 tol {tol:g} | {med['dp54'] * 1e3:.2f} | {min(times['dp54']) * 1e3:.2f} | {per * n:.0f} | "
          f"{per:.2f} (rejected steps {nrej}, replay bit-equal {same}) |")
    print(f"| rk4 x10 | {med['rk4 x10'] * 1e3:.2f} | {min(times['rk4 x10']) * 1e3:.2f} | {40 * n} | 40 |")
    print(f"ratio dp54 / rk4 x10: median {med['dp54'] / med['rk4 x10']:.2f}, "
          f"min {min(times['dp54']) / min(times['rk4 x10']):.2f} (target <= 0.5)")


def convergence(duration: float) -> None:
    """How many RK4 sub-steps, and which dp54 tolerance, the SMC needs (ideal DAQ) against RK4 x400."""
    plant = BenchPlant()
    kw = dict(duration=duration, daq=Daq(), load=Step(final=2e3, at=1.0))
    ref = Step(final=0.04, at=0.1)
    fine = states(simulate(plant, controller("smc"), ref, integrator="rk4", substeps=400, **kw))
    print(f"\n4. convergence: SMC, 40 mm + 2 kN, Daq() (ideal), {duration:g} s, against rk4 x400")
    print("| integrator | max dx [um] | max dP [kPa] |")
    print("|---|---:|---:|")
    runs = [(f"rk4 x{n}", dict(integrator="rk4", substeps=n)) for n in (10, 20, 40, 80, 200)]
    runs += [(f"dp54 tol {t:g}", dict(integrator="dp54", tol=t)) for t in (1e-7, 1e-6, 3e-6)]
    for label, opts in runs:
        x = states(simulate(plant, controller("smc"), ref, **opts, **kw))
        print(f"| {label} | {np.max(np.abs(x[:, 0] - fine[:, 0])) * 1e6:.4f} | "
              f"{np.max(np.abs(x[:, 2:4] - fine[:, 2:4])) / 1e3:.4f} |", flush=True)


@njit(cache=False)
def _bare_rhs(pp, states, xc, reps):
    q = _unpack(pp)
    acc = 0.0
    for r in range(reps):
        for i in range(states.shape[0]):
            s = states[i]  # a tiny shift per repetition, so that no evaluation is hoisted
            d = _derivs(q, s[0], s[1], s[2], s[3], s[4] + r * 1e-15, s[5], s[6], xc[i], 0.0)
            acc += d[0] + d[1] + d[2] + d[3] + d[4] + d[5] + d[6]
    return acc


def overhead(repeat: int, tol: float) -> None:
    plant = BenchPlant()
    res = simulate_batch(plant, PID(kp=5.0), Step(final=0.02, at=1.0), tol=tol, log=True)[0]
    daq = Daq.bench()
    u = np.concatenate((np.zeros(daq.delay_samples), res.u))[: res.u.size - 1]
    pp = plant.pack(plant.params, 1e-3)
    load = np.zeros(u.size)
    xs, nf, _ = replay(pp, plant.initial_state(), u, load, 1e-3, tol)
    q = _unpack(pp)
    xc = np.array([_spool_command(q, v) for v in u])
    states = np.ascontiguousarray(xs[:-1])
    reps = max(1, round(nf / states.shape[0]))
    _bare_rhs(pp, states[:4], xc[:4], 1)
    t_rep, t_bare = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        replay(pp, plant.initial_state(), u, load, 1e-3, tol)
        t_rep.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _bare_rhs(pp, states, xc, reps)
        t_bare.append(time.perf_counter() - t0)
    per_rep = 1e9 * min(t_rep) / nf
    per_bare = 1e9 * min(t_bare) / (reps * states.shape[0])
    print(f"\n5. dp54's own work: replay of the 10-s PID run's commands ({nf} right-hand sides, "
          f"{nf / u.size:.2f} per period), best of {repeat}")
    print(f"replay {per_rep:.1f} ns per right-hand side; the right-hand side alone {per_bare:.1f} ns; "
          f"the method's share {100 * (1 - per_bare / per_rep):.0f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=3.0, help="length of the accuracy runs [s]")
    ap.add_argument("--repeat", type=int, default=21, help="interleaved repeats of the cost measurement")
    ap.add_argument("--tol", type=float, default=DEFAULT_TOL)
    ap.add_argument("--skip-ivp", action="store_true", help="skip the solve_ivp comparison (minutes)")
    ap.add_argument("--only", choices=("accuracy", "ivp", "cost", "convergence", "overhead"),
                    help="one part (convergence, the SMC's RK4 sub-steps and dp54 tolerances, runs only so)")
    args = ap.parse_args()
    print(f"ehservo bench integrators ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)")
    if args.only in (None, "cost"):
        cost(args.repeat, args.tol)
    if args.only in (None, "accuracy"):
        accuracy(args.duration, args.tol)
    if args.only == "ivp" or (args.only is None and not args.skip_ivp):
        against_ivp()
    if args.only == "convergence":
        convergence(args.duration)
    if args.only == "overhead":
        overhead(min(args.repeat, 9), args.tol)


if __name__ == "__main__":
    main()
