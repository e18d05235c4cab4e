"""The cost of ``--plant fmu:``: the same closed loop compiled and around an exported plant FMU.

For each plant (linear5, bench), the controller (PID, observer) and DAQ of its defaults, a
10-second run at 1 ms: ``simulate`` (the compiled loop) against ``simulate_fmu_plant`` (one Python
iteration per period around the plant FMU, stepped through fmpy). Both give the same result bit
for bit (checked here); the ratio is what docs/fmi.md reports. Best of ``--repeat`` runs each,
measured in one process, so a busy machine shifts both alike.

    python benchmarks/bench_fmu_plant.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ehservo.control import PID
from ehservo.export.fmu import plant_fmu_model, write_fmu
from ehservo.export.fmu_plant import FmuPlant, simulate_fmu_plant
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear5Plant
from ehservo.sim.estimators import Observer
from ehservo.sim.signals import Step
from ehservo.sim.simulation import default_daq, simulate


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    ref = Step(final=0.02, at=1.0)
    with tempfile.TemporaryDirectory() as tmp:
        for plant in (Linear5Plant(), BenchPlant()):
            fmu = FmuPlant(write_fmu(plant_fmu_model(plant, 1e-3), Path(tmp) / f"{plant.name}.fmu"), params=plant.params)
            kw = dict(duration=10.0, ts=1e-3, estimator=Observer(), daq=default_daq(plant), rng=1)
            simulate(plant, PID(), ref, **kw)  # compile / warm
            t_c, res = best(lambda: simulate(plant, PID(), ref, **kw), args.repeat)
            t_f, res_f = best(lambda: simulate_fmu_plant(fmu, PID(), ref, **kw), args.repeat)
            same = bool(np.array_equal(res.y, res_f.y) and np.array_equal(res.u, res_f.u))
            print(f"{plant.name:8s} compiled {t_c * 1e3:8.1f} ms   fmu {t_f * 1e3:8.1f} ms   "
                  f"ratio {t_f / t_c:6.1f}   bitwise equal: {same}")


if __name__ == "__main__":
    main()
