"""Figure and numbers of docs/bench.md: a step on the virtual bench vs the linear models.

Writes ``docs/figures/bench_step.png`` (PID kp = 5, 20-mm step at 0.2 s):

* top: position of the bench with every effect and the bench DAQ (12-bit
  converters, noise, one sample delay, Kalman observer), the bench with every
  effect off and an ideal DAQ, and the linear third-order model of Table 1;
* middle: their difference to the linear model;
* bottom: chamber pressures and spool position of the full bench run.

With ``--table`` it also prints the two estimator comparisons of
docs/bench.md: rms errors of the position, velocity and acceleration estimates
on the bench in a PID loop, and tracking error and control total variation of
every registered controller (default gains) with each state source; both for a
20-mm step and a 20-mm / 1-Hz sine.

Usage::

    python benchmarks/make_bench_figure.py [--out docs/figures/bench_step.png] [--table]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.model.bench import BenchParameters, BenchPlant  # noqa: E402
from ehservo.control import PID  # noqa: E402
from ehservo.sim.daq import Daq  # noqa: E402
from ehservo.sim.estimators import FiniteDifference, FullState, Levant, Observer  # noqa: E402
from ehservo.model.linear import Linear3Plant  # noqa: E402
from ehservo.sim.signals import Sine, Step  # noqa: E402
from ehservo.sim.simulation import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def figure(out: Path) -> None:
    ref = Step(final=0.02, at=0.2)
    ctrl = PID(kp=5.0)
    bench = BenchPlant()
    full = simulate(bench, ctrl, ref, duration=1.5, estimator=default_estimator(bench), daq=default_daq(bench))
    off = BenchPlant(bench.params, BenchParameters.linear())
    ideal = simulate(off, ctrl, ref, duration=1.5, estimator=FullState(), daq=Daq())
    lin = simulate(Linear3Plant(bench.params), ctrl, ref, duration=1.5)

    fig, (ax1, axd, ax2) = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True, dpi=100,
                                        gridspec_kw={"height_ratios": [1.3, 1.0, 1.0]})
    ax1.plot(lin.t, lin.r * 1e3, "k:", lw=1.0, label="reference")
    ax1.plot(lin.t, lin.y * 1e3, color="tab:gray", lw=2.0, label="linear3 (Table 1)")
    ax1.plot(ideal.t, ideal.y * 1e3, "--", color="tab:blue", lw=1.2, label="bench, effects off, ideal DAQ")
    ax1.plot(full.t, full.y * 1e3, color="tab:red", lw=1.0, label="bench, all effects, bench DAQ")
    ax1.plot(full.t, full.signals["y_meas"] * 1e3, ".", color="tab:red", ms=1.0, alpha=0.3,
             label="bench: measured (12 bit)")
    ax1.set_ylabel("position [mm]")
    ax1.legend(loc="lower right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title("PID kp = 5, 20-mm step: virtual bench vs linear model", fontsize=10)
    axd.plot(ideal.t, (ideal.y - lin.y) * 1e3, "--", color="tab:blue", lw=1.2, label="bench, effects off")
    axd.plot(full.t, (full.y - lin.y) * 1e3, color="tab:red", lw=1.0, label="bench, all effects")
    axd.set_ylabel("minus linear3 [mm]")
    axd.legend(loc="upper right", fontsize=8)
    axd.grid(alpha=0.3)
    ax2.plot(full.t, full.signals["P1"] / 1e6, label="P1")
    ax2.plot(full.t, full.signals["P2"] / 1e6, label="P2")
    ax2.set_ylabel("pressure [MPa]")
    ax2.set_xlabel("time [s]")
    ax2.grid(alpha=0.3)
    ax3 = ax2.twinx()
    ax3.plot(full.t, full.signals["spool_pos"], color="tab:green", lw=0.8, label="spool (1 = rated)")
    ax3.set_ylabel("spool position [-]")
    lines = ax2.get_lines() + ax3.get_lines()
    ax2.legend(lines, [ln.get_label() for ln in lines], loc="upper right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    e = full.y - lin.y
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} kB)")
    print(f"max |bench - linear3| = {np.max(np.abs(e)) * 1e3:.3f} mm; "
          f"max |bench effects off - linear3| = {np.max(np.abs(ideal.y - lin.y)) * 1e3:.3f} mm")
    for name, res in (("linear3", lin), ("bench off", ideal), ("bench", full)):
        m = res.metrics()
        print(f"  {name:10s} rise {m['rise_time_s'] * 1e3:6.1f} ms, settling {m['settling_time_s'] * 1e3:6.1f} ms, "
              f"overshoot {m['overshoot_pct']:.3f} %, final error {m['steady_state_error_m'] * 1e6:7.2f} um")


def _cases():
    return [("Observer(order=3), default", Observer()), ("Observer(order=3, q=0.1)", Observer(input_noise_rms=0.1)),
            ("Observer(order=5, q=0.1)", Observer(order=5, input_noise_rms=0.1)),
            ("Levant(L=1e3)", Levant(lipschitz=1e3)), ("Levant(L=1e4), default", Levant()),
            ("Levant(L=1e5)", Levant(lipschitz=1e5)), ("FiniteDifference", FiniteDifference())]


REFS = [("step 20 mm", Step(final=0.02, at=0.5)), ("sine 20 mm 1 Hz", Sine(amplitude=0.02, omega=2 * np.pi))]


def estimator_table() -> None:
    """Rms estimation errors on the bench with the bench DAQ, PID loop (after the first 0.3 s)."""
    bench = BenchPlant()
    print("| estimator | " + " | ".join(f"{r}: pos [um], vel [mm/s], acc [m/s^2]" for r, _ in REFS) + " |")
    print("|---|" + "---|" * len(REFS))
    for name, est in _cases():
        cells = []
        for _, ref in REFS:
            res = simulate(bench, PID(kp=5.0), ref, duration=3.0, estimator=est, daq=default_daq(bench))
            x = np.column_stack([res.signals[n] for n in bench.state_names])
            acc = np.array([bench.acceleration(s) for s in x])
            m = res.t > 0.3
            rms = lambda v: float(np.sqrt(np.mean(v[m] ** 2)))  # noqa: E731
            cells.append(f"{rms(res.signals['est_pos'] - res.y) * 1e6:.0f}, "
                         f"{rms(res.signals['est_vel'] - res.signals['x_vel']) * 1e3:.1f}, "
                         f"{rms(res.signals['est_acc'] - acc):.2f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


def controller_table() -> None:
    """Every registered controller (default gains) on the bench with the bench DAQ and each state source:
    rms tracking error [mm] / control total variation [V] over 3 s."""
    from ehservo.control import CONTROLLERS, make_controller

    bench = BenchPlant()
    sources = [("true state", FullState()), ("Observer(3)", Observer()), ("Observer(3, q=0.1)", Observer(input_noise_rms=0.1)),
               ("Observer(5, q=0.1)", Observer(order=5, input_noise_rms=0.1)), ("Levant(1e4)", Levant())]
    print("| controller, reference | " + " | ".join(n for n, _ in sources) + " |")
    print("|---|" + "---|" * len(sources))
    for cname in sorted(CONTROLLERS):
        ctrl = make_controller(cname)
        for rname, ref in REFS:
            cells = []
            for _, est in sources:
                res = simulate(bench, ctrl, ref, duration=3.0, estimator=est, daq=default_daq(bench))
                m = res.metrics()
                cells.append(f"{m['rmse_m'] * 1e3:.2f} / {m['control_total_variation_v']:.0f}")
            print(f"| {cname}, {rname.split()[0]} | " + " | ".join(cells) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "bench_step.png")
    ap.add_argument("--table", action="store_true", help="also print the estimator table")
    args = ap.parse_args()
    figure(args.out)
    if args.table:
        estimator_table()
        print()
        controller_table()


if __name__ == "__main__":
    main()
