"""The lean path of simulate_batch: what repeated calls share stays correct.

The time grid, the evaluated reference and the packed arrays are cached across calls keyed on
the (frozen) inputs; these tests show the cache never changes a result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ehservo.control import PID, SMC
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import simulate, simulate_batch


def test_repeated_calls_are_identical_and_follow_every_input():
    plant, ref = Linear5Plant(), Step(final=0.02, at=0.1)
    a = simulate_batch(plant, PID(kp=5.0, ki=1.0), ref, duration=1.0)
    b = simulate_batch(plant, PID(kp=5.0, ki=1.0), ref, duration=1.0)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u)
    other_gain = simulate_batch(plant, PID(kp=6.0, ki=1.0), ref, duration=1.0)
    other_ref = simulate_batch(plant, PID(kp=5.0, ki=1.0), Step(final=0.03, at=0.1), duration=1.0)
    heavier = Linear5Plant(SystemParameters(mt=2 * SystemParameters().mt))
    other_plant = simulate_batch(heavier, PID(kp=5.0, ki=1.0), ref, duration=1.0)
    for res in (other_gain, other_ref, other_plant):
        assert not np.array_equal(res.y, a.y)
    # an uncached computation of the same run (a fresh process would do exactly this)
    fresh = simulate(plant, PID(kp=5.0, ki=1.0), Step(final=0.02, at=0.1), duration=1.0)
    assert np.array_equal(fresh.y, a.y[0])


def test_results_do_not_share_memory_with_the_cache():
    plant, ctrl, ref = Linear3Plant(), SMC(), Sine(amplitude=0.02, omega=2.0)
    first = simulate_batch(plant, ctrl, ref, duration=0.5)
    expected_r = first.r.copy()
    first.t[:] = -1.0
    first.r[:] = 99.0
    again = simulate_batch(plant, ctrl, ref, duration=0.5)
    assert np.array_equal(again.r, expected_r)
    assert again.t[0] == 0.0 and again.t[-1] == 0.5
    assert np.array_equal(again.e, again.r[None, :] - again.y)


@dataclass(frozen=True, eq=False)
class _ListStep:
    """A user's reference that cannot be hashed (a list field): simulated without the cache."""

    levels: list

    def evaluate(self, t):
        out = np.zeros((t.size, 4))
        out[:, 0] = np.where(t >= 0.1, self.levels[0], 0.0)
        return out

    def __hash__(self):
        raise TypeError("unhashable")


def test_an_unhashable_reference_is_evaluated_every_time():
    plant, ctrl = Linear3Plant(), PID(kp=5.0)
    a = simulate_batch(plant, ctrl, _ListStep([0.02]), duration=0.5)
    b = simulate_batch(plant, ctrl, _ListStep([0.01]), duration=0.5)
    assert a.r[-1] == 0.02 and b.r[-1] == 0.01
    assert np.allclose(b.y, 0.5 * a.y, rtol=0, atol=1e-15)
