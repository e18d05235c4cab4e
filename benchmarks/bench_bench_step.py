"""Cost of the compiled bench step: this checkout against an older ``bench.py``, in one process.

The plant alone, ``bench_step`` of ``BenchPlant()`` (every effect at its default) over
10 000 periods of 1 ms with 10 RK4 sub-steps and a held command sequence (+/-1 V square,
0.5 s half period), timed alternately for the old and the new kernels, ``--rounds`` rounds of
best-of-``--repeat`` each; prints both medians and their ratio new / old (the issue 20 check:
<= 1.3 with every new effect off), and with ``--effects`` the new bench with every hardware
effect of issue 20 on. On a shared machine only the ratio measured in one process means
something. The old file is loaded from a copy (numba caches next to it)::

    git show main:src/ehservo/model/bench.py > /tmp/bench_main.py
    PYTHONPATH=src python benchmarks/bench_bench_step.py --old /tmp/bench_main.py --effects
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time

import numpy as np
from numba import njit

from ehservo.model import bench as new_bench


def periods_kernel(module):
    """A compiled loop of ``module.bench_step`` over a command sequence (returns the position)."""
    step, state = module.bench_step, module.bench_state

    @njit
    def run(pp, x0, u, ts, nsub):
        s = state(x0)
        for k in range(u.shape[0]):
            s = step(pp, s, u[k], 0.0, ts, nsub)
        return s[0]

    return run


def best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def case(module, plant, u):
    run = periods_kernel(module)
    pp, x0 = plant.pack(plant.params, 1e-3), plant.initial_state()
    run(pp, x0, u, 1e-3, 10)  # compile
    return lambda: run(pp, x0, u, 1e-3, 10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", help="path of an older bench.py (a copy outside the package)")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--effects", action="store_true", help="also time every hardware effect on")
    args = ap.parse_args()
    u = np.where((np.arange(10_000) // 500) % 2 == 0, 1.0, -1.0)
    cases = {"new": case(new_bench, new_bench.BenchPlant(), u)}
    if args.old:
        spec = importlib.util.spec_from_file_location("ehservo_old_bench", args.old)
        old = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = old  # dataclasses look their module up
        spec.loader.exec_module(old)
        cases = {"old": case(old, old.BenchPlant(), u), **cases}
    if args.effects:
        on = new_bench.BenchPlant(bench=new_bench.BenchParameters(
            spool_lap=0.01, friction_asymmetry=1.5, air_fraction=0.005, polytropic_index=1.2,
            dead_volume_ratio=2.0, supply_drop=5e5))
        cases["new, all effects on"] = case(new_bench, on, u)
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.rounds):
        for name, fn in cases.items():
            times[name].append(best_of(fn, args.repeat))
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, t in times.items():
        print(f"  {name:22s} median {med[name] * 1e3:7.2f} ms  rounds: {' '.join(f'{x * 1e3:.1f}' for x in t)}"
              f"   ({med[name] / 400_000 * 1e9:.1f} ns per RHS call)")
    if "old" in med:
        print(f"RATIO new / old (medians) = {med['new'] / med['old']:.3f}")
    if "new, all effects on" in med:
        print(f"RATIO all effects on / new default = {med['new, all effects on'] / med['new']:.3f}")


if __name__ == "__main__":
    main()
