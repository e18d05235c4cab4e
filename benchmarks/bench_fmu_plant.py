"""The cost of ``--plant fmu:``: the same closed loops compiled and around an exported plant FMU.

1. Single runs, for each plant (linear5, bench): the controller (PID, observer) and DAQ of its
   defaults, a 10-second run at 1 ms: ``simulate`` (the compiled loop) against
   ``simulate_fmu_plant`` (one Python iteration per period around the plant FMU, stepped through
   fmpy). Both give the same result bit for bit (checked here).
2. A robustness chunk (``ehservo.robust.study.run_chunk``, in this process, no Dask): ``--samples``
   bench samples of a ``--vary`` over ehservo's names, SMC, the bench's DAQ, 2-second runs: the
   compiled batch against the same samples on the bench FMU (``ehservo.robust.fmu``); the
   metrics are compared.

The two sides are measured in one process and interleaved (compiled, FMU, compiled, FMU, ...),
best of ``--repeat`` each, so that a busy machine shifts both alike; the ratios are what
docs/fmi.md reports.

    python benchmarks/bench_fmu_plant.py [--repeat 3] [--samples 8]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ehservo.control import PID, SMC
from ehservo.export.fmu import plant_fmu_model, write_fmu
from ehservo.export.fmu_plant import FmuPlant, simulate_fmu_plant
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear5Plant
from ehservo.robust.design import sample_design
from ehservo.robust.fmu import FmuStudyPlant, fmu_space
from ehservo.robust.study import StudySpec, make_jobs, run_chunk
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Observer
from ehservo.sim.signals import Step
from ehservo.sim.simulation import default_daq, simulate


def interleaved(fns, repeat: int) -> list[tuple[float, object]]:
    """Best time and last result of each function, the functions called in turn ``repeat`` times."""
    best = [float("inf")] * len(fns)
    outs: list[object] = [None] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            outs[i] = fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return list(zip(best, outs))


def single_runs(tmp: Path, repeat: int) -> None:
    ref = Step(final=0.02, at=1.0)
    for plant in (Linear5Plant(), BenchPlant()):
        fmu = FmuPlant(write_fmu(plant_fmu_model(plant, 1e-3), tmp / f"{plant.name}.fmu"), params=plant.params)
        kw = dict(duration=10.0, ts=1e-3, estimator=Observer(), daq=default_daq(plant), rng=1)
        simulate(plant, PID(), ref, **kw)  # compile / warm
        simulate_fmu_plant(fmu, PID(), ref, **{**kw, "duration": 0.01})
        (t_c, res), (t_f, res_f) = interleaved([lambda: simulate(plant, PID(), ref, **kw),
                                                 lambda: simulate_fmu_plant(fmu, PID(), ref, **kw)], repeat)
        same = bool(np.array_equal(res.y, res_f.y) and np.array_equal(res.u, res_f.u))
        print(f"run    {plant.name:8s} compiled {t_c * 1e3:8.1f} ms   fmu {t_f * 1e3:8.1f} ms   "
              f"ratio {t_f / t_c:6.1f}   bitwise equal: {same}")


def robustness_chunk(tmp: Path, repeat: int, samples: int) -> None:
    bench = BenchPlant()
    path = write_fmu(plant_fmu_model(bench, 1e-3), tmp / "bench_rob.fmu")
    fmu = FmuPlant(path, params=bench.params)
    space = fmu_space(fmu, bench, vary="beta_e=±20%,mt=20..60kg,Ps=4..6MPa,coulomb_force=50..250N")
    kw = dict(controller=SMC(), reference=Step(final=0.02, at=0.1), space=space, samples=samples, seed=1,
              duration=2.0, daq=Daq.bench(), chunk_size=samples)
    design = sample_design(space, samples, seed=1)
    jobs = [make_jobs(StudySpec(plant=p, **kw), design)[0] for p in (bench, FmuStudyPlant.from_fmu(fmu, bench))]
    for job in jobs:  # warm: compile / extract
        run_chunk(make_jobs(job.spec, sample_design(space, 2, seed=1))[0])
    (t_c, res_c), (t_f, res_f) = interleaved([lambda: run_chunk(jobs[0]), lambda: run_chunk(jobs[1])], repeat)
    same = all(np.array_equal(res_c.metrics[k], res_f.metrics[k], equal_nan=True) for k in res_c.metrics)
    print(f"chunk  bench    {samples} samples x 2 s: compiled batch {t_c * 1e3:8.1f} ms   fmu {t_f * 1e3:8.1f} ms   "
          f"ratio {t_f / t_c:6.1f}   metrics equal: {same}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--samples", type=int, default=8)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        single_runs(Path(tmp), args.repeat)
        robustness_chunk(Path(tmp), args.repeat, args.samples)


if __name__ == "__main__":
    main()
