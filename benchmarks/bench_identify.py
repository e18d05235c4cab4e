"""Wall time of `ehservo identify` (issue 11): five bench parameters from 8 s of 1 kHz data.

The record is made by the bench itself: Table 1 with ``beta_e, mt, Ksv, Bp,
coulomb_force`` 10-40 % off (seeded), closed loop with PID (kp = 4, ki = 0.5,
the default Kalman observer designed on Table 1), bench DAQ (one LSB of
sensor noise, 12-bit converters, one sample delay), a 5-sine multisine
reference 0.3-8 Hz (5 sines), 12 mm peak, pressures with 5 kPa rms noise and a 12-bit
ADC. One ``ehservo.identify.fit`` of the five parameters (default budget: 20
wolves x 15 iterations, then ``least_squares`` from the best wolf and from the
start values, at most 60 evaluations) is timed after a warm-up that loads the
compiled loop. The time is split into

* simulation: inside ``simulate_batch`` (compiled loop and its Python
  preparation), counted per stage (global search, local fit, uncertainty);
* the rest: the optimizers (GWO update, ``least_squares`` linear algebra),
  residual bookkeeping, the covariance (HAC, Monte Carlo sandwich).

Target (issue 11): under 60 s on 2 cores.

``--draws N`` instead fits N rigs (seeds ``seed .. seed + N - 1``) and reports
the errors, how many true values lie inside their 95 % intervals and the
position fit on a validation chirp (0.2-5 Hz, 10 mm) of the same length.

Usage::

    python benchmarks/bench_identify.py [--duration 8] [--seed 1]
    python benchmarks/bench_identify.py --draws 8 --duration 3 --seed 100
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import ehservo.identify.experiment as oe  # noqa: E402
from ehservo.control import PID  # noqa: E402
from ehservo.identify import Experiment, dataset_from_result, fit  # noqa: E402
from ehservo.identify.excite import design  # noqa: E402
from ehservo.model.bench import BenchParameters, BenchPlant  # noqa: E402
from ehservo.sim.signals import SampledReference  # noqa: E402
from ehservo.sim.simulation import simulate  # noqa: E402

FREE = ["beta_e", "mt", "Ksv", "Bp", "coulomb_force"]


def rig(seed: int) -> BenchPlant:
    rng = np.random.default_rng(seed)
    f = {n: 1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.4) for n in FREE}
    p = BenchPlant().params.replace(beta_e=7e8 * f["beta_e"], mt=25 * f["mt"], Ksv=0.00579 * f["Ksv"],
                                    Bp=400 * f["Bp"])
    return BenchPlant(p, BenchParameters(coulomb_force=100 * f["coulomb_force"],
                                         static_force=130 * f["coulomb_force"]))


def record(true: BenchPlant, kind: str, duration: float, seed: int, band=(0.3, 8.0), amp=0.012):
    """What the rig logs (see the module docstring)."""
    sig = design(kind, amplitude=amp, band=band, duration=duration, n_sines=5)
    ref = SampledReference(sig.t, sig.values)
    res = simulate(true, PID(kp=4.0, ki=0.5), ref, duration=duration, model=BenchPlant().params, rng=seed,
                   substeps=oe.stable_substeps(Experiment(true), [true], 1e-3))
    return dataset_from_result(res, pressure_noise=5e3, pressure_bits=12, rng=seed)


def _true(plant: BenchPlant, name: str) -> float:
    return getattr(plant.params, name) if name in plant.params.to_dict() else getattr(plant.bench, name)


def draws(n: int, duration: float, seed: int) -> None:
    from ehservo.identify.report import validate

    experiment = Experiment(plant=BenchPlant(), controller=PID(kp=4.0, ki=0.5))
    inside = dict.fromkeys(FREE, 0)
    worst = dict.fromkeys(FREE, 0.0)
    for k in range(seed, seed + n):
        true = rig(k)
        result = fit(record(true, "multisine", duration, k), experiment, FREE, rng=k)
        val = validate(result, record(true, "chirp", duration, 1000 + k, band=(0.2, 5.0), amp=0.01))
        errs = {name: 100 * (result.estimate[name] / _true(true, name) - 1) for name in FREE}
        for name in FREE:
            inside[name] += int(result.ci_low[name] <= _true(true, name) <= result.ci_high[name])
            worst[name] = max(worst[name], abs(errs[name]))
        print(f"rig {k}: " + ", ".join(f"{name} {e:+.2f} %" for name, e in errs.items())
              + f"; validation y {val['y']:.1f} %; {result.wall_time:.1f} s", flush=True)
    print("largest |error| %: " + ", ".join(f"{name} {v:.2f}" for name, v in worst.items()))
    print(f"inside the 95 % interval (of {n}): " + ", ".join(f"{name} {v}" for name, v in inside.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--draws", type=int, default=0)
    args = ap.parse_args()
    if args.draws:
        draws(args.draws, args.duration, args.seed)
        return

    true = rig(args.seed)
    data = record(true, "multisine", args.duration, args.seed)
    controller = PID(kp=4.0, ki=0.5)
    experiment = Experiment(plant=BenchPlant(), controller=controller)

    # warm-up: load the compiled batch loop
    oe.simulate_experiment(experiment, data.segment(0.0, 0.2), [BenchPlant()] * 2, ["y", "P1", "P2"])

    stage = {"name": "global"}
    spent: dict[str, list[float]] = {}
    inner = oe.simulate_batch

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = inner(*a, **k)
        rec = spent.setdefault(stage["name"], [0.0, 0])
        rec[0] += time.perf_counter() - t0
        rec[1] += len(a[0])
        return out

    def progress(p):
        stage["name"] = p.stage

    oe.simulate_batch = timed
    import ehservo.identify.uncertainty as unc

    summarise = unc.summarise

    def summarise_timed(*a, **k):
        stage["name"] = "uncertainty"
        return summarise(*a, **k)

    unc.summarise = summarise_timed
    t0 = time.perf_counter()
    result = fit(data, experiment, FREE, rng=args.seed, callback=progress)
    wall = time.perf_counter() - t0
    oe.simulate_batch, unc.summarise = inner, summarise

    print(f"{args.duration:g} s record, {data.n} samples, channels {list(result.fit_percent)}; "
          f"{os.cpu_count()} cores")
    for name in FREE:
        t, e = _true(true, name), result.estimate[name]
        print(f"  {name:14s} true {t:11.5g}  estimate {e:11.5g}  error {100 * (e / t - 1):+6.2f} %  "
              f"95 % [{result.ci_low[name]:.5g}, {result.ci_high[name]:.5g}]")
    print("  fit %: " + ", ".join(f"{c} {v:.1f}" for c, v in result.fit_percent.items()))
    sim_total = sum(v[0] for v in spent.values())
    print(f"wall {wall:.1f} s: simulation {sim_total:.1f} s ({100 * sim_total / wall:.0f} %), "
          f"rest (optimizers, residuals, covariance) {wall - sim_total:.1f} s")
    for name, (sec, n) in spent.items():
        print(f"  {name:12s} {n:5d} simulations in {sec:6.2f} s ({1e3 * sec / max(n, 1):.1f} ms each)")
    print(f"  GWO iterations {result.nit_global}, least-squares evaluations {result.nfev_local}")


if __name__ == "__main__":
    main()
