"""The calibration to metric targets, pinned by hand (issue 25, mutation testing).

``identify/calibrate.py`` with ``simulate_batch`` replaced by a recorder that hands each
plant back as its "simulation result" (``failed`` where the test says so), and metrics
that read the plant's parameters: the residuals, the Grey Wolf start population, the
forward differences of the Jacobian, the counters and the tables are then checked against
numbers computed here by hand (numpy's generator, closed forms). No simulation: a few ms.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import ehservo.identify.calibrate as cal
from ehservo.model.linear import Linear3Plant

KSV0 = Linear3Plant().params.Ksv


class _Batch:
    def __init__(self, runs, failed):
        self.runs, self.failed = runs, failed


class _Recorder:
    """``simulate_batch`` stand-in: records every call, returns the plants themselves."""

    def __init__(self, fail=lambda plant: False):
        self.calls, self.fail = [], fail

    def __call__(self, plants, controller, reference, **kwargs):
        self.calls.append((list(plants), controller, reference, kwargs))
        return _Batch(list(plants), [bool(self.fail(p)) for p in plants])

    @property
    def simulated(self):
        return sum(len(c[0]) for c in self.calls)


def _ksv(plant):
    return {"k": plant.params.Ksv * 1e3}  # mm-ish units: 1e3 Ksv


def _run(target, scale=0.5, **kw):
    return cal.MetricRun(name=kw.pop("name", "r"), controller="ctl", reference="ref", duration=0.25,
                         metrics=kw.pop("metrics", _ksv), targets={"k": target}, scales={"k": scale}, **kw)


def test_run_metrics_of_passes_the_run_and_empties_failed_runs(monkeypatch):
    rec = _Recorder(fail=lambda p: p.params.Ksv > 0.008)
    monkeypatch.setattr(cal, "simulate_batch", rec)
    start = Linear3Plant()
    plants = [Linear3Plant(start.params.replace(Ksv=v)) for v in (0.004, 0.009, 0.006)]
    run = _run(5.0, estimator="est", daq="daq", seed=7, ts=2e-3)
    out = cal.run_metrics_of(plants, run, start)
    assert out == [{"k": pytest.approx(4.0)}, {}, {"k": pytest.approx(6.0)}]
    got_plants, controller, reference, kw = rec.calls[0]
    assert got_plants == plants and controller == "ctl" and reference == "ref"
    assert kw == {"duration": 0.25, "ts": 2e-3, "estimator": "est", "daq": "daq", "model": start.params,
                  "rng": 7, "log": True}
    model = start.params.replace(Ksv=0.005)  # a design model given replaces the start plant's
    cal.run_metrics_of(plants[:1], _run(5.0, model=model), start)
    assert rec.calls[1][3]["model"] is model and rec.calls[1][3]["rng"] == 0 and rec.calls[1][3]["ts"] == 1e-3


def test_residuals_scale_mark_missing_and_clip():
    runs = [cal.MetricRun("a", "c", "r", 1.0, _ksv, {"x": 1.0, "y": -2.0}, {"x": 0.5, "y": 4.0}),
            cal.MetricRun("b", "c", "r", 1.0, _ksv, {"z": 10.0}, {"z": 1e-4})]
    metrics = [[{"x": 2.0, "y": 2.0}, {"x": None, "y": math.nan}, {"y": math.inf}],
               [{"z": 10.5}, {"z": 9.0}, {"z": -math.inf}]]
    got = cal._residuals(metrics, runs)
    want = np.array([[2.0, 1.0, 1e3],      # (2-1)/0.5, (2+2)/4, 0.5/1e-4 clipped at 1e3
                     [20.0, 20.0, -1e3],   # None and NaN: 20; -1/1e-4 clipped at -1e3
                     [20.0, 20.0, 20.0]])  # missing key and infinities: 20
    assert got.shape == (3, 3)
    np.testing.assert_array_equal(got, want)
    assert cal._MISSING == 20.0


def test_metric_table_lists_every_target_with_the_plants_value(monkeypatch):
    rec = _Recorder(fail=lambda p: p.params.Ksv > 0.008)
    monkeypatch.setattr(cal, "simulate_batch", rec)
    start = Linear3Plant()
    runs = [cal.MetricRun("one", "c", "r", 1.0, lambda p: {"k": 3.0, "m": None}, {"k": 2.0, "m": 1.0},
                          {"k": 1.0, "m": 1.0}),
            cal.MetricRun("two", "c", "r", 1.0, _ksv, {"k": 4.5}, {"k": 1.0})]
    plant = Linear3Plant(start.params.replace(Ksv=0.004))
    assert cal.metric_table(plant, runs, start) == [
        {"run": "one", "metric": "k", "target": 2.0, "value": 3.0},
        {"run": "one", "metric": "m", "target": 1.0, "value": None},
        {"run": "two", "metric": "k", "target": 4.5, "value": pytest.approx(4.0)}]
    failed = Linear3Plant(start.params.replace(Ksv=0.009))
    assert cal.metric_table(failed, runs[1:], start) == [{"run": "two", "metric": "k", "target": 4.5,
                                                          "value": None}]
    assert all(c[3]["model"] is start.params for c in rec.calls)


def test_calibrate_start_population_jacobian_counters_and_tables(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)
    seen = []
    plant = Linear3Plant()
    low, high = 0.5 * KSV0, 2.0 * KSV0
    target = 1e3 * 1.3 * KSV0
    runs = [_run(target, name="a"), _run(target, scale=0.25, name="b")]
    res = cal.calibrate(plant, runs, ["Ksv"], bounds={"Ksv": (low, high)}, n_agents=5, n_iter=3,
                        max_nfev=20, diff_step=0.05, rng=3, callback=lambda n, best: seen.append((n, best)))
    lower, upper = math.log(low / KSV0), math.log(high / KSV0)
    # the Grey Wolf's first population: the start (theta 0) then uniform draws of the seed's generator
    first = np.array([p.params.Ksv for p in rec.calls[0][0]])
    draws = lower + (upper - lower) * np.random.default_rng(3).random((5, 1))[:, 0]
    np.testing.assert_allclose(first, KSV0 * np.exp(np.r_[0.0, draws[1:]]), rtol=1e-12)
    assert len(rec.calls[0][0]) == 5 and rec.calls[1][0] == rec.calls[0][0]  # every run, same candidates
    # the fit: metric 1e3 Ksv reaches its target exactly inside the box
    assert res.estimate == {"Ksv": pytest.approx(1.3 * KSV0, rel=1e-6)}
    assert res.plant.params.Ksv == pytest.approx(1.3 * KSV0, rel=1e-6)
    assert res.cost == pytest.approx(0.0, abs=1e-10) and res.cost >= 0.0
    assert [p.name for p in res.free] == ["Ksv"] and res.free[0].low == low and res.free[0].high == high
    assert res.table == [{"run": "a", "metric": "k", "target": target, "value": pytest.approx(target, rel=1e-6)},
                         {"run": "b", "metric": "k", "target": target, "value": pytest.approx(target, rel=1e-6)}]
    assert res.start_table == [{"run": r, "metric": "k", "target": target, "value": pytest.approx(1e3 * KSV0)}
                               for r in ("a", "b")]
    assert res.message and res.wall_time > 0.0
    # the counter: every candidate of every run, the two tables (one plant per run each) left out
    assert res.nsim == rec.simulated - 2 * len(runs)
    # the callback after every cost evaluation of the Grey Wolf: the running count and best cost
    assert [n for n, _ in seen] == [10 * (i + 1) for i in range(3)]
    costs = []
    for i in range(3):
        ks = np.array([p.params.Ksv for p in rec.calls[2 * i][0]]) * 1e3
        costs.append(0.5 * (((ks - target) / 0.5) ** 2 + ((ks - target) / 0.25) ** 2))
    np.testing.assert_allclose([b for _, b in seen], np.minimum.accumulate([c.min() for c in costs]), rtol=1e-12)
    # least squares: each evaluation is the point and its forward step of diff_step in log (a pair)
    ls_calls = rec.calls[6:-4]  # after the Grey Wolf, before the two tables (one call per run each)
    assert ls_calls and all(len(c[0]) == 2 for c in ls_calls)
    for c in ls_calls:
        a, b = (p.params.Ksv for p in c[0])
        assert b / a == pytest.approx(math.exp(0.05), rel=1e-12)


def test_calibrate_steps_back_at_the_upper_bound_and_counts_only_valid_plants(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)
    invalid = []
    real_apply = cal.apply_values

    def apply(plant, pars, values):  # a candidate above 1.9 Ksv0 is refused as an invalid plant
        if values[0] > 1.9 * KSV0:
            invalid.append(values[0])
            raise ValueError("Ksv: too large")
        return real_apply(plant, pars, values)

    monkeypatch.setattr(cal, "apply_values", apply)
    plant = Linear3Plant()
    low, high = 0.5 * KSV0, 1.8 * KSV0  # the target lies beyond the upper bound: the fit ends on it
    runs = [_run(1e3 * 2.5 * KSV0, scale=1.0)]
    res = cal.calibrate(plant, runs, ["Ksv"], bounds={"Ksv": (low, high)}, n_agents=4, n_iter=2,
                        max_nfev=10, diff_step=0.1, rng=0)
    assert res.estimate["Ksv"] == pytest.approx(high, rel=1e-9)
    want = 0.5 * (1e3 * (high - 2.5 * KSV0)) ** 2
    assert res.cost == pytest.approx(want, rel=1e-9)
    # near the upper bound the step goes down (th + diff_step > upper): the partner lies below
    pairs = [[p.params.Ksv for p in c[0]] for c in rec.calls[2:-2]]
    assert pairs and all(len(p) == 2 for p in pairs)
    upper = math.log(high / KSV0)
    steps = [math.log(b / a) for a, b in pairs]
    want_steps = [-0.1 if math.log(a / KSV0) + 0.1 > upper else 0.1 for a, _ in pairs]
    np.testing.assert_allclose(steps, want_steps, rtol=1e-9)
    assert -0.1 in want_steps and steps[-1] == pytest.approx(-0.1)
    assert not invalid  # the box (1.8 Ksv0) keeps every candidate valid
    assert res.nsim == rec.simulated - 2


def test_calibrate_invalid_candidates_get_the_missing_residual(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)
    real_apply = cal.apply_values
    calls = []

    def apply(plant, pars, values):
        calls.append(values[0])
        if values[0] > 1.2 * KSV0 and len(calls) <= 4:  # only in the first population
            raise ValueError("refused")
        return real_apply(plant, pars, values)

    monkeypatch.setattr(cal, "apply_values", apply)
    seen = []
    runs = [_run(1e3 * KSV0, scale=1e-4)]  # the start is the answer: cost 0
    draws = math.log(0.5) + math.log(4.0) * np.random.default_rng(1).random(4)
    values = KSV0 * np.exp(np.r_[0.0, draws[1:]])
    res = cal.calibrate(Linear3Plant(), runs, ["Ksv"], bounds={"Ksv": (0.5 * KSV0, 2.0 * KSV0)}, n_agents=4,
                        n_iter=1, max_nfev=3, rng=1, callback=lambda n, best: seen.append((n, best)))
    np.testing.assert_allclose(calls[:4], values, rtol=1e-12)
    valid = values <= 1.2 * KSV0
    assert [p.params.Ksv for p in rec.calls[0][0]] == pytest.approx(values[valid].tolist(), rel=1e-12)
    n_valid = int(valid.sum())
    assert seen[0][0] == n_valid  # only the plants simulated count
    ks = 1e3 * values
    res_rows = np.where(valid, np.clip((ks - 1e3 * KSV0) / 1e-4, -1e3, 1e3), 20.0)
    assert seen[0][1] == pytest.approx(min(0.5 * res_rows ** 2), abs=1e-12)
    assert seen[0][1] == 0.0  # the start (theta 0) is the first wolf
    assert res.estimate["Ksv"] == pytest.approx(KSV0, rel=1e-9)
    assert res.cost == pytest.approx(0.0, abs=1e-12)


def test_calibrate_keeps_the_grey_wolf_when_least_squares_ends_worse(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)

    def step_metric(plant):  # piecewise constant: least squares' differences see no slope at all
        return {"k": float(np.floor(plant.params.Ksv / KSV0 * 4.0))}

    runs = [_run(5.0, scale=1.0, metrics=step_metric)]
    res = cal.calibrate(Linear3Plant(), runs, ["Ksv"], bounds={"Ksv": (0.5 * KSV0, 2.0 * KSV0)}, n_agents=8,
                        n_iter=3, max_nfev=2, diff_step=0.01, rng=2)
    ratio = res.estimate["Ksv"] / KSV0
    assert 1.25 <= ratio < 1.5  # floor(4 ratio) == 5
    assert res.cost == 0.0
    assert res.table[0]["value"] == 5.0 and res.start_table[0]["value"] == 4.0


def test_frozen_results_and_their_defaults():
    import dataclasses

    run = cal.MetricRun("r", "c", "ref", 1.0, _ksv, {"k": 1.0}, {"k": 1.0})
    assert (run.estimator, run.daq, run.model, run.seed, run.ts) == (None, None, None, 0, 1e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        run.seed = 1
    res = cal.CalibrationResult(plant=PLANT_, free=[], estimate={}, cost=0.0, table=[], nsim=0, wall_time=0.0)
    assert res.message == "" and res.start_table == [] and res.start_table is not cal.CalibrationResult(
        plant=PLANT_, free=[], estimate={}, cost=0.0, table=[], nsim=0, wall_time=0.0).start_table
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.cost = 1.0


PLANT_ = Linear3Plant()


def test_calibrate_defaults_and_the_jacobian_callable(monkeypatch):
    import time

    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)
    real_ls = cal.least_squares
    seen = {}

    last = []

    def ls(fun, x0, **kw):
        seen.update(fun=fun, x0=np.array(x0), **kw)

        def recorded(x):
            last.append(np.array(x))
            return fun(x)

        return real_ls(recorded, x0, **kw)

    monkeypatch.setattr(cal, "least_squares", ls)

    def metrics(plant):  # smooth, not linear in log Ksv: the Jacobian changes with the point
        r = plant.params.Ksv / KSV0
        return {"k": r * r, "m": 1.0 / r}

    runs = [cal.MetricRun("r", "c", "ref", 1.0, metrics, {"k": 1.44, "m": 1.0 / 1.2}, {"k": 0.1, "m": 0.2})]
    before = time.perf_counter()
    res = cal.calibrate(PLANT_, runs, ["Ksv"])
    elapsed = time.perf_counter() - before
    assert 0.0 < res.wall_time <= elapsed
    assert res.estimate["Ksv"] == pytest.approx(1.2 * KSV0, rel=1e-5)
    # the defaults: 12 wolves x 10 iterations, the seed 0, a 2 % step, 15 evaluations of least squares
    assert len(rec.calls[0][0]) == 12 and all(len(c[0]) == 12 for c in rec.calls[:10]) and len(rec.calls[10][0]) == 2
    free = res.free[0]
    lo, hi = math.log(free.low / KSV0), math.log(free.high / KSV0)
    draws = lo + (hi - lo) * np.random.default_rng(0).random((12, 1))[:, 0]
    np.testing.assert_allclose([p.params.Ksv for p in rec.calls[0][0]][1:], KSV0 * np.exp(draws[1:]), rtol=1e-12)
    a, b = (p.params.Ksv for p in rec.calls[10][0])
    assert math.log(b / a) == pytest.approx(0.02, rel=1e-9)
    assert seen["max_nfev"] == 15 and seen["method"] == "trf"
    np.testing.assert_allclose(seen["bounds"], ([lo], [hi]), rtol=1e-12)

    def resid(x):  # the scaled residuals at log step x, by hand
        r = math.exp(x)
        return np.array([(r * r - 1.44) / 0.1, (1.0 / r - 1.0 / 1.2) / 0.2])

    jac = seen["jac"]
    n = rec.simulated
    th = last[-1]  # the last point least squares evaluated
    got = jac(th)
    assert rec.simulated == n  # the Jacobian of the last evaluated point is cached
    np.testing.assert_allclose(got[:, 0], (resid(th[0] + 0.02) - resid(th[0])) / 0.02, rtol=1e-9)
    other = np.array([0.3])
    np.testing.assert_allclose(jac(other)[:, 0], (resid(0.32) - resid(0.3)) / 0.02, rtol=1e-9)
    assert rec.simulated == n + 2
    np.testing.assert_allclose(seen["fun"](np.array([-0.1])), resid(-0.1), rtol=1e-12)


def _fake_gwo(monkeypatch, x, fun):
    calls = []

    def minimize(costs, bounds, **kw):
        calls.append((bounds, kw))
        return SimpleNamespace(x=np.array(x, dtype=float), fun=fun)

    monkeypatch.setattr(cal, "gwo", SimpleNamespace(minimize=minimize))
    return calls


def test_least_squares_starts_at_the_clipped_wolf_and_wins_ties(monkeypatch):
    from types import SimpleNamespace as NS

    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)
    runs = [_run(1e3 * KSV0, scale=1.0)]
    box = {"Ksv": (0.5 * KSV0, 2.0 * KSV0)}
    upper = math.log(2.0)
    starts = []

    def scripted(x, cost):
        def ls(fun, x0, **kw):
            starts.append(np.array(x0))
            return NS(x=np.array(x, dtype=float), cost=cost, message="scripted")
        return ls

    _fake_gwo(monkeypatch, [5.0], 0.25)  # beyond the box: clipped to its upper edge
    monkeypatch.setattr(cal, "least_squares", scripted([0.1], 0.25))  # a tie: least squares' point
    res = cal.calibrate(PLANT_, runs, ["Ksv"], bounds=box)
    np.testing.assert_allclose(starts[-1], [upper], rtol=1e-12)
    assert res.estimate["Ksv"] == pytest.approx(KSV0 * math.exp(0.1), rel=1e-12) and res.cost == 0.25
    assert res.message == "scripted"
    monkeypatch.setattr(cal, "least_squares", scripted([0.1], 0.3))  # worse: the wolf's (clipped) point
    res = cal.calibrate(PLANT_, runs, ["Ksv"], bounds=box)
    assert res.estimate["Ksv"] == pytest.approx(2.0 * KSV0, rel=1e-12) and res.cost == 0.25
    _fake_gwo(monkeypatch, [math.nan], math.inf)  # no finite wolf: least squares from the start values
    monkeypatch.setattr(cal, "least_squares", scripted([0.2], 1.0))
    res = cal.calibrate(PLANT_, runs, ["Ksv"], bounds=box)
    np.testing.assert_array_equal(starts[-1], [0.0])
    assert res.estimate["Ksv"] == pytest.approx(KSV0 * math.exp(0.2), rel=1e-12) and res.cost == 1.0


def test_forward_step_at_exactly_the_upper_bound_stays_forward(monkeypatch):
    rec = _Recorder()
    monkeypatch.setattr(cal, "simulate_batch", rec)
    high = 2.0 * KSV0
    upper = math.log(high / KSV0)
    ds = 0.0625  # a power of 2: (upper - ds) + ds == upper exactly
    x0 = upper - ds
    assert x0 + ds == upper
    _fake_gwo(monkeypatch, [x0], 1e9)
    cal.calibrate(PLANT_, [_run(1e3 * KSV0, scale=1.0)], ["Ksv"], bounds={"Ksv": (0.5 * KSV0, high)},
                  diff_step=ds, max_nfev=1)
    a, b = (p.params.Ksv for p in rec.calls[0][0])
    assert a == pytest.approx(KSV0 * math.exp(x0), rel=1e-12)
    assert b == pytest.approx(high, rel=1e-12)  # th + ds == upper is not beyond it: the step goes up
