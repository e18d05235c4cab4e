"""Throughput of ``ehservo robustness`` on Dask: runs/s with 1 and 2 workers, task overhead, cold/warm start.

The case (issue 12): the bench plant with all effects on (``--integrator``: the
default, RK4 with 10 sub-steps per 1-ms period, or the adaptive dp54; bench
DAQ, Kalman observer), the shipped GWO-tuned DSVSC,
20-mm step at 1 s, ten-second runs, ``--vary 'beta_e=±30%,mt=20..60kg,
Ps=4..6MPa,coulomb_force=50..250N'``, Sobol' design, chunks of 250 runs.

Measured:

1. one chunk in this process with one numba thread: simulation and metric
   cost per run (``ChunkResult.sim_time`` and ``task_time``);
2. the study of ``--samples`` runs on a local cluster of 1 and of 2 worker
   processes (one numba thread each): wall time, runs/s, scaling efficiency
   ``rate_2 / (2 rate_1)``; and the 10,000-run time extrapolated from it;
3. task overhead per chunk: a study of ``--tiny-tasks`` chunks of one
   10-ms run each on 2 workers; overhead = wall * workers / tasks minus the
   in-task time (scheduling, serialisation, result transfer);
4. first-task latency of a fresh worker process: a new Python process that
   imports ehservo and runs one 2-member batch of the bench with DSVSC, with
   an empty ``EHSERVO_CACHE_DIR`` (cold: compiles that kernel) and again with
   the cache it left (warm: loads it). ``--skip-cold`` skips it (it costs a minute of CPU).
5. ``--compare-rk4``: the 2-worker study again with ``integrator="rk4"`` (10
   sub-steps), in the same run, and the ratio of the two wall times (on a loaded
   machine the ratio is the meaningful number).

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_robustness.py [--samples 1000] [--skip-cold] [--compare-rk4]

On a machine shared with other jobs use a reduced ``--samples`` and read the
extrapolated 10,000-run time; the numbers in docs/robustness.md say which.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from ehservo.control import make_controller
from ehservo.model.bench import BenchPlant
from ehservo.robust.design import sample_design
from ehservo.robust.executor import DaskExecutor, set_numba_threads
from ehservo.robust.study import StudySpec, make_jobs, run_chunk, run_study
from ehservo.robust.uncertainty import parse_vary
from ehservo.sim.signals import Step

VARY = "beta_e=±30%,mt=20..60kg,Ps=4..6MPa,coulomb_force=50..250N"

_FIRST_TASK = """
import time; t0 = time.perf_counter()
from ehservo.control import DSVSC
from ehservo.model.bench import BenchPlant
from ehservo.robust.executor import warm_up
t1 = time.perf_counter(); warm_up(1, [(BenchPlant(), DSVSC())]); t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def study_spec(samples: int, chunk: int, duration: float, integrator: str | None = None) -> StudySpec:
    from ehservo.study.scenarios import load_tuned  # benchmarks may use the shipped gains

    plant = BenchPlant()
    ctrl = make_controller("dsvsc", load_tuned()["dsvsc"].gains)
    return StudySpec(plant=plant, controller=ctrl, reference=Step(0.02, at=1.0),
                     space=parse_vary(VARY, plant.params, plant.bench), samples=samples, seed=1,
                     duration=duration, chunk_size=chunk, integrator=integrator)


def first_task(cache_dir: str) -> tuple[float, float]:
    env = {**os.environ, "EHSERVO_CACHE_DIR": cache_dir, "OPENBLAS_NUM_THREADS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _FIRST_TASK], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    return time.perf_counter() - t0, float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--chunk-size", type=int, default=250)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--tiny-tasks", type=int, default=200)
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--integrator", choices=("dp54", "rk4"), default=None, help="default: the library's DEFAULT_METHOD (rk4)")
    ap.add_argument("--compare-rk4", action="store_true", help="also the 2-worker study with rk4 x10")
    args = ap.parse_args()
    out: dict = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
                 "load_avg_start": os.getloadavg()[0], "samples": args.samples, "chunk_size": args.chunk_size,
                 "duration_s": args.duration}

    spec = study_spec(args.samples, args.chunk_size, args.duration, args.integrator)
    out["integrator"] = spec.integrator_used.method
    design = sample_design(spec.space, args.samples, seed=1)
    set_numba_threads(1)
    run_chunk(make_jobs(dataclasses.replace(spec, duration=0.01), design)[0])  # load the loop
    chunk = run_chunk(make_jobs(spec, design)[0])
    n = len(chunk.failed)
    out["per_run_sim_ms"] = 1e3 * chunk.sim_time / n
    out["per_run_metrics_ms"] = 1e3 * (chunk.task_time - chunk.sim_time) / n
    print(f"one chunk of {n} runs, 1 thread: simulation {out['per_run_sim_ms']:.2f} ms/run, "
          f"metrics {out['per_run_metrics_ms']:.2f} ms/run")

    for workers in (1, 2):
        with DaskExecutor(workers=workers, numba_threads=1, warm_with=[(spec.plant, spec.controller)]) as ex:
            res = run_study(spec, ex)
            out[f"workers_{workers}"] = {"wall_s": res.wall_time, "runs_per_s": res.runs_per_s,
                                         "startup_s": ex.info.startup_s, "failed": res.n_failed,
                                         "warmup_s": ex.info.warmup_s}
        print(f"{workers} worker(s): {args.samples} runs in {res.wall_time:.1f} s = {res.runs_per_s:.1f} runs/s "
              f"(cluster start {ex.info.startup_s:.1f} s, {res.n_failed} failed)")
    r1, r2 = out["workers_1"]["runs_per_s"], out["workers_2"]["runs_per_s"]
    out["scaling_efficiency"] = r2 / (2 * r1)
    out["extrapolated_10000_s"] = 10_000 / r2 + out["workers_2"]["startup_s"]
    print(f"scaling efficiency 1 -> 2 workers: {100 * out['scaling_efficiency']:.0f} %; "
          f"10,000 runs extrapolated: {out['extrapolated_10000_s']:.0f} s on 2 workers")

    if args.compare_rk4:
        rk4 = dataclasses.replace(spec, integrator="rk4")
        with DaskExecutor(workers=2, numba_threads=1, warm_with=[(spec.plant, spec.controller)]) as ex:
            res = run_study(rk4, ex)
        out["rk4_workers_2"] = {"wall_s": res.wall_time, "runs_per_s": res.runs_per_s, "failed": res.n_failed}
        out["ratio_to_rk4"] = out["workers_2"]["wall_s"] / res.wall_time
        print(f"rk4 x10, 2 workers: {args.samples} runs in {res.wall_time:.1f} s = {res.runs_per_s:.1f} runs/s; "
              f"{out['integrator']} / rk4 wall time = {out['ratio_to_rk4']:.2f}")

    tiny = dataclasses.replace(spec, samples=args.tiny_tasks, chunk_size=1, duration=0.01)
    with DaskExecutor(workers=2, warm_with=[(spec.plant, spec.controller)]) as ex:
        res = run_study(tiny, ex)
    overhead = res.wall_time * 2 / args.tiny_tasks - float(np.mean(res.task_times))
    out["task_overhead_ms"] = 1e3 * overhead
    out["overhead_share_of_a_chunk"] = overhead / (chunk.task_time)
    print(f"task overhead: {1e3 * overhead:.1f} ms per chunk ({args.tiny_tasks} one-run tasks on 2 workers); "
          f"{100 * out['overhead_share_of_a_chunk']:.2f} % of a {n}-run chunk")

    if not args.skip_cold:
        with tempfile.TemporaryDirectory() as cache:
            cold = first_task(cache)
            warm = first_task(cache)
        out["first_task_cold_s"], out["first_task_warm_s"] = cold, warm
        print(f"first task of a fresh process: cold cache {cold[0]:.1f} s (loop {cold[1]:.1f} s), "
              f"warm cache {warm[0]:.1f} s (loop {warm[1]:.2f} s)")
    out["load_avg_end"] = os.getloadavg()[0]
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
