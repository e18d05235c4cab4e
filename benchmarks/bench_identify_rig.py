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

Targets (issue 20): 5-8 free parameters from 8 s < 60 s on 2 cores; the ladder < 5 min;
coverage >= 80 % of 10 draws for beta_e, mt, Ksv.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=("speed", "ladder", "coverage"), default="speed")
    ap.add_argument("--structure", default="lap+friction+spool")
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--first", type=int, default=1)
    args = ap.parse_args()
    truth = rigplant.truth_values()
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
        adequate = 0
        for draw in range(args.first, args.first + args.draws):
            est, val, toml = records(folder, draw)
            res, adequacy = fit_structure(est, val, toml, args.structure)
            adequate += adequacy.adequate
            line = []
            for k in KEY:
                err = 100 * (res.estimate[k] / truth[k] - 1)
                inside = res.ci_low[k] <= truth[k] <= res.ci_high[k]
                inside_c = res.ci_conditional[k][0] <= truth[k] <= res.ci_conditional[k][1]
                covered[k] += inside
                worst[k] = max(worst[k], abs(err))
                line.append(f"{k} {err:+6.2f} % {'in ' if inside else 'OUT'} (noise-only {'in' if inside_c else 'out'})")
            print(f"draw {draw}: " + "; ".join(line) + f"; adequate {adequacy.adequate}", flush=True)
        print(f"{args.structure}, {args.draws} draws: coverage " +
              ", ".join(f"{k} {covered[k]}/{args.draws}" for k in KEY) +
              "; largest errors " + ", ".join(f"{k} {worst[k]:.1f} %" for k in KEY) +
              f"; adequate in {adequate}/{args.draws}")


if __name__ == "__main__":
    main()
