"""The pole-placement fit behind ``smc_paper`` (paper.toml): the SMC surface that reproduces Fig. 8(b).

The paper designs the SMC's sliding surface ``s = c1 e1 + c2 e2 + e3`` by pole
placement (its section 3.2: the roots of ``p^2 + c2 p + c1``), but prints no
poles. This script chooses them by a documented fit: on the Fig. 8(b) case
(linear3, 20 mm step at 1 s, no actuator limit, true state, 1 ms) it runs the
paper's SMC law with the default reaching law of ``ehservo.control.SMC``
(``eps = 5e4``, ``k = 300``, sign switching) over a grid of surface roots
``omega_n (-zeta +/- j sqrt(1 - zeta^2))`` (``c1 = omega_n^2``, ``c2 = 2 zeta omega_n``)
in one ``simulate_batch`` and picks the point closest to the paper's numbers
(overshoot 40 %, rise 15 ms, settling 100 ms): least squares of the relative
deviations. The grid is then refined once around the best point.

Usage::

    python benchmarks/fit_smc_paper.py            # prints the grid's best points and the chosen gains
"""

from __future__ import annotations

import math

import numpy as np

from ehservo.control import SMC
from ehservo.sim.simulation import simulate_batch
from ehservo.study.run import run_metrics
from ehservo.study.scenarios import load_scenarios

TARGET = {"overshoot_pct": 40.0, "rise_time_s": 0.015, "settling_time_s": 0.100}


def fit(wns, zetas, case, duration=2.0):
    ctrls = [SMC(c1=wn * wn, c2=2.0 * z * wn, eps=5e4, k=300.0) for wn in wns for z in zetas]
    batch = simulate_batch(case.plant, ctrls, case.reference, duration=duration, ts=case.ts, log=True,
                           u_limit=math.inf)
    rows = []
    for i, c in enumerate(ctrls):
        m = run_metrics(batch[i], case)
        if any(m.get(k) is None for k in TARGET):
            continue
        cost = sum((m[k] / v - 1.0) ** 2 for k, v in TARGET.items())
        rows.append((cost, math.sqrt(c.c1), c.c2 / (2 * math.sqrt(c.c1)), m))
    return sorted(rows, key=lambda r: r[0])


def main() -> None:
    case = load_scenarios().case("fig8b")
    rows = fit(np.geomspace(30, 600, 25), np.linspace(0.05, 1.0, 20), case)
    _, wn0, z0, _ = rows[0]
    rows = fit(np.linspace(0.8 * wn0, 1.2 * wn0, 21), np.linspace(max(0.02, z0 - 0.06), z0 + 0.06, 13), case)
    for cost, wn, z, m in rows[:5]:
        print(f"cost {cost:.4f}: omega_n {wn:.1f} rad/s, zeta {z:.3f} (c1 {wn * wn:.4g}, c2 {2 * z * wn:.4g}): "
              f"overshoot {m['overshoot_pct']:.1f} %, rise {m['rise_time_s'] * 1e3:.1f} ms, "
              f"settling {m['settling_time_s'] * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
