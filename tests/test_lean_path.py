"""The lean path of simulate_batch: what repeated calls share stays correct.

The time grid, the evaluated reference and the packed arrays are cached across calls keyed on
the (frozen) inputs; these tests show the cache never changes a result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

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


def test_results_cannot_change_the_cache():
    """t and r are the cached arrays, read-only: a write is refused, a copy is the caller's."""
    plant, ctrl, ref = Linear3Plant(), SMC(), Sine(amplitude=0.02, omega=2.0)
    first = simulate_batch(plant, ctrl, ref, duration=0.5, log=True)
    expected_r = first.r.copy()
    for arr in (first.t, first.r, first[0].t, first[0].r):
        with pytest.raises(ValueError, match="read-only"):
            arr[:] = -1.0
    mine = first.t.copy()
    mine[:] = -1.0  # the caller's own array
    first.y[:] = 5.0  # y and u are the result's own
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


def test_a_workspace_reuses_its_block_and_changes_no_result():
    """With a workspace, y and u are written into one block per length, grown when a batch is
    larger; every result equals the one computed with fresh arrays."""
    import pytest

    plant, ref = Linear3Plant(), Step(final=0.02, at=0.1)
    ws: dict = {}
    for kps, duration in (([4.0, 5.0], 1.0), ([3.0, 4.0, 5.0, 6.0], 1.0), ([5.0], 1.0), ([4.0, 6.0], 0.5)):
        ctrls = [PID(kp=k, ki=1.0) for k in kps]
        fresh = simulate_batch(plant, ctrls, ref, duration=duration)
        reused = simulate_batch(plant, ctrls, ref, duration=duration, workspace=ws)
        assert np.array_equal(fresh.y, reused.y) and np.array_equal(fresh.u, reused.u)
        again = simulate_batch(plant, ctrls, ref, duration=duration, workspace=ws)
        assert np.shares_memory(again.y, reused.y)  # the same block: the earlier result is overwritten
        assert not np.shares_memory(fresh.y, simulate_batch(plant, ctrls, ref, duration=duration).y)
    assert len(ws) == 2  # one block per length (1001 and 501 samples) in this thread
    with pytest.raises(ValueError, match="workspace"):
        simulate_batch(plant, PID(kp=5.0), ref, duration=0.1, workspace=[])


def test_a_tuning_problem_keeps_its_workspace_out_of_copies_and_comparisons():
    import copy as _copy

    from ehservo.optimize.tuning import make_problem

    problem = make_problem("pid", Linear3Plant(), duration=0.5)
    x = problem.from_unit(np.zeros((3, problem.dim)))
    first = problem.cost(x)
    assert problem._workspace  # the evaluation left its block there
    assert problem.__getstate__()["_workspace"] == {}  # what pickling (e.g. to a Dask worker) sends
    copy = _copy.copy(problem)
    assert copy._workspace == {} and copy == problem and problem._workspace
    assert np.array_equal(copy.cost(x), first) and np.array_equal(problem.cost(x), first)


def test_single_runs_share_their_preparation_only_when_it_cannot_change_the_result():
    """A single run's prepared arrays are reused for the same inputs; noise from a seed is
    reproducible, from a generator or fresh entropy it is drawn anew."""
    from ehservo.model.bench import BenchPlant

    plant, ref = BenchPlant(), Step(final=0.02, at=0.05)
    kw = dict(duration=0.3)
    a = simulate_batch(plant, PID(kp=5.0), ref, rng=3, **kw)
    b = simulate_batch(plant, PID(kp=5.0), ref, rng=3, **kw)
    c = simulate_batch(plant, PID(kp=5.0), ref, rng=4, **kw)
    g = simulate_batch(plant, PID(kp=5.0), ref, rng=np.random.default_rng(3), **kw)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.y, g.y)  # the same noise sequence
    assert not np.array_equal(a.y, c.y)  # another seed, other noise
    fresh = [simulate_batch(plant, PID(kp=5.0), ref, rng=None, **kw).y for _ in range(2)]
    assert not np.array_equal(fresh[0], fresh[1])  # fresh entropy every call, never cached
    gen = np.random.default_rng(5)
    first, second = (simulate_batch(plant, PID(kp=5.0), ref, rng=gen, **kw).y for _ in range(2))
    assert not np.array_equal(first, second)  # a generator moves on between calls
    other_gain = simulate_batch(plant, PID(kp=6.0), ref, rng=3, **kw)
    assert not np.array_equal(other_gain.y, a.y)
