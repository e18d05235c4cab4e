"""Benchmark ehservo's Grey Wolf Optimizer on F1-F7 of the GWO paper.

Reproduces the experiment of Table 2 of Mirjalili, Mirjalili & Lewis, "Grey Wolf
Optimizer", Adv. Eng. Softw. 69 (2014) 46-61 (30 dimensions, 30 wolves, 500
iterations, 30 independent runs) and prints a markdown table of the mean and
standard deviation (sample std, ddof=1) of the best value per run next to the values
the paper reports, plus the wall time of all runs of a function.

The extra row ``F6*`` is F6 as implemented in the authors' MATLAB code,
``sum |x_i + 0.5|^2`` (no floor), compared with the same paper values as F6.

Seeding: ``numpy.random.SeedSequence(seed).spawn(runs)`` gives one child per run
(the same children for every function); each child spawns two streams, the first
for the optimizer, the second for the F7 noise.

Usage::

    python benchmarks/bench_gwo_functions.py --runs 30 --iterations 500 --agents 30 \\
        --seed 2014 --leader-update both
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ehservo.optimize.gwo import minimize
from ehservo.optimize.testfunctions import PAPER_GWO, UNIMODAL, step_reference_code


def _rows(dim: int) -> list[tuple[str, object, np.ndarray, str]]:
    rows = [(name, f, bounds(dim), name) for name, (f, bounds) in UNIMODAL.items()]
    rows.append(("F6*", step_reference_code, UNIMODAL["F6"].bounds(dim), "F6"))
    return rows


def run(
    runs: int, iterations: int, agents: int, dim: int, seed: int, leader_update: str
) -> list[dict[str, object]]:
    """Run every benchmark ``runs`` times; return one dict per table row."""
    children = np.random.SeedSequence(seed).spawn(runs)
    results = []
    for label, f, bounds, paper_key in _rows(dim):
        best = np.empty(runs)
        t0 = time.perf_counter()
        for k, child in enumerate(children):
            opt_ss, noise_ss = child.spawn(2)
            args = (np.random.default_rng(noise_ss),) if label == "F7" else ()
            res = minimize(
                f, bounds, n_agents=agents, n_iter=iterations,
                rng=np.random.default_rng(opt_ss), vectorized=True, args=args,
                leader_update=leader_update,
            )
            best[k] = res.fun
        wall = time.perf_counter() - t0
        paper = PAPER_GWO[paper_key]
        results.append(
            {
                "function": label,
                "mean": float(np.mean(best)),
                "std": float(np.std(best, ddof=1)) if runs > 1 else float("nan"),
                "paper_mean": paper.mean,
                "paper_std": paper.std,
                "wall": wall,
            }
        )
        print(f"  {leader_update} {label}: done in {wall:.2f} s", file=sys.stderr)
    return results


def markdown(results: list[dict[str, object]], title: str) -> str:
    lines = [
        f"**{title}**",
        "",
        "| function | our mean | our std | paper mean | paper std | wall time [s] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(
            f"| {r['function']} | {r['mean']:.4g} | {r['std']:.4g} | {r['paper_mean']:.4g} "
            f"| {r['paper_std']:.4g} | {r['wall']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=30, help="independent runs (default 30)")
    parser.add_argument("--iterations", type=int, default=500, help="iterations (default 500)")
    parser.add_argument("--agents", type=int, default=30, help="wolves (default 30)")
    parser.add_argument("--dim", type=int, default=30, help="dimensions (default 30)")
    parser.add_argument("--seed", type=int, default=2014, help="root seed (default 2014)")
    parser.add_argument(
        "--leader-update",
        choices=["best_so_far", "reference_code", "both"],
        default="best_so_far",
        help="leader_update variant of ehservo.optimize.gwo.minimize (default best_so_far)",
    )
    ns = parser.parse_args(argv)
    if ns.runs < 1:
        parser.error("--runs must be >= 1")
    variants = (
        ["best_so_far", "reference_code"] if ns.leader_update == "both" else [ns.leader_update]
    )
    out = []
    for variant in variants:
        results = run(ns.runs, ns.iterations, ns.agents, ns.dim, ns.seed, variant)
        title = (
            f'leader_update="{variant}": {ns.dim} dims, {ns.agents} wolves, '
            f"{ns.iterations} iterations, {ns.runs} runs, seed {ns.seed}"
        )
        out.append(markdown(results, title))
    print("\n\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
