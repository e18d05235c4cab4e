"""GWO vs differential evolution vs random search on the controller-tuning problems.

For each controller (default: smc and dsvsc) the standard tuning problem of
``ehservo.optimize.tuning`` (the paper's 20 mm step and 20 mm / 0.4 pi rad/s sine, IAE,
``--plant``) is solved by each method with each seed at the same budget of
``agents x iterations`` candidates (counted by ``ehservo.optimize.tuning``, not taken
from scipy's ``nfev``). The script prints, as markdown:

1. the comparison table per controller (final best cost: mean, std, median,
   best, worst; median best cost at 25 % and 50 % of the budget; wall time);
2. tuned (GWO, first seed) versus hand-set default gains, per scenario, on the
   tuning scenarios and on two scenarios outside the tuning set (30 mm step,
   20 mm / 0.2 pi rad/s sine), plus the tuned gains;

and draws the convergence plot (one panel per controller): the excess
``J / J* - 1`` of the best cost so far over the best cost any run found, median
and min-max band over the seeds, versus candidates evaluated.

Usage (the command behind docs/tuning.md)::

    python benchmarks/compare_optimizers.py --controllers smc,dsvsc --plant linear3 \\
        --seeds 1,2,3,4,5 --agents 30 --iterations 100 \\
        --plot docs/figures/tuning_convergence.png
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see benchmarks/bench_tuning.py

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402


from ehservo.model.registry import make_plant  # noqa: E402
from ehservo.optimize.tuning import (  # noqa: E402
    METHODS,
    compare,
    comparison_table,
    make_problem,
    plot_convergence,
    validation_scenarios,
)

MM_S = 1e3  # m s -> mm s for display


def _fmt_gains(gains: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in gains.items())


def tuned_vs_default(problem, result) -> str:
    """Markdown rows: per scenario, the index of the default and the tuned controller."""
    default = problem.default_controller()
    lines = ["| scenario | set | hand-set default | tuned (GWO) | ratio |", "|---|---|---:|---:|---:|"]
    for label, prob in (("tuning", problem), ("outside", problem.with_scenarios(validation_scenarios(
            problem.scenarios[0].duration)))):
        bd = prob.evaluate([default, result.controller])
        for scen in prob.scenarios:
            d, t = bd.index[scen.name] * MM_S
            lines.append(f"| {scen.name} | {label} | {d:.5g} | {t:.5g} | {t / d:.3g} |")
        d, t = bd.total * MM_S
        lines.append(f"| **total J** | {label} | **{d:.5g}** | **{t:.5g}** | {t / d:.3g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", default="smc,dsvsc")
    ap.add_argument("--plant", default="linear3")
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated, gwo first")
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--duration", type=float, default=10.0, help="scenario length [s]")
    ap.add_argument("--cost", default="iae", choices=("iae", "itae"))
    ap.add_argument("--plot", default=None, help="PNG path of the convergence plot")
    ap.add_argument("--save", default=None, help="pickle the histories here (for re-plotting)")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    controllers = [c.strip() for c in args.controllers.split(",")]
    methods = [m.strip() for m in args.methods.split(",")]
    if methods[0] != "gwo":
        ap.error("--methods: must start with gwo (the tuned-vs-default table uses it)")

    print(f"Budget {args.agents} x {args.iterations} = {args.agents * args.iterations} candidates per run, "
          f"seeds {seeds}, plant {args.plant}, {args.cost.upper()} over the paper's two scenarios of "
          f"{args.duration:g} s; costs in mm s.\n")
    all_results = {}
    for name in controllers:
        problem = make_problem(name, make_plant(args.plant), duration=args.duration, index=args.cost)
        t0 = time.perf_counter()

        def progress(method, seed, res):
            print(f"  [{name}] {method} seed {seed}: {res.cost * MM_S:.6g} mm s, "
                  f"{res.wall_time:.1f} s", file=sys.stderr, flush=True)

        results = compare(problem, methods, seeds, n_agents=args.agents, n_iter=args.iterations,
                          progress=progress)
        all_results[name] = (problem, results)
        print(f"### {name} on {args.plant} ({problem.dim} parameters, {time.perf_counter() - t0:.0f} s)\n")
        print(comparison_table(results, scale=MM_S, unit="mm s"))
        print()
        best = results["gwo"][0]
        print(f"Tuned (GWO, seed {seeds[0]}) vs hand-set defaults, IAE per scenario [mm s]:\n")
        print(tuned_vs_default(problem, best))
        print(f"\nhand-set: {_fmt_gains(problem.default_controller().gains())}  ")
        print(f"tuned:    {_fmt_gains(best.gains())}\n")

    if args.save:
        import pickle

        with open(args.save, "wb") as fh:
            pickle.dump({name: {m: [(r.history, r.nfev_history, r.cost, r.wall_time) for r in runs]
                                for m, runs in res.items()} for name, (_, res) in all_results.items()}, fh)
    if args.plot:
        from ehservo.core.plot import pyplot

        plt = pyplot()
        fig, axes = plt.subplots(1, len(controllers), figsize=(4.6 * len(controllers), 3.4),
                                 constrained_layout=True, squeeze=False)
        for ax, name in zip(axes[0], controllers):
            problem, results = all_results[name]
            best = min(r.cost for runs in results.values() for r in runs)
            plot_convergence(results, ax=ax, relative_to=best,
                             title=f"{name} on {args.plant}: {args.agents} x {args.iterations}, "
                                   f"{len(seeds)} seeds, J* = {best * MM_S:.5g} mm s")
        fig.savefig(args.plot, dpi=90)
        print(f"plot: {args.plot} ({os.path.getsize(args.plot) / 1024:.0f} kB)")


if __name__ == "__main__":
    main()
