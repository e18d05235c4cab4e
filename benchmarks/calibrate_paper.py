"""Calibrate bench effects to the paper's Tables 3-4 on one group, predict the others (issue 11, item 6).

The targets are the paper's published numbers (``ehservo/study/data/paper.toml``,
read through ``ehservo.study.scenarios``; the file is not modified) for the
cases of one group (sine and step, SMC and DSVSC with the shipped tuned gains,
the bench's default observer and DAQ), the metrics are those of ``ehservo
reproduce`` (``ehservo.study.run.run_metrics``). ``ehservo.identify.calibrate``
fits the chosen parameters; the script then prints, for every group, the
paper's number, the default bench's and the calibrated bench's.

Residual scales (one unit of misfit): attenuation 0.5 %, phase lag 0.02 deg,
steady-state value 0.05 mm, absolute times 5 ms, overshoot 0.5 %.

Usage::

    python benchmarks/calibrate_paper.py [--group 1] [--free Ksv,coulomb_force,mt,Bp] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ehservo.identify.calibrate import MetricRun, calibrate, metric_table  # noqa: E402
from ehservo.identify.parameters import parse_bounds  # noqa: E402
from ehservo.study.run import resolve_controllers, run_metrics, scenario_tuned_gains  # noqa: E402
from ehservo.study.scenarios import load_scenarios  # noqa: E402

SCALES = {"amplitude_attenuation_pct": 0.5, "phase_lag_deg": 0.02, "steady_state_value_m": 0.05e-3,
          "rise_time_abs_s": 5e-3, "peak_time_abs_s": 5e-3, "settling_time_abs_s": 5e-3,
          "overshoot_pct": 0.5}
BOUNDS = ("Ksv=0.002..0.03,coulomb_force=5..600N,mt=5..150kg,Bp=20..8000,beta_e=0.1GPa..3GPa,"
          "rated_current=0.02..0.12,static_force=5..900N,dead_volume=2e-6..2e-4")


def runs_of(scenarios, controllers, group: int) -> list[MetricRun]:
    out = []
    for case in scenarios.cases:
        if case.label != f"Group {group}":
            continue
        for label in case.controllers:
            targets = {k: v for k, v in case.paper.get(label, {}).items() if k in SCALES and v is not None}
            if not targets:
                continue
            out.append(MetricRun(
                name=f"{case.id}/{label}", controller=controllers[(case.id, label)][0],
                reference=case.reference, duration=case.duration,
                metrics=lambda res, c=case: run_metrics(res, c), targets=targets,
                scales={k: SCALES[k] for k in targets}, estimator=case.estimator, daq=case.daq,
                seed=case.seed, ts=case.ts,
            ))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group", type=int, default=1)
    ap.add_argument("--free", default="Ksv,coulomb_force,mt,Bp")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--out")
    args = ap.parse_args()

    scenarios = load_scenarios()
    tuned, _ = scenario_tuned_gains(scenarios)
    controllers = resolve_controllers(scenarios, tuned)
    bench_cases = [c for c in scenarios.cases if c.label.startswith("Group")]
    plant = bench_cases[0].plant
    free = [n.strip() for n in args.free.split(",")]
    bounds = {k: v for k, v in parse_bounds(BOUNDS).items() if k in free}
    fit_runs = runs_of(scenarios, controllers, args.group)
    t0 = time.perf_counter()
    res = calibrate(plant, fit_runs, free, bounds=bounds, n_agents=args.agents, n_iter=args.iterations)
    print(f"calibrated on Group {args.group} ({len(fit_runs)} runs, "
          f"{sum(len(r.targets) for r in fit_runs)} targets): {res.nsim} simulations, "
          f"{time.perf_counter() - t0:.0f} s, cost {res.cost:.4g}")
    for p in res.free:
        print(f"  {p.name:14s} {res.estimate[p.name]:.5g} {p.unit}  (start {p.start:.5g}, bounds "
              f"{p.low:.5g}..{p.high:.5g})")
    report = {"group": args.group, "free": free, "estimate": res.estimate, "cost": res.cost, "rows": []}
    for group in (1, 2, 3):
        runs = runs_of(scenarios, controllers, group)
        cal = metric_table(res.plant, runs, plant)
        base = metric_table(plant, runs, plant)
        print(f"Group {group}{' (fitted)' if group == args.group else ' (predicted)'}:")
        for c, b in zip(cal, base):
            scale = SCALES[c["metric"]]
            show = 1e3 if c["metric"].endswith("_m") else 1.0
            fmt = (lambda v: "-" if v is None else f"{v * show:.4g}")
            print(f"  {c['run']:16s} {c['metric']:26s} paper {fmt(c['target']):>8s}  default bench "
                  f"{fmt(b['value']):>8s}  calibrated {fmt(c['value']):>8s}  (scale {scale * show:g})")
            report["rows"].append({"group": group, **c, "default_bench": b["value"]})
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
