"""Tests of the Grey Wolf Optimizer (ehservo.optimize.gwo) and the F1-F7 benchmarks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import Bounds, OptimizeResult

from ehservo.optimize.gwo import GWOResult, Leaders, minimize
from ehservo.optimize.testfunctions import (
    PAPER_GWO,
    UNIMODAL,
    quartic_noise,
    rosenbrock,
    schwefel_1_2,
    schwefel_2_21,
    schwefel_2_22,
    sphere,
    step,
    step_reference_code,
)


def _sphere_rows(X):
    return np.sum(X * X, axis=-1)


class Recorder:
    """Objective wrapper that records every evaluated position and value in order."""

    def __init__(self, f, vectorized):
        self.f = f
        self.vectorized = vectorized
        self.X: list[np.ndarray] = []
        self.F: list[float] = []
        self.calls = 0

    def __call__(self, x):
        self.calls += 1
        v = self.f(x)
        if self.vectorized:
            self.X.extend(np.array(x, copy=True))
            self.F.extend(np.asarray(v, dtype=float).tolist())
        else:
            self.X.append(np.array(x, copy=True))
            self.F.append(float(v))
        return v


# --------------------------------------------------------------------------------------
# plain-Python re-implementation of one GWO move (independent of the vectorised code)
# --------------------------------------------------------------------------------------


def _plain_leaders_best_so_far(all_x, all_f):
    """Top three of all evaluations so far by (value, evaluation index)."""
    idx = sorted(range(len(all_f)), key=lambda k: (all_f[k], k))[:3]
    return [list(all_x[k]) for k in idx], [all_f[k] for k in idx]


def _plain_leaders_reference(state, xs, fs):
    """MATLAB GWO.m leader bookkeeping; state = [ax, af, bx, bf, dx, df]."""
    ax, af, bx, bf, dx, df = state
    for x, f in zip(xs, fs):
        if f < af:
            af, ax = f, list(x)
        if f > af and f < bf:
            bf, bx = f, list(x)
        if f > af and f > bf and f < df:
            df, dx = f, list(x)
    return [ax, af, bx, bf, dx, df]


def _plain_move(positions, leaders, a, r1, r2, low, high):
    n, dim = len(positions), len(positions[0])
    new = [[0.0] * dim for _ in range(n)]
    for i in range(n):
        for j in range(dim):
            xl = []
            for L in range(3):
                A = 2 * a * r1[L][i][j] - a
                C = 2 * r2[L][i][j]
                D = abs(C * leaders[L][j] - positions[i][j])
                xl.append(leaders[L][j] - A * D)
            v = (xl[0] + xl[1] + xl[2]) / 3
            new[i][j] = min(max(v, low[j]), high[j])
    return new


@pytest.mark.parametrize("leader_update", ["best_so_far", "reference_code"])
def test_update_rule_matches_plain_python(leader_update):
    low, high = [-3.0, -1.0], [2.0, 4.0]
    n_agents, n_iter, seed = 4, 3, 12345

    def f(x):
        return (x[0] - 0.3) ** 2 + 2.0 * (x[1] + 0.7) ** 2

    rec = Recorder(f, vectorized=False)
    res = minimize(
        rec, list(zip(low, high)), n_agents=n_agents, n_iter=n_iter, rng=seed,
        leader_update=leader_update,
    )
    evaluated = [np.array(rec.X[k * n_agents:(k + 1) * n_agents]) for k in range(n_iter)]

    rng = np.random.default_rng(seed)
    lo, hi = np.array(low), np.array(high)
    pos = (lo + (hi - lo) * rng.random((n_agents, 2))).tolist()
    all_x, all_f = [], []
    ref_state = [[0.0, 0.0], np.inf, [0.0, 0.0], np.inf, [0.0, 0.0], np.inf]
    for t in range(n_iter):
        np.testing.assert_array_equal(evaluated[t], np.array(pos))
        fs = [f(np.array(p)) for p in pos]
        all_x += pos
        all_f += fs
        if leader_update == "best_so_far":
            leaders, scores = _plain_leaders_best_so_far(all_x, all_f)
        else:
            ref_state = _plain_leaders_reference(ref_state, pos, fs)
            leaders, scores = ref_state[0::2], ref_state[1::2]
        a = 2 - 2 * t / n_iter
        r1 = rng.random((3, n_agents, 2)).tolist()
        r2 = rng.random((3, n_agents, 2)).tolist()
        pos = _plain_move(pos, leaders, a, r1, r2, low, high)
    # identical arithmetic, so equal to the last bit (allclose would also do)
    np.testing.assert_array_equal(res.leaders.x, np.array(leaders))
    np.testing.assert_array_equal(res.leaders.fun, np.array(scores))
    assert res.fun == scores[0]


def test_a_schedule_linear_from_two_towards_zero():
    # Leaders pinned at the origin: wolves 0-2 start there with f = 0 and nobody can
    # do strictly better, so D_L = |X| and X(t+1) = -mean_L(A_L) |X(t)|.
    # With A_L = a (2 r1 - 1) the ratio -X(t+1)/|X(t)| lies in [-a, a] and has
    # E[ratio^2] = a^2 / 9 (mean of three U(-1, 1)).
    n_agents, dim, n_iter = 500, 4, 8
    rng = np.random.default_rng(7)
    init = rng.uniform(0.5, 1.0, (n_agents, dim)) * rng.choice([-1.0, 1.0], (n_agents, dim))
    init[:3] = 0.0
    rec = Recorder(lambda X: np.sum(np.abs(X), axis=-1), vectorized=True)
    minimize(rec, [(-1e4, 1e4)] * dim, n_agents=n_agents, n_iter=n_iter, rng=3,
             vectorized=True, init=init)
    X = np.array(rec.X).reshape(n_iter, n_agents, dim)[:, 3:, :]
    for t in range(n_iter - 1):
        a_expected = 2.0 - 2.0 * t / n_iter
        ratio = -X[t + 1] / np.abs(X[t])
        assert np.max(np.abs(ratio)) <= a_expected * (1 + 1e-12)
        a_estimated = 3.0 * np.sqrt(np.mean(ratio**2))
        assert a_estimated == pytest.approx(a_expected, rel=0.07)


@pytest.mark.parametrize("vectorized", [False, True])
def test_nfev_and_calls(vectorized):
    rec = Recorder(sphere, vectorized=vectorized)
    res = minimize(rec, [(-1, 1)] * 3, n_agents=7, n_iter=11, rng=0, vectorized=vectorized)
    assert res.nfev == 7 * 11 == len(rec.F)
    assert rec.calls == (11 if vectorized else 77)
    assert res.nit == 11
    assert res.history.shape == (11,)
    assert res.x_history.shape == (11, 3)
    assert isinstance(res, GWOResult) and isinstance(res, OptimizeResult)
    assert res.success and "maximum number of iterations" in res.message
    assert "leaders_history" not in res


def test_positions_clipped_to_bounds():
    low, high = np.array([0.5, -2.0, 10.0]), np.array([1.0, -1.5, 10.25])
    # optimum far outside the box: wolves are pushed against the bounds
    rec = Recorder(lambda x: float(np.sum((x - np.array([5.0, 5.0, -5.0])) ** 2)), False)
    res = minimize(rec, list(zip(low, high)), n_agents=9, n_iter=60, rng=2)
    X = np.array(rec.X)
    assert np.all(X >= low) and np.all(X <= high)
    np.testing.assert_array_equal(res.x, [1.0, -1.5, 10.0])  # clipped exactly to a corner


def test_nonfinite_values_never_lead_and_are_counted():
    def f(x):
        if x[0] > 0.5:
            return np.nan
        if x[0] < -0.5:
            return -np.inf  # treated as +inf too: must not become alpha
        if x[1] > 0.5:
            return np.inf
        return float(np.sum(x * x))

    rec = Recorder(f, vectorized=False)
    res = minimize(rec, [(-1, 1)] * 2, n_agents=10, n_iter=30, rng=4, keep_leaders=True)
    F = np.array(rec.F)
    assert res.n_nonfinite == np.count_nonzero(~np.isfinite(F)) > 0
    assert np.all(np.isfinite(res.leaders.fun))
    assert np.isfinite(res.fun) and res.fun == np.min(F[np.isfinite(F)])
    lead0 = res.leaders_history[:, :, 0]
    assert np.all(np.abs(lead0[~np.isnan(lead0)]) <= 0.5)


def test_all_nonfinite():
    res = minimize(lambda X: np.full(len(X), np.nan), [(2.0, 3.0)] * 2, n_agents=5,
                   n_iter=4, rng=0, vectorized=True)
    assert not res.success and "no finite" in res.message
    assert res.fun == np.inf and np.all(np.isnan(res.x))
    assert res.n_nonfinite == res.nfev == 20
    assert np.all(res.history == np.inf)


def test_late_first_finite_value_uses_fallback_leaders():
    # the first iterations give no finite value at all (leaders: centre of the box),
    # the next one a single finite value (beta, delta: copies of alpha)
    state = {"calls": 0}

    def f(X):
        state["calls"] += 1
        out = np.full(len(X), np.nan)
        if state["calls"] == 3:
            out[1] = 1.0
        elif state["calls"] > 3:
            out = np.sum((X - 2.5) ** 2, axis=-1)
        return out

    rec = Recorder(f, vectorized=True)
    res = minimize(rec, [(2.0, 3.0)] * 2, n_agents=5, n_iter=30, rng=1, vectorized=True)
    X = np.array(rec.X)
    assert np.all(X >= 2.0) and np.all(X <= 3.0)
    assert res.success and res.fun < 1e-2
    assert res.n_nonfinite == 10 + 4


def test_callback_early_stop_and_intermediate_results():
    seen = []

    def cb(intermediate):
        assert isinstance(intermediate, GWOResult)
        seen.append((intermediate.nit, intermediate.fun, intermediate.history.copy()))
        return intermediate.nit >= 5

    res = minimize(sphere, [(-1, 1)] * 2, n_agents=6, n_iter=50, rng=0, callback=cb)
    assert res.nit == 5 and res.nfev == 30 and len(seen) == 5
    assert not res.success and "callback" in res.message
    assert res.history.shape == (5,) and res.x_history.shape == (5, 2)
    assert [s[0] for s in seen] == [1, 2, 3, 4, 5]
    np.testing.assert_array_equal(seen[-1][2], res.history)
    full = minimize(sphere, [(-1, 1)] * 2, n_agents=6, n_iter=50, rng=0)
    np.testing.assert_array_equal(full.history[:5], res.history)


def test_callback_stop_iteration():
    def cb(intermediate):
        if intermediate.nit == 2:
            raise StopIteration

    res = minimize(sphere, [(-1, 1)] * 2, n_agents=4, n_iter=10, rng=0, callback=cb)
    assert res.nit == 2 and not res.success


@pytest.mark.parametrize(
    "bounds",
    [
        [(1.0, 1.0)],
        [(0.0, 1.0), (2.0, 1.0)],
        [(0.0, np.inf)],
        [(np.nan, 1.0)],
        [],
        [(0.0, 1.0, 2.0)],
        [0.0, 1.0],
        "ab",
        Bounds([0.0, 2.0], [1.0, 1.0]),
    ],
)
def test_bounds_validation(bounds):
    with pytest.raises(ValueError, match="bounds"):
        minimize(sphere, bounds, n_agents=3, n_iter=2, rng=0)


def test_bounds_object_equivalent_to_pairs():
    a = minimize(sphere, [(-1, 2), (0, 3)], n_agents=5, n_iter=20, rng=9)
    b = minimize(sphere, Bounds([-1, 0], [2, 3]), n_agents=5, n_iter=20, rng=9)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history, b.history)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_agents": 0}, "n_agents"),
        ({"n_agents": 2.5}, "n_agents"),
        ({"n_agents": True}, "n_agents"),
        ({"n_iter": 0}, "n_iter"),
        ({"leader_update": "greedy"}, "leader_update"),
        ({"init": np.zeros((3, 3))}, "init"),
        ({"init": np.full((4, 2), 5.0)}, "init"),
        ({"init": np.full((4, 2), np.nan)}, "init"),
        ({"rng": "seed"}, "rng"),
        ({"callback": 3}, "callback"),
    ],
)
def test_argument_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        minimize(sphere, [(-1, 1)] * 2, **{"n_agents": 4, "n_iter": 2, **kwargs})


def test_vectorized_fun_must_return_n_values():
    with pytest.raises(ValueError, match="fun"):
        minimize(lambda X: np.zeros(2), [(-1, 1)] * 2, n_agents=4, n_iter=2, vectorized=True)
    with pytest.raises(ValueError, match="fun"):
        minimize(lambda x: x, [(-1, 1)] * 2, n_agents=4, n_iter=2)


def test_init_is_used():
    init = np.array([[0.1, 0.2], [0.3, -0.4], [-0.5, 0.6]])
    rec = Recorder(sphere, vectorized=True)
    minimize(rec, [(-1, 1)] * 2, n_agents=3, n_iter=2, rng=0, vectorized=True, init=init)
    np.testing.assert_array_equal(np.array(rec.X[:3]), init)


# --------------------------------------------------------------------------------------
# reproducibility
# --------------------------------------------------------------------------------------


def test_reproducible_for_a_seed():
    kw = dict(n_agents=8, n_iter=40, vectorized=True)
    a = minimize(schwefel_1_2, [(-10, 10)] * 4, rng=42, **kw)
    b = minimize(schwefel_1_2, [(-10, 10)] * 4, rng=np.random.default_rng(42), **kw)
    c = minimize(schwefel_1_2, [(-10, 10)] * 4, rng=43, **kw)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.fun == b.fun
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.x_history, b.x_history)
    assert not np.array_equal(a.x, c.x)
    assert not np.array_equal(a.history, c.history)


@pytest.mark.parametrize("leader_update", ["best_so_far", "reference_code"])
def test_vectorized_and_scalar_modes_identical(leader_update):
    kw = dict(n_agents=9, n_iter=60, rng=5, leader_update=leader_update, keep_leaders=True)
    v = minimize(rosenbrock, [(-3, 3)] * 5, vectorized=True, **kw)
    s = minimize(lambda x: float(rosenbrock(x)), [(-3, 3)] * 5, vectorized=False, **kw)
    np.testing.assert_array_equal(v.x, s.x)
    assert v.fun == s.fun
    np.testing.assert_array_equal(v.history, s.history)
    np.testing.assert_array_equal(v.leaders_history, s.leaders_history)


def test_args_are_passed():
    centre = np.array([0.25, -0.5])
    res = minimize(lambda x, c: float(np.sum((x - c) ** 2)), [(-1, 1)] * 2, n_agents=10,
                   n_iter=300, rng=0, args=(centre,))
    np.testing.assert_allclose(res.x, centre, atol=1e-3)


# --------------------------------------------------------------------------------------
# leader bookkeeping
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("f", "bounds"),
    [(sphere, [(-5, 5)] * 3), (step, [(-3, 3)] * 3)],  # step: many ties
    ids=["sphere", "step"],
)
def test_best_so_far_leaders_are_the_three_best_evaluations(f, bounds):
    n_agents = 6
    rec = Recorder(f, vectorized=True)
    leaders = []
    res = minimize(rec, bounds, n_agents=n_agents, n_iter=25, rng=11, vectorized=True,
                   keep_leaders=True, callback=lambda r: leaders.append(r.leaders))
    X, F = np.array(rec.X), np.array(rec.F)
    for t, lead in enumerate(leaders):
        n_seen = (t + 1) * n_agents
        order = np.argsort(F[:n_seen], kind="stable")[:3]  # ties: earlier evaluation
        assert len(set(order.tolist())) == 3
        np.testing.assert_array_equal(lead.fun, F[order])
        np.testing.assert_array_equal(lead.x, X[order])
        np.testing.assert_array_equal(res.leaders_history[t], X[order])
        assert res.history[t] == F[:n_seen].min()
    assert isinstance(res.leaders, Leaders)
    assert res.leaders_history.shape == (25, 3, 3)


def test_best_so_far_demotes_old_alpha():
    # two wolves: the second evaluation is better, so the first becomes beta
    init = np.array([[0.5, 0.5], [0.1, 0.1]])
    leaders = []
    minimize(sphere, [(-1, 1)] * 2, n_agents=2, n_iter=1, rng=0, init=init,
             callback=lambda r: leaders.append(r.leaders))
    np.testing.assert_array_equal(leaders[0].fun, [sphere(init[1]), 0.5, np.inf])
    np.testing.assert_array_equal(leaders[0].x[:2], init[::-1])
    assert np.all(np.isnan(leaders[0].x[2]))
    ref = []
    minimize(sphere, [(-1, 1)] * 2, n_agents=2, n_iter=1, rng=0, init=init,
             leader_update="reference_code", callback=lambda r: ref.append(r.leaders))
    # GWO.m: the old alpha is overwritten, not demoted; beta stays empty at the origin
    np.testing.assert_array_equal(ref[0].fun, [sphere(init[1]), np.inf, np.inf])
    np.testing.assert_array_equal(ref[0].x, [[0.1, 0.1], [0.0, 0.0], [0.0, 0.0]])


def test_leader_update_variants_differ():
    kw = dict(n_agents=10, n_iter=50, rng=3, vectorized=True, keep_leaders=True)
    a = minimize(sphere, [(-10, 10)] * 5, leader_update="best_so_far", **kw)
    b = minimize(sphere, [(-10, 10)] * 5, leader_update="reference_code", **kw)
    assert not np.array_equal(a.history, b.history)
    assert not np.array_equal(a.leaders_history, b.leaders_history)
    # alpha is the best so far in both variants
    assert np.all(np.diff(a.history) <= 0) and np.all(np.diff(b.history) <= 0)
    assert np.all(np.diff(b.leaders.fun) > 0)  # reference code: strictly ordered too


# --------------------------------------------------------------------------------------
# F1-F7 of the GWO paper (cheap version: 3 runs instead of 30)
# --------------------------------------------------------------------------------------

# Bands (low, high) for the mean best value of 3 runs (30 dims, 30 wolves, 500
# iterations; seeds 0-2, F7 noise seeds 1000-1002). Measured over 39 seeds (13
# triples), the mean-of-3 ranged over
#   best_so_far:    F1 5e-32..1e-30   F2 3e-19..4e-18  F3 7e-6..1.1e-2  F4 5e-7..1e-5
#                   F5 26..28         F6 0             F7 1.6e-3..3.7e-3
#   reference_code: F1 2e-28..6e-27   F2 5e-17..2e-16  F3 5e-7..1.2e-4  F4 2e-7..1e-6
#                   F5 27..27         F6 0             F7 1.5e-3..3.0e-3
# (the paper, Table 2: F1 6.6e-28, F2 7.2e-17, F3 3.3e-6, F4 5.6e-7, F5 26.8,
# F7 2.2e-3 -- the reference-code variant reproduces it). The bands leave >= 1.5
# decades of margin. They are two-sided on purpose: the benchmarks all have their
# optimum at (or next to) the origin, and GWO's update is biased towards the origin,
# so a broken schedule such as `a` stuck at 2 does not get *worse* here but far
# *better* (F1 ~1e-46, F2 ~1e-27, F4 ~1e-11 measured), and only the lower bounds
# of F1, F2 and F4 catch it.
F_BANDS = {
    "best_so_far": {
        "F1": (1e-36, 1e-26),
        "F2": (1e-23, 1e-15),
        "F3": (0.0, 1e-1),
        "F4": (1e-9, 1e-4),
        "F5": (0.0, 28.5),
        "F6": (0.0, 0.0),
        "F7": (0.0, 1e-2),
    },
    "reference_code": {
        "F1": (1e-32, 1e-24),
        "F2": (1e-20, 1e-14),
        "F3": (0.0, 1e-1),
        "F4": (1e-9, 1e-4),
        "F5": (0.0, 28.5),
        "F6": (0.0, 0.0),
        "F7": (0.0, 1e-2),
    },
}


@pytest.mark.parametrize("name", sorted(UNIMODAL))
@pytest.mark.parametrize("leader_update", sorted(F_BANDS))
def test_unimodal_benchmarks(leader_update, name):
    f, bounds = UNIMODAL[name]
    best = []
    for seed in range(3):
        args = (np.random.default_rng(1000 + seed),) if name == "F7" else ()
        res = minimize(f, bounds(30), n_agents=30, n_iter=500, rng=seed, vectorized=True,
                       args=args, leader_update=leader_update)
        best.append(res.fun)
    low, high = F_BANDS[leader_update][name]
    assert low <= np.mean(best) <= high


def test_testfunctions_values_and_shapes():
    x = np.array([[1.0, -2.0, 3.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(sphere(x), [14.0, 0.0])
    np.testing.assert_array_equal(schwefel_2_22(x), [12.0, 0.0])
    np.testing.assert_array_equal(schwefel_1_2(x), [1.0 + 1.0 + 4.0, 0.0])
    np.testing.assert_array_equal(schwefel_2_21(x), [3.0, 0.0])
    np.testing.assert_array_equal(rosenbrock(np.ones((2, 4))), [0.0, 0.0])
    assert float(rosenbrock([0.0, 0.0, 0.0])) == 2.0
    np.testing.assert_array_equal(step([[0.49, -0.5, -0.51, 2.5]]), [0 + 0 + 1 + 9])
    assert float(step_reference_code([-0.5, -0.5])) == 0.0
    for name, (f, bounds) in UNIMODAL.items():
        args = (np.random.default_rng(0),) if name == "F7" else ()
        b = bounds(4)
        assert b.shape == (4, 2) and np.all(b[:, 0] < b[:, 1])
        rows = np.random.default_rng(1).uniform(b[:, 0], b[:, 1], (5, 4))
        batch = f(rows, *args)
        assert batch.shape == (5,)
        args = (np.random.default_rng(0),) if name == "F7" else ()
        single = np.array([f(r, *args) for r in rows])
        np.testing.assert_array_equal(batch, single)  # F7: same noise stream
        assert np.ndim(f(rows[0], *args)) == 0
    assert set(PAPER_GWO) == set(UNIMODAL)
    assert PAPER_GWO["F1"] == (6.59e-28, 6.34e-5)


def test_quartic_noise_rng_and_range():
    v = quartic_noise(np.zeros((100, 3)), np.random.default_rng(0))
    assert np.all((v >= 0.0) & (v < 1.0))
    with pytest.raises(ValueError, match="rng"):
        quartic_noise(np.zeros(3), 0)
    with pytest.raises(ValueError, match="x"):
        sphere(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="dim"):
        UNIMODAL["F1"].bounds(0)


# --------------------------------------------------------------------------------------
# property-based
# --------------------------------------------------------------------------------------


@st.composite
def _problems(draw):
    dim = draw(st.integers(1, 4))
    low = np.array(draw(st.lists(st.floats(-1e3, 1e3), min_size=dim, max_size=dim)))
    width = np.array(draw(st.lists(st.floats(1e-3, 1e3), min_size=dim, max_size=dim)))
    target = np.array(draw(st.lists(st.floats(-2e3, 2e3), min_size=dim, max_size=dim)))
    return low, low + width, target


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    problem=_problems(),
    seed=st.integers(0, 2**32 - 1),
    n_agents=st.integers(1, 8),
    n_iter=st.integers(1, 15),
    leader_update=st.sampled_from(["best_so_far", "reference_code"]),
)
def test_property_results_in_bounds_history_nonincreasing(
    problem, seed, n_agents, n_iter, leader_update
):
    low, high, target = problem
    high = np.maximum(high, np.nextafter(low, np.inf))  # float round-off of low + width
    rec = Recorder(lambda X: np.sum((X - target) ** 2, axis=-1), vectorized=True)
    res = minimize(rec, list(zip(low, high)), n_agents=n_agents, n_iter=n_iter, rng=seed,
                   vectorized=True, leader_update=leader_update)
    X = np.array(rec.X)
    assert np.all(X >= low) and np.all(X <= high)
    assert np.all(res.x >= low) and np.all(res.x <= high)
    assert np.all(res.x_history >= low) and np.all(res.x_history <= high)
    assert res.history.shape == (n_iter,)
    assert np.all(np.diff(res.history) <= 0)
    assert res.fun == res.history[-1] == min(rec.F)
    assert res.nfev == n_agents * n_iter
