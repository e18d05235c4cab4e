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

from ehservo.optimize import gwo
from ehservo.optimize.tuning import Parameter, TuningProblem, make_problem, paper_scenarios, tune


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


def test_evaluate_prunes_exactly_the_candidates_above_their_bound():
    prob = _pid_problem()
    X = np.array([[1.5], [3.0], [6.0], [12.0], [18.0]])
    full = prob.breakdown(X)
    step, sine = (s.name for s in prob.scenarios)
    first = full.index[step]
    bound = float(np.median(first))
    bd = prob.breakdown(X, bound=bound)
    cut = first > bound
    assert cut.any() and not cut.all()
    assert bd.pruned.tolist() == cut.tolist()
    # pruned: the partial sum (the first scenario's term, weight 1), no second run
    assert bd.total[cut].tobytes() == first[cut].tobytes() and np.all(bd.total[cut] > bound)
    assert np.isnan(bd.index[sine][cut]).all()
    # the others: exactly the unbounded evaluation
    assert bd.total[~cut].tobytes() == full.total[~cut].tobytes()
    assert bd.index[sine][~cut].tobytes() == full.index[sine][~cut].tobytes()
    assert full.n_runs == 10 and bd.n_runs == 10 - int(cut.sum())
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
    # exceeding the bound only with the last scenario is no pruning (every run was made)
    total_min = float(np.min(full.total))
    first_max = float(np.max(full.index[prob.scenarios[0].name]))
    if first_max < total_min:
        bd = prob.breakdown(X, bound=0.5 * (first_max + total_min))
        assert not bd.pruned.any() and bd.n_runs == 4 and bd.total.tobytes() == full.total.tobytes()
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
