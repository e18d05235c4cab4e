"""Does the robust-tuning claim of `ehservo reproduce` depend on its held-out seed?

Runs the packaged study's robust case (``robust_heldout`` of paper.toml: the shipped
nominal and robust gains of tuned.toml on held-out bench plants) with its own seed and
with other held-out seeds (and optionally another sample size), and prints, per seed and
controller, the mean / p95 / max of the per-plant IAE of both gain sets, the relative
difference and whether the case's claim holds.

Usage::

    python benchmarks/robust_heldout_seeds.py [--seeds 2027,3,4,5,6,7] [--held-out 64] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from ehservo.study.claims import robust_claims
from ehservo.study.robust_case import run_robust_case
from ehservo.study.scenarios import load_scenarios, load_tuned


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="2027,3,4,5,6,7")
    ap.add_argument("--held-out", type=int, help="default: the case's")
    ap.add_argument("--json")
    args = ap.parse_args()
    (case,) = load_scenarios().robust
    tuned = load_tuned()
    rows = []
    print(f"{case.id}: {case.vary}; stat of the claim: {case.stat}; IAE in mm s")
    print(f"{'seed':>5s} {'n':>4s} {'ctrl':6s} {'gains':8s} {'nominal':>8s} {'mean':>8s} {'p95':>8s} {'max':>8s}"
          f" {'d p95 %':>8s} {'d max %':>8s} claim")
    for seed in (int(s) for s in args.seeds.split(",")):
        c = dataclasses.replace(case, seed=seed, held_out=args.held_out or case.held_out)
        oc = run_robust_case(c, tuned)
        verdicts = {cl.id.split("_")[1]: cl.ours.verdict for cl in robust_claims([oc])}
        for kind in c.controllers:
            nom, rob = oc.get(kind, "nominal"), oc.get(kind, "robust")
            d95 = 100 * (rob.stat("p95") / nom.stat("p95") - 1)
            dmax = 100 * (rob.stat("max") / nom.stat("max") - 1)
            for s in (nom, rob):
                last = s is rob
                print(f"{seed:5d} {len(oc.values):4d} {kind:6s} {s.variant:8s} {1e3 * s.nominal_iae:8.4f} "
                      f"{1e3 * s.stat('mean'):8.4f} {1e3 * s.stat('p95'):8.4f} {1e3 * s.stat('max'):8.4f} "
                      + (f"{d95:+8.2f} {dmax:+8.2f} {verdicts[kind]}" if last else ""))
            rows.append({"seed": seed, "held_out": len(oc.values), "kind": kind,
                         "nominal": nom.summary(), "robust": rob.summary(), "d_p95_pct": d95, "d_max_pct": dmax,
                         "claim": verdicts[kind], "elapsed_s": oc.elapsed_s})
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
