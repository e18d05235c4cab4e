"""robust/tuning.py pinned (issue 25): the statistics against numpy, the valid plants, the checks'
messages, the aggregation of hand-made per-plant breakdowns, the executor's split of the plants
(a serial fake) and the fields of the robust problem; the runs are 0.05 s on the linear plant."""

import dataclasses

import numpy as np
import pytest

from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear5Plant, Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.optimize.tuning import CostBreakdown, Scenario, TuningProblem, make_problem
from ehservo.optimize.tuning.constraints import SwitchingBound
from ehservo.robust import tuning
from ehservo.robust.design import sample_design
from ehservo.robust.tuning import (
    STATISTICS, RobustTuningProblem, robust_constraints, robust_problem, sampled_plants, statistic, valid_plants,
)
from ehservo.robust.uncertainty import Factor, UncertaintySpace, parse_vary
from ehservo.sim.signals import Step

P0 = SystemParameters()
SHORT = (Scenario(Step(0.01, at=0.01), duration=0.05, name="a"), Scenario(Step(-0.01, at=0.02), duration=0.05,
                                                                          name="b"))


def _base(controller="pid"):
    return make_problem(controller, Linear3Plant(), scenarios=SHORT)


def _fields(problem):
    return {f.name: getattr(problem, f.name) for f in dataclasses.fields(TuningProblem) if f.init}


def test_statistics_over_the_last_axis_against_numpy_by_hand():
    v = np.array([[1.0, 2.0, 3.0, 10.0], [4.0, 0.0, 4.0, 4.0]])
    assert STATISTICS == ("mean", "p95", "max")
    np.testing.assert_array_equal(statistic(v, "mean"), [4.0, 3.0])
    np.testing.assert_array_equal(statistic(v, "max"), [10.0, 4.0])
    # linear interpolation at 0.95 * (4 - 1) = 2.85 between the sorted values 3 and 10, and 4 and 4
    np.testing.assert_allclose(statistic(v, "p95"), [3.0 + 0.85 * 7.0, 4.0], rtol=1e-14)
    with pytest.raises(ValueError) as exc:
        statistic(v, "median")
    assert str(exc.value) == "statistic: must be one of mean, p95, max (got 'median')"


def test_valid_plants_keep_the_row_index_and_skip_invalid_rows():
    space = UncertaintySpace((Factor("mt", "plant", "normal", 25.0, 20.0),))
    rows = np.array([[30.0], [-1.0], [0.0], [12.0]])
    got = valid_plants(Linear3Plant(), space, rows)
    assert [i for i, _ in got] == [0, 3] and [p.params.mt for _, p in got] == [30.0, 12.0]
    assert all(type(p) is Linear3Plant for _, p in got)


def test_valid_plants_skip_an_arithmetic_error_and_pack_at_ts(monkeypatch):
    seen = []

    def pack(self, model, ts):
        seen.append(ts)
        if self.params.mt > 50:
            raise ZeroDivisionError("x")
        return np.zeros(1)

    monkeypatch.setattr(Linear3Plant, "pack", pack)
    space = parse_vary("mt=15..60kg", P0)
    got = valid_plants(Linear3Plant(), space, [[20.0], [55.0]], ts=2e-3)
    assert [i for i, _ in got] == [0] and seen == [2e-3, 2e-3]
    valid_plants(Linear3Plant(), space, [[20.0]])
    assert seen[-1] == 1e-3


def test_sampled_plants_are_the_valid_design_rows():
    space = UncertaintySpace((Factor("mt", "plant", "normal", 25.0, 20.0),))
    plants = sampled_plants(Linear3Plant(), space, 16, seed=4, method="lhs")
    values = sample_design(space, 16, seed=4, method="lhs").values[:, 0]
    assert [p.params.mt for p in plants] == [v for v in values if v > 0]
    with pytest.raises(ValueError) as exc:
        sampled_plants(Linear3Plant(), UncertaintySpace((Factor("mt", "plant", "normal", -50.0, 1.0),)), 3, seed=1)
    assert str(exc.value) == "uncertainty: none of the 3 sampled plants has valid parameters"


def test_the_problem_checks_its_plants_and_statistic():
    base = _base()
    plants = (Linear3Plant(dataclasses.replace(P0, mt=30.0)),)
    ok = RobustTuningProblem(**_fields(base), sampled=list(plants), stat="max")
    assert ok.sampled == plants and isinstance(ok.sampled, tuple)
    assert (ok.stat, ok.uncertainty, ok.sample_seed, ok.design, ok.executor) == ("max", "", None, "sobol", None)
    for sampled in ((), (Linear5Plant(),), (*plants, "plant")):
        with pytest.raises(ValueError) as exc:
            RobustTuningProblem(**_fields(base), sampled=sampled)
        assert str(exc.value) == "sampled: need at least one plant of the problem's type (linear3)"
    with pytest.raises(ValueError) as exc:
        RobustTuningProblem(**_fields(base), sampled=plants, stat="median")
    assert str(exc.value) == "stat: must be one of mean, p95, max (got 'median')"
    assert RobustTuningProblem(**_fields(base), sampled=plants).stat == "mean"
    assert ok.nominal_problem == base and type(ok.nominal_problem) is TuningProblem
    assert ok.describe() == f"{base.describe()}; robust max over 1 sampled plants"


def _bd(total, index, feasible, failed, margins, violated, n_runs=2, sim_time=0.5):
    return CostBreakdown(total=np.array(total), index={"a": np.array(index)}, overshoot={"a": np.array(index) * 2},
                         tv={"a": np.array(index) * 3}, feasible=np.array(feasible), failed=np.array(failed),
                         n_runs=n_runs, sim_time=sim_time, margins={k: np.array(v) for k, v in margins.items()},
                         violated=None if violated is None else np.array(violated))


class Fixed(RobustTuningProblem):
    """The per-plant breakdowns given by hand (the aggregation alone is under test)."""

    def per_plant(self, controllers, *, all_terms=False):
        return PARTS


PARTS = [_bd([1.0, 5.0], [0.1, np.nan], [True, False], [False, False], {"m": [0.5, np.nan]}, [False, False],
             n_runs=2, sim_time=0.25),
         _bd([3.0, 5.0], [0.3, np.nan], [True, True], [True, False], {"m": [0.2, np.nan], "k": [1.0, 2.0]},
             None, n_runs=3, sim_time=0.5),
         _bd([8.0, 5.0], [0.5, 0.7], [True, False], [False, False], {"m": [0.9, 0.1]}, [True, False],
             n_runs=4, sim_time=1.0)]


@pytest.mark.parametrize("stat, want", [("mean", [4.0, 5.0]), ("max", [8.0, 5.0]),
                                        ("p95", [3.0 + 0.9 * 5.0, 5.0])])
def test_evaluate_aggregates_the_plants_by_hand(stat, want):
    prob = Fixed(**_fields(_base()), sampled=(Linear3Plant(),), stat=stat)
    bd = prob.evaluate([None, None])
    np.testing.assert_allclose(bd.total, want, rtol=1e-14)
    np.testing.assert_allclose(bd.index["a"], [0.3, np.nan], rtol=1e-14)
    np.testing.assert_allclose(bd.overshoot["a"], [0.6, np.nan], rtol=1e-14)
    np.testing.assert_allclose(bd.tv["a"], [0.9, np.nan], rtol=1e-14)
    assert bd.feasible.tolist() == [True, False] and bd.failed.tolist() == [True, False]
    assert bd.n_runs == 9 and bd.sim_time == 1.75
    assert list(bd.margins) == ["m", "k"]
    np.testing.assert_array_equal(bd.margins["m"], [0.2, 0.1])
    np.testing.assert_array_equal(bd.margins["k"], [1.0, 2.0])
    assert bd.violated.tolist() == [True, False]


def test_evaluate_without_any_violation_flags_has_none():
    global PARTS
    keep = PARTS
    try:
        PARTS = [dataclasses.replace(p, violated=None) for p in keep]
        assert Fixed(**_fields(_base()), sampled=(Linear3Plant(),)).evaluate([None, None]).violated is None
    finally:
        PARTS = keep


class Serial:
    def __init__(self, workers, threads=None, lose=False):
        self.info = type("Info", (), {"n_workers": workers})()
        self.numba_threads, self.lose, self.jobs = threads, lose, []

    def map_unordered(self, fn, jobs):
        self.jobs = list(jobs)
        for i in reversed(range(len(jobs))):  # out of order
            yield i, (RuntimeError("lost") if self.lose and i == 0 else fn(jobs[i]))


def _plants(n):
    return tuple(Linear3Plant(dataclasses.replace(P0, mt=20.0 + 5.0 * k)) for k in range(n))


@pytest.mark.parametrize("workers, sizes", [(2, [3, 2]), (1, [5]), (8, [1, 1, 1, 1, 1])])
def test_an_executor_gets_the_plants_in_groups_and_the_order_is_kept(workers, sizes, monkeypatch):
    base = _base()
    plants = _plants(5)
    threads = []
    monkeypatch.setattr(tuning, "set_numba_threads", threads.append)
    ex = Serial(workers, threads=2)
    prob = RobustTuningProblem(**_fields(base), sampled=plants, executor=ex)
    ctrls = prob.controllers(base.from_unit(np.zeros((1, base.dim))))
    parts = prob.per_plant(ctrls)
    assert [len(j[1]) for j in ex.jobs] == sizes and threads == [2] * len(sizes)
    assert [p for j in ex.jobs for p in j[1]] == list(plants)
    assert all(j[0] == base and j[2] == list(ctrls) and j[3] == 2 and j[4] is False for j in ex.jobs)
    local = RobustTuningProblem(**_fields(base), sampled=plants).per_plant(ctrls)
    assert [p.total.tolist() for p in parts] == [p.total.tolist() for p in local]
    assert len(set(float(p.total[0]) for p in parts)) == 5  # five different plants, in order


def test_a_lost_task_raises_and_no_threads_are_set_in_process(monkeypatch):
    threads = []
    monkeypatch.setattr(tuning, "set_numba_threads", threads.append)
    base = _base()
    prob = RobustTuningProblem(**_fields(base), sampled=_plants(2), executor=Serial(2, lose=True))
    with pytest.raises(RuntimeError, match="lost"):
        prob.per_plant([None])
    RobustTuningProblem(**_fields(base), sampled=_plants(2)).per_plant([None])
    assert threads == []  # no thread count (the executor's None, or in process): never set


def test_per_plant_designs_on_the_nominal_model():
    base = make_problem("smc", Linear3Plant(), scenarios=SHORT)
    plant = _plants(1)[0]
    prob = RobustTuningProblem(**_fields(base), sampled=(plant,))
    ctrls = prob.controllers(base.from_unit(np.zeros((1, base.dim))))
    (got,) = prob.per_plant(ctrls)
    want = dataclasses.replace(base, plant=plant, model=P0).evaluate(ctrls, all_terms=False)
    own = dataclasses.replace(base, plant=plant, model=plant.params).evaluate(ctrls, all_terms=False)
    assert got.total.tolist() == want.total.tolist() and got.total.tolist() != own.total.tolist()


def test_robust_problem_records_where_its_plants_came_from():
    base = _base()
    space = parse_vary("mt=15..60kg", P0)
    prob = robust_problem(base, space, 3, seed=0, stat="p95", method="lhs", executor="ex")
    values = sample_design(space, 3, seed=0, method="lhs").values[:, 0]
    assert [p.params.mt for p in prob.sampled] == values.tolist()
    assert (prob.stat, prob.uncertainty, prob.sample_seed, prob.design, prob.executor) == (
        "p95", space.spec(), 0, "lhs", "ex")
    assert isinstance(prob.sample_seed, int) and prob.nominal_problem == base
    default = robust_problem(base, space, 2)
    assert (default.stat, default.sample_seed, default.design) == ("mean", 1, "sobol")
    assert [p.params.mt for p in default.sampled] == sample_design(space, 2, seed=1).values[:, 0].tolist()


def test_robust_constraints_raise_only_a_smaller_switching_bound():
    plant = BenchPlant()
    base = make_problem("smc", plant, scenarios=SHORT)
    (con,) = base.constraints
    strong = dataclasses.replace(con, min_amplitude=10.0)
    weak = dataclasses.replace(con, min_amplitude=0.0)
    light = plant.replace(coulomb_force=120.0, static_force=150.0)
    plants = [plant, light]
    from ehservo.optimize.tuning.constraints import bench_disturbance

    top = max(bench_disturbance(p, SHORT).total_v for p in plants)
    assert robust_constraints(dataclasses.replace(base, constraints=(strong,)), plants) == (strong,)
    (raised,) = robust_constraints(dataclasses.replace(base, constraints=(weak,)), plants)
    assert isinstance(raised, SwitchingBound) and raised.min_amplitude == top and type(raised.min_amplitude) is float
    exact = dataclasses.replace(con, min_amplitude=top)
    assert robust_constraints(dataclasses.replace(base, constraints=(exact,)), plants)[0] is exact
    # a plant without friction has no bound: the constraint stays
    assert robust_constraints(dataclasses.replace(base, constraints=(weak,)), [Linear3Plant()]) == (weak,)
    dsvsc = make_problem("dsvsc", Linear3Plant(), scenarios=SHORT)
    assert robust_constraints(dsvsc, [Linear3Plant()]) == dsvsc.constraints


def test_statistics_take_the_last_axis_of_any_shape():
    v = np.arange(24.0).reshape(2, 3, 4) ** 2
    np.testing.assert_array_equal(statistic(v, "mean"), v.mean(axis=2))
    np.testing.assert_array_equal(statistic(v, "max"), v[:, :, 3])
    # linear interpolation at 0.95 * 3 = 2.85 between the sorted values at 2 and 3
    np.testing.assert_allclose(statistic(v, "p95"), v[:, :, 2] + 0.85 * (v[:, :, 3] - v[:, :, 2]), rtol=1e-14)


def test_the_problem_needs_its_sampled_plants():
    with pytest.raises(ValueError, match=r"^sampled: need at least one plant of the problem's type \(linear3\)$"):
        RobustTuningProblem(**_fields(_base()))


def test_sampled_plants_pack_at_1_ms_unless_told(monkeypatch):
    seen = []
    original = Linear3Plant.pack

    def pack(self, model, ts):
        seen.append(ts)
        return original(self, model, ts)

    monkeypatch.setattr(Linear3Plant, "pack", pack)
    space = parse_vary("mt=15..60kg", P0)
    sampled_plants(Linear3Plant(), space, 2, seed=1)
    sampled_plants(Linear3Plant(), space, 1, seed=1, ts=5e-4)
    assert seen == [1e-3, 1e-3, 5e-4]


def test_evaluate_computes_every_term_unless_told_otherwise():
    """As TuningProblem.evaluate: all_terms=True (the default) gives the overshoot and total
    variation of every scenario even at zero weight, the plants' mean (a bug until the sixth
    session: the robust evaluate always asked the plants for the optimizers' fast path)."""
    base = _base()
    assert base.overshoot_weight == 0.0 and base.tv_weight == 0.0
    plants = _plants(2)
    prob = RobustTuningProblem(**_fields(base), sampled=plants)
    ctrls = prob.controllers(base.from_unit(np.zeros((1, base.dim))))
    full = prob.evaluate(ctrls)
    each = [dataclasses.replace(base, plant=p, model=P0).evaluate(ctrls) for p in plants]
    for s in ("a", "b"):
        assert np.isfinite(full.overshoot[s]).all() and np.isfinite(full.tv[s]).all()
        np.testing.assert_allclose(full.overshoot[s], (each[0].overshoot[s] + each[1].overshoot[s]) / 2, rtol=1e-12)
        np.testing.assert_allclose(full.tv[s], (each[0].tv[s] + each[1].tv[s]) / 2, rtol=1e-12)
    fast = prob.evaluate(ctrls, all_terms=False)
    assert np.isnan(fast.overshoot["a"]).all() and np.isnan(fast.tv["b"]).all()
    assert fast.total.tolist() == full.total.tolist()
    assert np.isnan(prob.per_plant(ctrls)[0].tv["a"]).all()
    assert np.isfinite(prob.per_plant(ctrls, all_terms=True)[1].tv["a"]).all()


def test_the_executor_is_neither_compared_nor_shown():
    base = _base()
    a = RobustTuningProblem(**_fields(base), sampled=_plants(1), executor="ex1")
    b = RobustTuningProblem(**_fields(base), sampled=_plants(1), executor="ex2")
    assert a == b and "ex1" not in repr(a) and "executor=" not in repr(a)


def test_one_sampled_plant_is_its_own_breakdown():
    base = _base()
    plant = _plants(1)[0]
    prob = RobustTuningProblem(**_fields(base), sampled=(plant,), stat="p95")
    ctrls = prob.controllers(base.from_unit(np.zeros((1, base.dim))))
    got = prob.evaluate(ctrls)
    own = dataclasses.replace(base, plant=plant, model=P0).evaluate(ctrls)
    assert got.total.tolist() == own.total.tolist() and got.index["a"].tolist() == own.index["a"].tolist()
