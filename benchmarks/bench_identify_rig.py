"""identify on an independent rig (tests/rigplant.py): speed, structure ladder, coverage.

The rig is a valve-cylinder simulator written without ehservo's bench (solve_ivp of
its own equations: 2 % spool overlap, direction-dependent Stribeck friction, a
slower, better damped spool, entrained air, unequal dead volumes), closed loop with
its own PI (kp 4, ki 0.5 on the volt scale, 1 ms, 12-bit converters, one sample
delay). Records: 8 s of a 6-sine multisine (0.3-8 Hz, 12 mm, estimation) and of a
chirp (0.2-5 Hz, 10 mm, validation) per draw; draw ``k`` uses reference seed ``k``
and noise seeds ``100 + k``, ``200 + k``.

Modes::

    python benchmarks/bench_identify_rig.py --mode speed [--structure lap+friction+spool]
        one fit (default structure: 10 free parameters; `--structure lap` 6), timed
    python benchmarks/bench_identify_rig.py --mode ladder
        `identify --structures auto` (the CLI in this process), timed, with its table
    python benchmarks/bench_identify_rig.py --mode coverage --draws 10 [--structure ...]
        N draws: errors of beta_e, mt, Ksv and whether the 95 % intervals cover the truth
    python benchmarks/bench_identify_rig.py --mode handoff [--keep DIR] [--agents 12 --iterations 15]
        the whole workflow on draw --first: identify --structures auto, tune an SMC and a DSVSC on
        identified.toml, run each on the rig (tests/righarness.py: ehservo's controller, state
        source and DAQ around the rig's own equations) and on the identified model (ehservo
        simulate: the prediction), and a robustness study over the handed-off uncertainty.toml
        (--samples 64 --noise-seeds 64: the rig's noise is another draw); checks rig IAE within 25 %
        of the prediction and inside [min, max] of the study, for the paper's 20 mm step and
        20 mm / 0.4 pi rad/s sine; --structures NAME fits one structure instead of the ladder,
        --controllers smc, --tv-weight W and --fixed-gains G are passed to tune

Targets (issue 20): 5-8 free parameters from 8 s < 60 s on 2 cores; the ladder < 5 min;
coverage >= 80 % of 10 draws for beta_e, mt, Ksv; rig IAE within 25 % of the prediction and
inside the robustness range (handoff).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402

import rigplant  # noqa: E402

KEY = ("beta_e", "mt", "Ksv")
DEFAULT_FREE = "beta_e,mt,Bp,Ksv,coulomb_force"


def records(folder: Path, draw: int, duration: float = 8.0) -> tuple[Path, Path, Path]:
    """Write est_k.csv, val_k.csv and rig.toml for draw ``k``; return their paths."""
    t = np.arange(int(round(duration / 1e-3)) + 1) * 1e-3
    est = rigplant.simulate_rig(rigplant.multisine(t, seed=draw), seed=100 + draw)
    val = rigplant.simulate_rig(rigplant.chirp(t), seed=200 + draw)
    toml = folder / "rig.toml"
    toml.write_text(rigplant.rig_toml())
    return est.write_csv(folder / f"est_{draw}.csv"), val.write_csv(folder / f"val_{draw}.csv"), toml


def fit_structure(est: Path, val: Path, toml: Path, structure: str, seed: int = 0):
    """The Python equivalent of `identify --structures STRUCTURE` (one structure)."""
    from ehservo.control import make_controller
    from ehservo.identify.adequacy import assess
    from ehservo.identify.data import read_dataset
    from ehservo.identify.output_error import Experiment, fit
    from ehservo.identify.structures import parse_structures
    from ehservo.sim.config import build_plant, daq_for, read_params_file
    from ehservo.sim.estimators import make_estimator

    file = read_params_file(toml)
    plant = build_plant("bench", file["params"], None)
    exp = Experiment(plant=plant, controller=make_controller("pid", {"kp": 4.0, "ki": 0.5}),
                     estimator=make_estimator("fd"), daq=daq_for(plant, file["daq"]))
    p = plant.params
    lim = dict(stroke=p.stroke, u0=p.u0, supply_pressure=p.Ps)
    d_est, d_val = read_dataset(est, **lim), read_dataset(val, **lim)
    s = parse_structures(structure)[0]
    names = DEFAULT_FREE.split(",")
    res = fit(d_est, exp, s.free(names), bounds=s.bounds(names, {}) or None, validation=d_val, rng=seed)
    return res, assess(res, [d_est], d_val)


#: the paper's two tuning runs (optimize/tuning/problem.paper_scenarios) as CLI references
REFERENCES = (("step", "step:final=20mm,at=1s"), ("sine", "sine:amp=20mm,omega=0.4pi"))


def _cli(args: list[str]) -> None:
    """Run ``ehservo ARGS`` in this process; raise on a non-zero exit status."""
    from ehservo.cli import main as cli

    try:
        cli(args)
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise RuntimeError(f"ehservo {' '.join(args)}: exit status {exc.code}") from None


def handoff(folder: Path, draw: int, *, agents: int, iterations: int, samples: int, duration: float,
            controllers: tuple[str, ...] = ("smc", "dsvsc"), structures: str = "auto", fixed: str = "",
            tv_weight: float = 0.0, noise_seeds: int = 1) -> list[dict]:
    """excite -> identify -> tune -> rig vs prediction vs robustness (module docstring); each stage is
    skipped when its output folder exists in ``folder`` (``--keep``). Returns one row per run."""
    import json

    import pandas as pd

    import righarness
    from ehservo.sim.config import read_run_json

    est, val = folder / f"est_{draw}.csv", folder / f"val_{draw}.csv"
    toml = folder / "rig.toml"
    if not (est.exists() and val.exists() and toml.exists()):
        records(folder, draw)
    fit_dir = folder / "fit"
    if not fit_dir.exists():
        t0 = time.perf_counter()
        _cli(["identify", "--data", str(est), "--validate", str(val), "--params", str(toml), "--free", DEFAULT_FREE,
              "--structures", structures, "--controller", "pid", "--gains", "kp=4,ki=0.5", "--estimator", "fd",
              "--quiet", "--out", str(fit_dir)])
        print(f"identify --structures {structures}: {time.perf_counter() - t0:.0f} s wall", flush=True)
    report = json.loads((fit_dir / "fit.json").read_text())
    print(f"chosen structure {report['structure']}, adequate {report['adequate']}; uncertainty.toml:\n"
          + (fit_dir / "uncertainty.toml").read_text(), flush=True)
    rows = []
    for ctrl in controllers:
        name = ctrl + ("_" + fixed.replace("=", "-").replace(",", "_") if fixed else "") + \
            (f"_tv{tv_weight:g}" if tv_weight else "")
        tune_dir = folder / f"tune_{name}"
        if not tune_dir.exists():
            t0 = time.perf_counter()
            _cli(["tune", "--controller", ctrl, "--params", str(fit_dir / "identified.toml"), "--agents", str(agents),
                  "--iterations", str(iterations), "--duration", f"{duration}s", "--seed", "1", "--quiet",
                  *(["--gains", fixed] if fixed else []), *(["--tv-weight", str(tv_weight)] if tv_weight else []),
                  "--out", str(tune_dir)])
            print(f"tune {name} ({agents} x {iterations}): {time.perf_counter() - t0:.0f} s wall", flush=True)
        for label, ref in REFERENCES:
            pred_dir = folder / f"pred_{name}_{label}"
            rob_dir = folder / (f"rob_{name}_{label}" + (f"_ns{noise_seeds}" if noise_seeds > 1 else ""))
            if not pred_dir.exists():
                _cli(["simulate", "--params", str(tune_dir / "tuned.toml"), "--reference", ref, "--duration",
                      f"{duration}s", "--out", str(pred_dir)])
            predicted = json.loads((pred_dir / "metrics.json").read_text())["iae"]
            if not rob_dir.exists():
                _cli(["robustness", "--params", str(tune_dir / "tuned.toml"), "--uncertainty",
                      str(fit_dir / "uncertainty.toml"), "--samples", str(samples), "--reference", ref,
                      "--duration", f"{duration}s", "--noise-seeds", str(noise_seeds), "--workers", "1", "--quiet",
                      "--out", str(rob_dir)])
            frame = pd.read_parquet(rob_dir / "samples.parquet")
            ok = frame[~frame["failed"].astype(bool)] if "failed" in frame else frame
            rig_file = folder / f"rig_{name}_{label}.json"  # the rig run (minutes), kept for --keep
            if rig_file.exists():
                rig_iae, rig_final = json.loads(rig_file.read_text())
            else:
                rig = righarness.run_on_rig(read_run_json(pred_dir / "run.json"), seed=draw)
                rig_iae, rig_final = rig.iae, float(rig.r[-1] - rig.y[-1])
                rig_file.write_text(json.dumps([rig_iae, rig_final]))
            row = {"controller": name, "reference": label, "rig_iae": rig_iae, "predicted_iae": predicted,
                   "ratio": rig_iae / predicted, "robust_min": float(ok["iae"].min()),
                   "robust_max": float(ok["iae"].max()), "robust_failed": int(len(frame) - len(ok)),
                   "samples": int(len(frame)), "rig_final_error_mm": 1e3 * rig_final}
            row["within_25"] = abs(row["ratio"] - 1.0) <= 0.25
            row["inside_range"] = row["robust_min"] <= row["rig_iae"] <= row["robust_max"]
            rows.append(row)
            print(f"{name:6s} {label}: rig IAE {1e3 * row['rig_iae']:.4f} mm s, predicted {1e3 * predicted:.4f} "
                  f"(ratio {row['ratio']:.3f}, {'within' if row['within_25'] else 'OUTSIDE'} 25 %); robustness "
                  f"[{1e3 * row['robust_min']:.4f}, {1e3 * row['robust_max']:.4f}] over {len(ok)}/{len(frame)} "
                  f"samples: {'inside' if row['inside_range'] else 'OUTSIDE'}; rig final error "
                  f"{row['rig_final_error_mm']:+.3f} mm", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=("speed", "ladder", "coverage", "handoff"), default="speed")
    ap.add_argument("--structure", default="lap+friction+spool")
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--first", type=int, default=1)
    ap.add_argument("--keep", help="handoff: work in this folder and reuse the stages already there")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--structures", default="auto", help="handoff: identify --structures (default auto)")
    ap.add_argument("--controllers", default="smc,dsvsc", help="handoff: the controllers tuned and checked")
    ap.add_argument("--fixed-gains", default="", help="handoff: tune --gains (fixed gains), e.g. switching=sat")
    ap.add_argument("--tv-weight", type=float, default=0.0, help="handoff: tune --tv-weight (control total variation)")
    ap.add_argument("--noise-seeds", type=int, default=64,
                    help="handoff: robustness --noise-seeds (the rig's noise is another draw; default: one per sample)")
    args = ap.parse_args()
    truth = rigplant.truth_values()
    if args.mode == "handoff":
        if args.keep:
            Path(args.keep).mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            rows = handoff(Path(args.keep or tmp), args.first, agents=args.agents, iterations=args.iterations,
                           samples=args.samples, duration=args.duration, structures=args.structures,
                           controllers=tuple(c.strip() for c in args.controllers.split(",")),
                           fixed=args.fixed_gains, tv_weight=args.tv_weight, noise_seeds=args.noise_seeds)
        passed = all(r["within_25"] and r["inside_range"] for r in rows)
        print(f"handoff: {'PASS' if passed else 'FAIL'} (rig IAE within 25 % of the prediction and inside the "
              f"robustness range in {sum(r['within_25'] and r['inside_range'] for r in rows)}/{len(rows)} runs)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if args.mode in ("speed", "ladder"):
            est, val, toml = records(folder, args.first)
            if args.mode == "speed":
                fit_structure(est, val, toml, "default")  # warm-up: compiled loop loaded
                t0 = time.perf_counter()
                res, adequacy = fit_structure(est, val, toml, args.structure)
                wall = time.perf_counter() - t0
                print(f"{args.structure}: {len(res.free)} free parameters, 8 s at 1 kHz: {wall:.1f} s wall, "
                      f"{res.sim_time:.1f} s simulating, {res.nsim} simulations; adequate {adequacy.adequate}")
                for n in res.names:
                    print(f"  {n:20s} {res.estimate[n]:12.6g}  truth {truth.get(n, float('nan')):12.6g}")
                return
            from ehservo.cli import main as cli

            t0 = time.perf_counter()
            try:
                cli(["identify", "--data", str(est), "--validate", str(val), "--params", str(toml),
                     "--free", DEFAULT_FREE, "--structures", "auto", "--controller", "pid",
                     "--gains", "kp=4,ki=0.5", "--estimator", "fd", "--quiet", "--out", str(folder / "fit")])
            except SystemExit as exc:
                print(f"exit {exc.code}")
            print(f"--structures auto: {time.perf_counter() - t0:.1f} s wall")
            return
        covered = {k: 0 for k in KEY}
        worst = {k: 0.0 for k in KEY}
        others: dict[str, list[int]] = {}  # every other free parameter with a rig value: [inside, draws]
        within = 0  # draws with beta_e, mt within 10 % and Ksv within 5 %
        adequate = 0
        for draw in range(args.first, args.first + args.draws):
            est, val, toml = records(folder, draw)
            res, adequacy = fit_structure(est, val, toml, args.structure)
            adequate += adequacy.adequate
            line = []
            ok = True
            for k in KEY:
                err = 100 * (res.estimate[k] / truth[k] - 1)
                inside = res.ci_low[k] <= truth[k] <= res.ci_high[k]
                inside_c = res.ci_conditional[k][0] <= truth[k] <= res.ci_conditional[k][1]
                covered[k] += inside
                worst[k] = max(worst[k], abs(err))
                ok &= abs(err) < (5.0 if k == "Ksv" else 10.0)
                line.append(f"{k} {err:+6.2f} % {'in ' if inside else 'OUT'} (noise-only {'in' if inside_c else 'out'})")
            within += ok
            extra = []
            for k in res.names:
                if k in KEY or k not in truth:
                    continue
                inside = res.ci_low[k] <= truth[k] <= res.ci_high[k]
                tally = others.setdefault(k, [0, 0])
                tally[0] += inside
                tally[1] += 1
                extra.append(f"{k} {res.estimate[k]:.4g} [{res.ci_low[k]:.4g}, {res.ci_high[k]:.4g}] "
                             f"{'in' if inside else 'OUT'}")
            print(f"draw {draw}: " + "; ".join(line) + f"; adequate {adequacy.adequate}", flush=True)
            print(f"  others (rig value {', '.join(f'{k} {truth[k]:.4g}' for k in others)}): " + "; ".join(extra),
                  flush=True)
        print(f"{args.structure}, {args.draws} draws: coverage " +
              ", ".join(f"{k} {covered[k]}/{args.draws}" for k in KEY) +
              "; largest errors " + ", ".join(f"{k} {worst[k]:.1f} %" for k in KEY) +
              f"; beta_e, mt within 10 % and Ksv within 5 % in {within}/{args.draws}" +
              f"; adequate in {adequate}/{args.draws}")
        print("coverage of the other free parameters: " +
              ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in others.items()))

if __name__ == "__main__":
    main()
