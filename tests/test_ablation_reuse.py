"""The ablation reuses the study's run for 'DSVSC feedforward off' on an ideal step: the premise, by simulation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ehservo.control import DSVSC
from ehservo.model.registry import make_plant
from ehservo.sim.signals import Step
from ehservo.sim.simulation import default_daq, default_estimator, simulate_batch
from ehservo.study.tuned import load_tuned


@pytest.mark.parametrize("plant_name", ["linear3", "bench"])
def test_feedforward_off_changes_nothing_on_an_ideal_step(plant_name):
    """Step derivatives are 0, so z / b = 0: the run with and without the feedforward is the same run
    (on the bench too: its observer and noise see the same inputs)."""
    plant = make_plant(plant_name)
    ref = Step(0.02, at=0.2)
    runs = []
    for gains in (load_tuned(None)["dsvsc"].gains, DSVSC.paper_preset().gains()):
        on = DSVSC(**{**gains, "feedforward": True})
        for ctrl in (on, replace(on, feedforward=False)):
            res = simulate_batch(plant, ctrl, ref, duration=0.6, ts=1e-3, estimator=default_estimator(plant),
                                 daq=default_daq(plant), rng=3, log=True)[0]
            runs.append(res)
    for a, b in (runs[:2], runs[2:]):
        assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u)
        assert np.max(np.abs(a.u)) > 0.1  # the runs do move
    # and on a sine the feedforward matters (the ablation reruns it there)
    from ehservo.sim.signals import Sine

    on = DSVSC(**load_tuned(None)["dsvsc"].gains)
    ys = [simulate_batch(plant, c, Sine(0.02, 2.0), duration=0.6, ts=1e-3, estimator=default_estimator(plant),
                         daq=default_daq(plant), rng=3, log=True)[0].y for c in (on, replace(on, feedforward=False))]
    assert not np.array_equal(*ys)
