"""Nominal vs robust tuning of DSVSC (and SMC) on the bench, judged on held-out plants.

For each controller:

1. nominal tuning: GWO on the ordinary problem (the nominal bench, the paper's
   step and sine, IAE), ``--agents`` x ``--iterations``, seed 1;
2. robust tuning: the same optimizer, budget and seed on
   ``RobustTuningProblem`` with ``--robust-samples`` plants drawn from
   ``--vary`` (Sobol', seed 11) and the statistic ``--stat``;
3. both, and the gains shipped in study/data/tuned.toml, on ``--held-out``
   plants drawn with another seed (999) from the same ranges: the per-plant
   cost (IAE of step + sine, designed on the nominal model, common noise),
   its mean, p95 and max, and the nominal-plant cost.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/robust_tuning_compare.py \\
        [--controllers dsvsc,smc] [--agents 20] [--iterations 20] [--robust-samples 32] \\
        [--stat p95] [--held-out 200] [--duration 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from ehservo.control import make_controller
from ehservo.model.bench import BenchPlant
from ehservo.optimize.tuning import make_problem, tune
from ehservo.robust.executor import DaskExecutor
from ehservo.robust.tuning import RobustTuningProblem, robust_problem, sampled_plants
from ehservo.robust.uncertainty import parse_vary

VARY = "beta_e=±30%,mt=20..60kg,Ps=4..6MPa,coulomb_force=50..250N"


def held_out_costs(base, plants, controller, executor) -> np.ndarray:
    """Per-plant cost of one controller on the held-out plants."""
    judge = RobustTuningProblem(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base) if f.init},
                                sampled=plants, stat="mean", executor=executor)
    return np.array([bd.total[0] for bd in judge.per_plant([controller])])


def row(name: str, costs: np.ndarray, nominal: float) -> dict:
    return {"gains": name, "nominal": nominal, "mean": float(costs.mean()),
            "p95": float(np.quantile(costs, 0.95)), "max": float(costs.max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controllers", default="dsvsc,smc")
    ap.add_argument("--agents", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--robust-samples", type=int, default=32)
    ap.add_argument("--stat", default="p95")
    ap.add_argument("--held-out", type=int, default=200)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--vary", default=VARY)
    ap.add_argument("--json")
    args = ap.parse_args()
    from ehservo.study.scenarios import load_tuned

    shipped = load_tuned()
    plant = BenchPlant()
    space = parse_vary(args.vary, plant.params, plant.bench)
    held = sampled_plants(plant, space, args.held_out, seed=999)
    out = {"vary": args.vary, "agents": args.agents, "iterations": args.iterations,
           "robust_samples": args.robust_samples, "stat": args.stat, "held_out": len(held),
           "duration_s": args.duration, "results": {}}
    pairs = [(plant, make_problem(n, plant).default_controller()) for n in args.controllers.split(",")]
    with DaskExecutor(warm_with=pairs) as ex:
        for name in args.controllers.split(","):
            base = make_problem(name, plant, duration=args.duration)
            t0 = time.perf_counter()
            nominal = tune(base, "gwo", n_agents=args.agents, n_iter=args.iterations, rng=1)
            t1 = time.perf_counter()
            rob = robust_problem(base, space, args.robust_samples, seed=11, stat=args.stat, executor=ex)
            robust = tune(rob, "gwo", n_agents=args.agents, n_iter=args.iterations, rng=1)
            t2 = time.perf_counter()
            rows = []
            cands = [("nominal-tuned", nominal.controller), (f"robust-tuned ({args.stat})", robust.controller)]
            if name in shipped:
                cands.append(("shipped tuned.toml", make_controller(name, shipped[name].gains)))
            for label, ctrl in cands:
                costs = held_out_costs(base, held, ctrl, ex)
                rows.append(row(label, costs, float(base.evaluate([ctrl]).total[0])))
            out["results"][name] = {"rows": rows, "nominal_tuning_s": t1 - t0, "robust_tuning_s": t2 - t1,
                                    "robust_runs": robust.n_runs}
            print(f"\n{name}: nominal tuning {t1 - t0:.0f} s, robust tuning {t2 - t1:.0f} s "
                  f"({robust.n_runs} runs); cost = IAE step + sine [mm s] on {len(held)} held-out plants")
            print(f"{'gains':26s} {'nominal':>8s} {'mean':>8s} {'p95':>8s} {'max':>8s}")
            for r in rows:
                print(f"{r['gains']:26s} " + " ".join(f"{1e3 * r[k]:8.3f}" for k in ("nominal", "mean", "p95", "max")))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
