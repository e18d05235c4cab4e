"""Wall time of a GWO tuning run (issue 6), split into simulation and overhead.

For each plant, one ``ehservo.optimize.tuning.tune`` run of ``agents x iterations``
candidates on the paper's two scenarios (20 mm step, 20 mm / 0.4 pi rad/s sine,
``--duration`` s each) is timed, after a warm-up call that loads or compiles the
numba loop (its time is reported separately, it is not part of the run). The
wall time is split into

* simulation: inside ``simulation.simulate_batch`` (one call per scenario and
  iteration), of which the compiled loop (``simulation._execute``) and the
  Python preparation of the batch (packing plants and controllers, the
  reference, result objects);
* cost bookkeeping: inside the cost function but outside the simulator
  (building the controller objects, metrics);
* optimizer: the GWO update and everything else outside the cost function.

"Overhead" is everything that is not simulation. Targets (issue 6): under 10 s
on the linear plant and under 2 minutes on the bench for 30 x 100, overhead
under 5 %.

Usage::

    python benchmarks/bench_tuning.py                       # smc, linear3 and bench, 30 x 100
    python benchmarks/bench_tuning.py --plants linear3 --controller pid
    python benchmarks/bench_tuning.py --plants bench --duration 5 --substeps 5   # RK4 x5
    python benchmarks/bench_tuning.py --plants bench --compare-rk4   # default and RK4 x10, one run
    python benchmarks/bench_tuning.py --plants bench --compare-prune # with and without pruning, one run
    python benchmarks/bench_tuning.py --plants bench --tol-check     # the cost's integration error vs noise

On the bench the runs use the tuning's integrator (dp54 at ``TUNING_TOL``; ``--integrator``, ``--tol``); ``--substeps N``
selects RK4 with N sub-steps, ``--compare-rk4`` adds a row with RK4 x10 measured
in the same process (the ratio is what a loaded machine still measures). GWO and random
search prune by default (docs/tuning.md, "Pruning"); ``--no-prune`` turns it off,
``--compare-prune`` adds the unpruned run of each row and checks it ends the same.

Always run with a private numba cache dir on a shared machine
(``NUMBA_CACHE_DIR=/tmp/numba-$NAME``).

OpenBLAS threads: the script sets ``OPENBLAS_NUM_THREADS=1`` unless the variable
is already set. With OpenBLAS's default (one thread per core) and the two cores
also busy with other jobs, its threads (woken by every small LAPACK call, e.g.
the ``expm`` of each plant's ZOH discretisation in ``simulate_batch``) competed
with numba's loop threads: in one measurement on the shared development machine
20 cost evaluations took 10.5 s instead of 2.7 s, each 4x4 ``expm`` 4 ms instead
of 0.05 ms. On an idle machine the setting makes no measurable difference.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported (see above)

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from ehservo.sim import simulation  # noqa: E402
from ehservo.model.registry import make_plant  # noqa: E402
from ehservo.model.integrator import DEFAULT_METHOD  # noqa: E402
from ehservo.optimize.tuning import TUNING_TOL, make_problem, tune  # noqa: E402


class _LoopTimer:
    """Wraps ``simulation._execute`` (the compiled loop) to accumulate its wall time."""

    def __init__(self) -> None:
        self.real = simulation._execute
        self.total = 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.real(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0

    def __enter__(self):
        simulation._execute = self
        return self

    def __exit__(self, *exc):
        simulation._execute = self.real


def run(controller: str, plant_name: str, agents: int, iterations: int, seed: int, duration: float,
        substeps: int | None, method: str, integrator: str | None = None,
        tol: float | None = None, prune: bool = True) -> dict[str, float]:
    plant = make_plant(plant_name)
    problem = make_problem(controller, plant, duration=duration, substeps=substeps,
                           integrator=integrator if substeps is None else None, tol=tol if substeps is None else None)
    t0 = time.perf_counter()
    problem.cost(problem.from_unit(np.zeros((2, problem.dim))))  # load/compile the loop
    warmup = time.perf_counter() - t0
    with _LoopTimer() as loop:
        res = tune(problem, method, n_agents=agents, n_iter=iterations, rng=seed,
                   **({} if method == "de" else {"prune": prune}))
    return {
        "plant": plant_name,
        "warmup": warmup,
        "wall": res.wall_time,
        "sim": res.sim_time,
        "loop": loop.total,
        "prep": res.sim_time - loop.total,
        "cost": res.cost_time,
        "opt": res.optimizer_time,
        "overhead": 100.0 * res.overhead_fraction,
        "best": res.cost,
        "runs": res.n_runs,
        "nfev": res.nfev,
        "x": res.x,
    }


def tol_check(controller: str, plant_name: str, agents: int, seed: int, duration: float, tol: float | None,
              seeds: int = 4) -> None:
    """The cost's integration error at the tuning tolerance against its sensitivity to the noise.

    For ``agents`` random candidates of the search box (``seed``): the relative difference of
    the cost at ``tol`` (default ``TUNING_TOL``) from the cost at ``DEFAULT_TOL`` (the
    simulation default), and the relative standard deviation of the cost at ``DEFAULT_TOL``
    over ``seeds`` sensor-noise seeds (one seed per evaluation); their ratio per candidate.
    The integration error matters for ranking only where it exceeds that spread.
    """
    from ehservo.model.integrator import DEFAULT_TOL
    from ehservo.optimize.tuning import TUNING_TOL

    tol = TUNING_TOL if tol is None else tol
    plant = make_plant(plant_name)
    base = make_problem(controller, plant, duration=duration, tol=DEFAULT_TOL)
    X = base.from_unit(np.random.default_rng(seed).random((agents, base.dim)))
    noisy = np.array([make_problem(controller, plant, duration=duration, tol=DEFAULT_TOL, noise_seeds=(k,)).cost(X)
                      for k in range(seeds)])
    loose = make_problem(controller, plant, duration=duration, tol=tol, noise_seeds=(0,)).cost(X)
    ok = np.all(noisy < 0.5 * base.penalty, axis=0) & (loose < 0.5 * base.penalty)
    if ok.sum() < 2:
        print(f"# {controller} on {plant_name}: {ok.sum()} of {agents} random candidates feasible: nothing to compare "
              f"(more --agents, or another --seed)")
        return
    err = np.abs(loose[ok] / noisy[0, ok] - 1.0)
    spread = np.std(noisy[:, ok], axis=0) / np.mean(noisy[:, ok], axis=0)
    best = np.argsort(noisy[0, ok])[:5]
    print(f"# {controller} on {plant_name}: {ok.sum()} of {agents} random candidates feasible (seed {seed}), "
          f"{duration:g}-s scenarios; cost at tol {tol:g} vs {DEFAULT_TOL:g}, noise spread over {seeds} seeds")
    print("| candidates | integration error: median | max | noise-seed spread: median | max | "
          "error / spread: median | max |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, sel in (("all feasible", slice(None)), ("the 5 best", best)):
        e, sp = err[sel], spread[sel]
        print(f"| {label} | {np.median(e):.2e} | {e.max():.2e} | {np.median(sp):.2e} | {sp.max():.2e} | "
              f"{np.median(e / sp):.2f} | {np.max(e / sp):.2f} |")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="smc")
    ap.add_argument("--plants", default="linear3,bench", help="comma-separated plant names")
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=10.0, help="scenario length [s]")
    ap.add_argument("--substeps", type=int, default=None, help="integrator sub-steps (nonlinear plants)")
    ap.add_argument("--method", default="gwo", choices=("gwo", "de", "random"))
    ap.add_argument("--integrator", default=None, choices=("rk4", "dp54"),
                    help="the bench's integrator (default: the library's DEFAULT_METHOD)")
    ap.add_argument("--tol", type=float, default=None, help="dp54's tolerance (default DEFAULT_TOL)")
    ap.add_argument("--compare-rk4", action="store_true", help="on the bench, also a row with RK4 x10")
    ap.add_argument("--no-prune", action="store_true", help="GWO/random search without pruning (tune(prune=False))")
    ap.add_argument("--compare-prune", action="store_true",
                    help="each row also without pruning, in the same process; checks the same result")
    ap.add_argument("--tol-check", action="store_true",
                    help="only the cost's integration error at --tol (default TUNING_TOL) against its noise spread")
    args = ap.parse_args(argv)
    if args.tol_check:
        for name in args.plants.split(","):
            if name.strip() == "bench":
                tol_check(args.controller, "bench", args.agents, args.seed, args.duration, args.tol)
        return

    print(f"# {args.method} tuning of {args.controller}: {args.agents} x {args.iterations} candidates, "
          f"2 scenarios of {args.duration:g} s at 1 ms, seed {args.seed}")
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numba {numba.__version__} threads {numba.config.NUMBA_NUM_THREADS}, "
          f"layer {numba.config.THREADING_LAYER}, OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    print()
    print("| plant | runs | wall [s] | simulation [s] | of which loop [s] | of which batch prep [s] | "
          "cost bookkeeping [s] | optimizer [s] | overhead [%] | best cost | warm-up [s] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(f"# load average {os.getloadavg()[0]:.1f} at the start")
    rows = [(name.strip(), args.substeps) for name in args.plants.split(",")]
    if args.compare_rk4:
        rows += [(name, 10) for name, sub in rows if name == "bench" and sub is None]
    prunes = (not args.no_prune, False) if args.compare_prune else (not args.no_prune,)
    first: dict | None = None
    for name, substeps, prune in [(n, sub, pr) for n, sub in rows for pr in prunes]:
        r = run(args.controller, name, args.agents, args.iterations, args.seed, args.duration,
                substeps, args.method, args.integrator, args.tol, prune)
        if substeps is not None:
            r["plant"] += f" (rk4 x{substeps})"
        elif name == "bench":
            method = args.integrator or DEFAULT_METHOD
            tol = args.tol if args.tol is not None else (TUNING_TOL if method == "dp54" else None)
            r["plant"] += f" ({method}{'' if tol is None else f', tol {tol:g}'})"
        if args.method != "de" and not prune:
            r["plant"] += ", no pruning"
        print(f"| {r['plant']} | {r['runs']} | {r['wall']:.2f} | {r['sim']:.2f} | {r['loop']:.2f} | "
              f"{r['prep']:.2f} | {r['cost']:.3f} | {r['opt']:.3f} | {r['overhead']:.2f} | "
              f"{r['best']:.6g} | {r['warmup']:.2f} |", flush=True)
        if args.compare_prune and prune == prunes[0]:
            first = r
        elif args.compare_prune and first is not None:
            same = first["x"].tobytes() == r["x"].tobytes() and first["best"] == r["best"]
            print(f"# the two rows above give the same result (x, cost): {same}; runs {first['runs']} / {r['runs']}, "
                  f"wall ratio {first['wall'] / r['wall']:.2f}")
    print(f"# load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
