"""The hand-set SMC and DSVSC defaults on every shipped plant, with each plant's own state source.

On linear5 the laws, designed on the third-order model, chatter when fed the true, valve-lagged
y'' (control total variation of about 10,000 V over 3 s); linear5's default state source is
therefore the observer, as on the bench. These tests would fail if it went back to the true state.
"""

from __future__ import annotations

import numpy as np
import pytest

from ehservo.control import DSVSC, SMC
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.sim.estimators import FullState, Observer
from ehservo.sim.signals import Step
from ehservo.sim.simulation import default_estimator, simulate

STEP = Step(final=0.02, at=1.0)
TV_CHATTER_V = 1000.0  # over 3 s; the well-behaved runs below stay under 400 V, the chattering ones near 10,000 V


def _tv(res) -> float:
    return float(np.abs(np.diff(res.u)).sum())


def test_linear5_uses_the_observer_by_default():
    assert default_estimator(Linear5Plant()) == Observer()
    assert default_estimator(Linear3Plant()) == FullState()


@pytest.mark.parametrize("plant", [Linear3Plant(), Linear5Plant()], ids=["linear3", "linear5"])
@pytest.mark.parametrize("ctrl", [SMC(), DSVSC()], ids=["smc", "dsvsc"])
def test_hand_set_defaults_are_stable_and_do_not_chatter(plant, ctrl):
    res = simulate(plant, ctrl, STEP, duration=3.0)
    assert _tv(res) < TV_CHATTER_V
    assert abs(res.e[-1]) < 0.02 * STEP.final  # settled on the step
    assert res.metrics()["overshoot_pct"] < 5.0
    if isinstance(ctrl, DSVSC):
        assert np.all(res.signals["clamped"] == 0)  # inside its guarantee: |u| <= u0 unclamped


@pytest.mark.parametrize("ctrl", [SMC(), DSVSC()], ids=["smc", "dsvsc"])
def test_with_the_true_state_the_defaults_chatter_on_linear5(ctrl):
    res = simulate(Linear5Plant(), ctrl, STEP, duration=3.0, estimator=FullState())
    assert _tv(res) > TV_CHATTER_V
