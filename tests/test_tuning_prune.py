"""Pruning in the tuner (issue 23): a candidate skips its remaining scenarios once it cannot matter.

GWO moves the pack towards its three leaders only, so a wolf whose value exceeds the
delta wolf's cannot change the search; random search keeps only the best. The checks:
the optimizer passes the right bound (the third-best value so far, computed here from
the values of an unpruned run), the tuning problem stops a candidate exactly when its
partial sum exceeds its bound (against the same problem evaluated without one), and
pruned and unpruned searches end bit for bit the same.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from ehservo.control import PID
from ehservo.model.linear import Linear3Plant
from ehservo.optimize import gwo
from ehservo.optimize.tuning import Parameter, TuningProblem, make_problem, paper_scenarios, tune
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate_batch


def _parts(X):
    """Two non-negative parts of a sphere-like objective, one row per wolf."""
    X = np.atleast_2d(X)
    return 4.0 * np.sum((X - 0.3) ** 2, axis=1), 0.05 + 0.1 * np.sum(np.abs(X + 0.1), axis=1)


@pytest.mark.parametrize("leader_update", ["best_so_far", "reference_code"])
def test_gwo_pruned_run_is_the_unpruned_run(leader_update):
    seen: list[np.ndarray] = []
    bounds: list[float] = []

    def full(X):
        a, b = _parts(X)
        seen.append(a + b)
        return a + b

    skipped = []

    def pruned(X, bound):
        bounds.append(bound)
        a, b = _parts(X)
        skipped.append(int(np.sum(a > bound)))
        return np.where(a > bound, a, a + b)  # the second part skipped where the first exceeds

    box = [(-2.0, 2.0)] * 3
    kw = dict(n_agents=8, n_iter=25, rng=4, vectorized=True, leader_update=leader_update, keep_leaders=True)
    r0 = gwo.minimize(full, box, **kw)
    r1 = gwo.minimize(pruned, box, prune=True, **kw)
    for name in ("x", "history", "x_history", "leaders_history"):
        assert r1[name].tobytes() == r0[name].tobytes(), name
    assert r1.fun == r0.fun and r1.leaders.fun.tobytes() == r0.leaders.fun.tobytes()
    values = np.concatenate(seen)
    assert bounds[0] == np.inf and len(bounds) == 25
    if leader_update == "best_so_far":  # the third-best value of all earlier evaluations
        expected = [np.inf if 8 * t < 3 else float(np.sort(values[:8 * t])[2]) for t in range(25)]
        assert bounds == expected
    assert sum(skipped) >= 5  # it pruned: the first part alone exceeded the bound


def test_gwo_without_prune_calls_fun_without_bound_and_checks_the_flag():
    calls = []
    gwo.minimize(lambda X: calls.append(1) or np.sum(X**2, axis=1), [(-1.0, 1.0)], n_agents=3, n_iter=2,
                 rng=0, vectorized=True)
    assert len(calls) == 2
    with pytest.raises(ValueError, match=r"prune: must be True or False \(got 1\)"):
        gwo.minimize(lambda x: 0.0, [(-1.0, 1.0)], n_iter=1, prune=1)
    got = []
    gwo.minimize(lambda x, bound: got.append(bound) or float(x @ x), [(-1.0, 1.0)], n_agents=2, n_iter=3,
                 rng=0, prune=True)  # one call per wolf, each with the iteration's bound
    assert got[:4] == [np.inf] * 4 and len(got) == 6


def _pid_problem(**kw) -> TuningProblem:
    return TuningProblem("pid", (Parameter("kp", 1.0, 19.0),), fixed={"ki": 0.0, "kd": 0.0},
                         scenarios=paper_scenarios(1.5), **kw)


def test_simulate_batch_stops_a_run_where_its_index_first_exceeds_the_value():
    """The loop's running index against scipy's cumulative trapezoid of the unstopped run."""
    ctrl = [PID(kp=kp) for kp in (2.0, 6.0, 12.0)]
    kw = dict(duration=1.0, ts=1e-3)
    ref = Step(0.02, at=0.1)
    full = simulate_batch(Linear3Plant(), ctrl, ref, **kw)
    assert full.stopped is not None and not full.stopped.any()
    for index, weight in (("iae", np.ones_like(full.t)), ("itae", full.t)):
        cum = cumulative_trapezoid(weight * np.abs(full.r - full.y), full.t, initial=0.0)
        value = 0.5 * cum[:, -1]  # every run exceeds half its own index, at some sample
        value[2] = np.inf  # ... except a run without a stop
        res = simulate_batch(Linear3Plant(), ctrl, ref, stop_above=value, stop_index=index, **kw)
        assert res.stopped.tolist() == [True, True, False] and not res.failed.any()
        for i in range(2):
            k = int(np.argmax(cum[i] > value[i]))  # the first sample above
            assert np.array_equal(res.y[i, :k + 1], full.y[i, :k + 1])
            assert np.isnan(res.y[i, k + 1:]).all() and np.isnan(res.u[i, k + 1:]).all()
        assert res.y[2].tobytes() == full.y[2].tobytes()
    with pytest.raises(ValueError, match="stop_index: must be one of iae, itae"):
        simulate_batch(Linear3Plant(), ctrl, ref, stop_above=1.0, stop_index="ise", **kw)
    with pytest.raises(ValueError, match="stop_above: must not be NaN"):
        simulate_batch(Linear3Plant(), ctrl, ref, stop_above=np.nan, **kw)
    with pytest.raises(ValueError, match=r"stop_above: needs a number or one per batch member \(3\)"):
        simulate_batch(Linear3Plant(), ctrl, ref, stop_above=[1.0, 2.0], **kw)


def test_evaluate_prunes_exactly_the_candidates_above_their_bound():
    prob = _pid_problem()
    X = np.array([[1.5], [3.0], [6.0], [12.0], [18.0]])
    full = prob.breakdown(X)
    step, sine = (s.name for s in prob.scenarios)
    first = full.index[step]
    # a bound between the totals, and between the step indices: some stop in the step, some in the sine
    order = np.sort(full.total)
    bound = float(0.5 * (order[1] + order[2]))
    bd = prob.breakdown(X, bound=bound)
    above = full.total > bound
    in_step = first > bound
    assert in_step.any() and (above & ~in_step).any() and not above.all()
    assert bd.pruned.tolist() == above.tolist()
    # pruned: a partial cost above the bound and at most the whole one
    assert np.all(bd.total[above] > bound) and np.all(bd.total[above] <= full.total[above])
    assert np.all(bd.total[in_step] <= first[in_step]) and np.isnan(bd.index[sine][in_step]).all()
    mid = above & ~in_step  # stopped in the sine: the step's index is the whole one
    assert bd.index[step][mid].tobytes() == first[mid].tobytes()
    assert np.all(bd.index[sine][mid] < full.index[sine][mid])
    # the others: exactly the unbounded evaluation
    assert bd.total[~above].tobytes() == full.total[~above].tobytes()
    assert bd.index[sine][~above].tobytes() == full.index[sine][~above].tobytes()
    assert full.n_runs == 10 and bd.n_runs == 10 - int(in_step.sum())
    assert not full.pruned.any()
    # one bound per candidate
    per = np.where(np.arange(5) == 4, 0.0, np.inf)
    assert prob.breakdown(X, bound=per).pruned.tolist() == [False, False, False, False, True]


def test_bounds_that_cannot_prune_and_bad_bounds():
    prob = _pid_problem(penalty=10.0)
    X = np.array([[2.0], [9.0]])
    full = prob.breakdown(X)
    # a bound of penalty / 2 or more prunes nothing: a penalised candidate may lie below it
    for b in (5.0, 7.0, np.inf):
        bd = prob.breakdown(X, bound=b)
        assert not bd.pruned.any() and bd.total.tobytes() == full.total.tobytes() and bd.n_runs == 4
    # a bound every candidate reaches only in the last scenario: all run both, stopped in the second
    X = np.array([[8.0], [9.0]])
    full = prob.breakdown(X)
    total_min = float(np.min(full.total))
    first_max = float(np.max(full.index[prob.scenarios[0].name]))
    assert first_max < total_min
    bd = prob.breakdown(X, bound=0.5 * (first_max + total_min))
    assert bd.pruned.all() and bd.n_runs == 4 and np.all(bd.total < full.total)
    with pytest.raises(ValueError, match="bound: must not be NaN"):
        prob.breakdown(X, bound=np.nan)


@pytest.mark.parametrize("method", ["gwo", "random"])
def test_pruned_tuning_ends_as_the_unpruned_one_with_fewer_runs(method):
    prob = make_problem("smc", duration=1.5)
    a = tune(prob, method, n_agents=8, n_iter=6, rng=3, prune=False)
    b = tune(prob, method, n_agents=8, n_iter=6, rng=3)
    assert b.x.tobytes() == a.x.tobytes() and b.history.tobytes() == a.history.tobytes()
    assert b.cost == a.cost and b.nfev == a.nfev == 48
    assert a.n_runs == 2 * 48 - 2 * a.n_penalised
    assert b.n_runs < a.n_runs


def test_random_search_options():
    prob = _pid_problem()
    with pytest.raises(ValueError, match="random search takes only prune"):
        tune(prob, "random", n_agents=2, n_iter=1, rng=0, strategy="x")
    with pytest.raises(ValueError, match="prune: must be True or False"):
        tune(prob, "random", n_agents=2, n_iter=1, rng=0, prune="no")
