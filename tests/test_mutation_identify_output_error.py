"""The output-error fit's machinery, pinned by hand (issue 25, mutation testing).

``identify/output_error.py`` with ``simulate_experiment`` replaced by a closed-form
"simulator" of two parameters (``y = 0.01 a (1 - exp(-8 b t))``, ``P1 = 1e6 (1 + a t)``,
``a = Ksv / Ksv0``, ``b = Ap / Ap0``): the scaled residuals, the costs, the forward
differences and their steps at the bounds, the caches, the joint records' sums and
segments, the record checks, the channel scales, the segment lengths, the rounds of the
local fit and the choice among the starts are recomputed here from their definitions
(numpy's generator, scipy's Sobol design, scripted ``least_squares`` results). No plant
is simulated: a few ms per test.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import qmc

import ehservo.identify.model_error as me
import ehservo.identify.output_error as oe
from ehservo.identify.data import DataError, dataset_from_arrays, noise_floor
from ehservo.identify.experiment import Experiment
from ehservo.identify.parameters import FreeParameter, free_parameters
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear3Plant
from ehservo.sim.daq import Daq

PLANT = Linear3Plant()
KSV0, AP0 = PLANT.params.Ksv, PLANT.params.Ap
TS = 0.01


def _curves(a, b, t):
    return 0.01 * a * (1.0 - np.exp(-8.0 * b * t)), 1e6 * (1.0 + a * t)


def _record(duration=1.0, a=1.2, b=0.8, source="rec.csv", pressures=True, r=False, ts=TS):
    t = np.arange(int(round(duration / ts)) + 1) * ts
    y, p1 = _curves(a, b, t)
    wiggle = 1e-5 * np.sin(7.3 * np.arange(t.size))  # a noise floor of its own
    cols = {"t": t, "u": np.sin(t), "y": y + wiggle}
    if pressures:
        cols["P1"] = p1 + 1e3 * np.cos(5.1 * np.arange(t.size))
    if r:
        cols["r"] = np.zeros(t.size)
    return dataset_from_arrays(cols, source=source)


class _Sim:
    """``simulate_experiment`` stand-in: the closed-form curves of each plant's (Ksv, Ap)."""

    def __init__(self, nan_below=None):
        self.calls, self.nan_below = [], nan_below

    def __call__(self, experiment, data, plants, channels):
        a = np.array([p.params.Ksv / KSV0 for p in plants])
        b = np.array([p.params.Ap / AP0 for p in plants])
        self.calls.append((a.copy(), b.copy(), list(channels), data))
        y, p1 = _curves(a[:, None], b[:, None], data.t[None, :])
        if self.nan_below is not None:
            y[a < self.nan_below, 0] = np.nan
        out = {"y": y, "P1": p1, "P2": 2.0 * p1}
        return {c: out[c] for c in channels}, np.zeros(len(plants), dtype=bool)


@pytest.fixture
def sim(monkeypatch):
    s = _Sim()
    monkeypatch.setattr(oe, "simulate_experiment", s)
    return s


def _free(low=0.5, high=2.0):
    return free_parameters(PLANT, ["Ksv", "Ap"], {"Ksv": (low * KSV0, high * KSV0), "Ap": (low * AP0, high * AP0)})


def _problem(data, channels=("y", "P1"), sigma=None, callback=None, free=None):
    return oe._Problem(Experiment(PLANT), data, free or _free(), list(channels),
                       sigma or {"y": 1e-4, "P1": 1e3}, callback=callback)


def _hand_res(a, b, data, sigma, channels=("y", "P1")):
    y, p1 = _curves(a, b, data.t)
    sims = {"y": y, "P1": p1}
    return np.concatenate([(sims[c] - (data.y if c == "y" else data.channels[c])) / sigma[c] for c in channels])


def test_values_apply_the_offset_of_a_signed_parameter():
    free = [FreeParameter("Kf", "plant", 40.0, 10.0, 100.0, "V/m"),
            FreeParameter("spool_lap", "bench", 0.02, -0.05, 0.1, "1", 1.0)]
    p = oe._Problem(Experiment(PLANT), _record(), free, ["y"], {"y": 1.0})
    np.testing.assert_array_equal(p.start, [40.0, 0.02])
    np.testing.assert_array_equal(p.offset, [0.0, 1.0])
    np.testing.assert_allclose(p.values(np.array([math.log(2.0), math.log(0.5)])), [80.0, 1.02 * 0.5 - 1.0],
                               rtol=1e-14)


def test_simulate_residuals_costs_and_progress(sim, monkeypatch):
    data = _record()
    real_apply = oe.apply_values

    def apply(plant, free, values):
        if values[0] > 1.5 * KSV0:
            raise ValueError("Ksv: too large")
        return real_apply(plant, free, values)

    monkeypatch.setattr(oe, "apply_values", apply)
    sim.nan_below = 0.7
    seen = []
    p = _problem(data, callback=seen.append)
    thetas = np.log([[1.0, 1.0], [1.2, 0.8], [1.7, 1.0], [0.6, 1.1]])
    plants, bad = p.plants(thetas)
    assert plants[2] is p.experiment.plant and bad.tolist() == [False, False, True, False]
    assert plants[1].params.Ksv == pytest.approx(1.2 * KSV0) and plants[1].params.Ap == pytest.approx(0.8 * AP0)
    out, failed = p.simulate(thetas)
    assert failed.tolist() == [False, False, True, False]
    assert (p.nsim, p.ncall) == (4, 1) and p.sim_time > 0.0
    assert sim.calls[0][2] == ["y", "P1"]
    np.testing.assert_array_equal(p.measured("y"), data.y)
    np.testing.assert_array_equal(p.measured("P1"), data.channels["P1"])
    res = p.residuals(out, failed)
    sigma = {"y": 1e-4, "P1": 1e3}
    assert res.shape == (4, 2 * data.n)
    np.testing.assert_allclose(res[0], _hand_res(1.0, 1.0, data, sigma), rtol=1e-12)
    np.testing.assert_allclose(res[1], _hand_res(1.2, 0.8, data, sigma), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(res[2], np.full(2 * data.n, 1e3))  # failed (invalid) row
    want3 = _hand_res(0.6, 1.1, data, sigma)
    want3[0] = 1e3  # only the non-finite sample
    np.testing.assert_allclose(res[3], want3, rtol=1e-12)
    assert oe._FAILED == 1e3
    costs = p.costs(np.log([[1.0, 1.0], [1.2, 0.8]]))
    want = [0.5 * float(r @ r) for r in (_hand_res(1.0, 1.0, data, sigma), _hand_res(1.2, 0.8, data, sigma))]
    np.testing.assert_allclose(costs, want, rtol=1e-9)
    assert seen == [oe.FitProgress("start", 6, pytest.approx(min(want), rel=1e-9))]
    assert p.best == pytest.approx(min(want), rel=1e-9)
    p.stage = "local"
    p.costs(np.log([[1.0, 1.0]]))  # worse than the best so far: the best stays
    assert seen[-1] == oe.FitProgress("local", 7, pytest.approx(min(want), rel=1e-9))


def test_steps_fun_jacobian_cache_and_channel_rms(sim):
    data = _record()
    seen = []
    p = _problem(data, callback=seen.append)
    assert oe.DIFF_STEP == 1e-4
    lower, upper = np.array([-1.0, -1.0]), np.array([5e-5, 1e-4])
    np.testing.assert_array_equal(p.steps(np.zeros(2), lower, upper), [-1e-4, 1e-4])  # at exactly upper: +h
    theta = np.zeros(2)
    res0 = p.fun(theta, lower, upper)
    sigma = {"y": 1e-4, "P1": 1e3}
    np.testing.assert_allclose(res0, _hand_res(1.0, 1.0, data, sigma), rtol=1e-12)
    a, b, _, _ = sim.calls[-1]
    np.testing.assert_allclose(a, [1.0, math.exp(-1e-4), 1.0], rtol=1e-14)
    np.testing.assert_allclose(b, [1.0, 1.0, math.exp(1e-4)], rtol=1e-14)
    jac = np.column_stack([(_hand_res(math.exp(-1e-4), 1.0, data, sigma) - res0) / -1e-4,
                           (_hand_res(1.0, math.exp(1e-4), data, sigma) - res0) / 1e-4])
    np.testing.assert_allclose(p.jac(theta, lower, upper), jac, rtol=1e-6, atol=1e-6)
    assert p.ncall == 1  # the cached Jacobian of the same point
    assert seen[-1].cost == pytest.approx(0.5 * float(res0 @ res0), rel=1e-12) and seen[-1].nsim == 3
    theta[1] = -0.2  # moved in place: the cache holds a copy, so jac simulates again
    p.jac(theta, lower, upper)
    assert p.ncall == 2 and sim.calls[-1][1][0] == pytest.approx(math.exp(-0.2))
    rms = p.channel_rms(np.log([1.2, 0.8]))
    y, p1 = _curves(1.2, 0.8, data.t)
    assert rms == {"y": pytest.approx(math.sqrt(np.mean((y - data.y) ** 2)), rel=1e-9),
                   "P1": pytest.approx(math.sqrt(np.mean((p1 - data.channels["P1"]) ** 2)), rel=1e-9)}
    failing = _problem(data)
    failing.simulate = lambda thetas: ({"y": np.zeros((1, data.n)), "P1": np.zeros((1, data.n))},
                                       np.array([True]))
    assert failing.channel_rms(np.zeros(2)) == {}


def test_joint_records_sum_stack_and_cut_to_segments(sim):
    full = [_record(1.0, source="a.csv"), _record(0.6, a=1.1, source="b.csv")]
    seen = []
    parts = [_problem(d) for d in full]
    joint = oe._Joint(parts, full, callback=seen.append)
    assert joint.free is parts[0].free and joint.channels == ["y", "P1"] and joint.stage == "start"
    joint.stage = "global"
    assert joint.stage == "global" and [p.stage for p in parts] == ["global", "global"]
    np.testing.assert_array_equal(joint.values(np.log([2.0, 0.5])), parts[0].values(np.log([2.0, 0.5])))
    for p in parts:
        p._cache = {"theta": 1}
    joint._cache = {"theta": 1}
    joint.set_length(0.6)  # a's first 0.6 s; b is 0.6 s long: the whole record
    assert parts[0].data.n == 61 and parts[0].data.source == "a.csv[0..0.6 s]"
    assert parts[1].data is full[1]
    assert parts[0]._cache == {} and parts[1]._cache == {} and joint._cache == {}
    joint.set_length(2.0)
    assert parts[0].data is full[0] and parts[1].data is full[1]
    thetas = np.log([[1.0, 1.0], [1.2, 0.8]])
    costs = joint.costs(thetas)
    sig = {"y": 1e-4, "P1": 1e3}
    want = [sum(0.5 * float(r @ r) for r in (_hand_res(a, b, full[0], sig), _hand_res(a, b, full[1], sig)))
            for a, b in ((1.0, 1.0), (1.2, 0.8))]
    np.testing.assert_allclose(costs, want, rtol=1e-9)
    assert seen[-1] == oe.FitProgress("global", 4, pytest.approx(min(want), rel=1e-9))
    assert (joint.nsim, joint.ncall) == (4, 2) and joint.sim_time == pytest.approx(sum(p.sim_time for p in parts))
    assert joint.sim_time > parts[0].sim_time > 0.0
    lower, upper = np.full(2, -1.0), np.full(2, 1.0)
    theta = np.log([1.1, 0.9])
    joint.best = math.inf
    out = joint.fun(theta, lower, upper)
    r0, r1 = _hand_res(1.1, 0.9, full[0], sig), _hand_res(1.1, 0.9, full[1], sig)
    np.testing.assert_allclose(out, np.concatenate([r0, r1]), rtol=1e-9, atol=1e-9)
    assert seen[-1].cost == pytest.approx(0.5 * float(out @ out), rel=1e-9)
    jac = joint.jac(theta, lower, upper)
    np.testing.assert_array_equal(jac, np.vstack([parts[0]._cache["jac"], parts[1]._cache["jac"]]))
    assert jac.shape == (2 * (full[0].n + full[1].n), 2) and joint.ncall == 4
    theta[0] = 0.0  # moved in place: simulated again
    joint.jac(theta, lower, upper)
    assert joint.ncall == 6
    rms = joint.channel_rms(np.log([1.2, 0.8]))
    r = [parts[i].channel_rms(np.log([1.2, 0.8])) for i in range(2)]
    for c in ("y", "P1"):
        assert rms[c] == pytest.approx(math.sqrt((r[0][c] ** 2 * 101 + r[1][c] ** 2 * 61) / 162), rel=1e-12)
    parts[1].channel_rms = lambda theta: {}
    assert joint.channel_rms(np.zeros(2)) == {}


def test_check_records_names_the_differing_record():
    a = _record(source="a.csv")
    oe.check_records([a, _record(0.5, source="b.csv", ts=TS * (1 + 0.9e-3))])
    with pytest.raises(ValueError) as err:
        oe.check_records([a, _record(source="c.csv"), _record(0.5, source="b.csv", ts=TS * (1 + 1.1e-3))])
    assert str(err.value) == ("estimation records: b.csv is sampled every 0.010011 s, a.csv every 0.01 s; "
                              "estimation records must share the sample rate")
    with pytest.raises(ValueError) as err:
        oe.check_records([a, _record(source="d.csv", r=True)])
    assert str(err.value) == ("estimation records: d.csv has columns t, u, y, P1, r, a.csv has t, u, y, P1; "
                              "estimation records must log the same columns")
    with pytest.raises(ValueError, match="d.csv has columns t, u, y, a.csv has t, u, y, P1, r;"):
        oe.check_records([_record(source="a.csv", r=True), _record(source="d.csv", pressures=False)])
    oe.check_records([_record(source="a.csv", r=True), _record(source="e.csv", r=True)])
    oe.check_records([_record(source="a.csv", pressures=False)])


def test_initial_sigma_from_the_daq_or_the_noise_floor():
    data = _record()
    daq = Daq(noise_rms=0.003, adc_bits=12, adc_range=5.0)
    q = 10.0 / 4096
    got = oe._initial_sigma(Experiment(PLANT, daq=daq), data, ["y", "P1"])
    assert got["y"] == pytest.approx(math.sqrt(0.003 ** 2 + q * q / 12) / PLANT.params.Kf, rel=1e-12)
    assert got["P1"] == pytest.approx(noise_floor(data.channels["P1"]), rel=1e-12)
    assert set(got) == {"y", "P1"}
    quiet = Experiment(PLANT, daq=Daq())
    assert oe._initial_sigma(quiet, data, ["y"]) == {"y": pytest.approx(noise_floor(data.y), rel=1e-12)}
    t = np.arange(50) * TS
    smooth = dataset_from_arrays({"t": t, "u": t, "y": 0.01 * t, "P1": 2e6 + 1e5 * t})  # no noise at all
    got = oe._initial_sigma(quiet, smooth, ["y", "P1"])
    assert got["y"] == 1e-9 and got["P1"] == pytest.approx(1e-6 * 1e5 * t[-1], rel=1e-9)
    flat = dataset_from_arrays({"t": t, "u": t, "y": 0.01 * t, "P1": np.full(50, 2e6)})
    assert oe._initial_sigma(quiet, flat, ["P1"])["P1"] == 1e-6  # the span floored at 1 Pa


def test_segment_lengths_double_up_to_the_duration():
    assert oe._segment_lengths(1.0, 0.3) == pytest.approx([0.3, 0.6, 1.0])
    assert oe._segment_lengths(1.2, 0.3) == pytest.approx([0.3, 0.6, 1.2])  # 1.2 is the duration itself
    assert oe._segment_lengths(1.2, 0.6) == [0.6, 1.2]
    assert oe._segment_lengths(1.0, 2.0) == [1.0]
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError) as err:
            oe._segment_lengths(1.0, bad)
        assert str(err.value) == f"first_segment: must be > 0 (got {bad!r})"


def test_log_likelihood_score_is_the_sum_of_log_rms():
    assert oe._log_likelihood_score(SimpleNamespace(channel_rms=lambda th: {"y": 2.0, "P1": 0.25}),
                                    np.zeros(1)) == pytest.approx(math.log(0.5))
    assert oe._log_likelihood_score(SimpleNamespace(channel_rms=lambda th: {}), np.zeros(1)) == math.inf
    assert oe._log_likelihood_score(SimpleNamespace(channel_rms=lambda th: {"y": 0.0}),
                                    np.zeros(1)) == pytest.approx(math.log(1e-300))


def _scripted(monkeypatch, results):
    """``least_squares`` returning scripted (x, nfev); records the calls."""
    calls = []

    def fake(fun, x0, **kw):
        calls.append((np.array(x0, dtype=float), kw))
        x, nfev = results[len(calls) - 1]
        return SimpleNamespace(x=np.array(x, dtype=float), nfev=nfev)

    monkeypatch.setattr(oe, "least_squares", fake)
    return calls


def test_local_rounds_while_the_estimate_moves(monkeypatch):
    prob = SimpleNamespace(fun="FUN", jac="JAC")
    lower, upper = np.array([-1.0]), np.array([1.0])
    calls = _scripted(monkeypatch, [([0.5], 3), ([0.5 + 2e-3], 4), ([0.5 + 2e-3 + 5e-4], 2), ([0.9], 1)])
    ls = oe._local(prob, np.array([0.1]), lower, upper, 20, 5)
    assert len(calls) == 3 and ls.x[0] == pytest.approx(0.5025) and ls.nfev == 9
    np.testing.assert_allclose([c[0][0] for c in calls], [0.1, 0.5, 0.502])
    assert [c[1]["max_nfev"] for c in calls] == [20, 17, 13]
    kw = calls[0][1]
    assert kw["jac"] == "JAC" and kw["method"] == "trf" and kw["x_scale"] == 1.0 and kw["args"] == (lower, upper)
    assert kw["xtol"] == 1e-6 and kw["ftol"] == 1e-8
    assert kw["bounds"][0] is lower and kw["bounds"][1] is upper
    # a move of exactly 1e-3 is not a move; one just above is
    calls = _scripted(monkeypatch, [([0.0], 3), ([1e-3], 4), ([0.9], 1)])
    assert oe._local(prob, np.array([0.1]), lower, upper, 20, 5).nfev == 7 and len(calls) == 2
    calls = _scripted(monkeypatch, [([0.0], 3), ([-1.0001e-3], 4), ([-1.0001e-3], 1)])
    assert oe._local(prob, np.array([0.1]), lower, upper, 20, 5).nfev == 8 and len(calls) == 3
    # the budget: stops once spent, and never asks for fewer than one evaluation
    calls = _scripted(monkeypatch, [([0.5], 3), ([0.6], 3), ([0.9], 1)])
    assert oe._local(prob, np.array([0.1]), lower, upper, 6, 5).nfev == 6 and len(calls) == 2
    calls = _scripted(monkeypatch, [([0.5], 1), ([0.9], 1)])
    oe._local(prob, np.array([0.1]), lower, upper, 0, 5)
    assert [c[1]["max_nfev"] for c in calls] == [1]
    calls = _scripted(monkeypatch, [([0.1 * k], 1) for k in range(1, 9)])  # always moving: max_rounds
    assert oe._local(prob, np.array([0.0]), lower, upper, 100, 3).nfev == 3 and len(calls) == 3


class _Duck:
    """A problem for ``_best_start``: recorded costs (stage, points), scripted scores."""

    def __init__(self, cost):
        self.cost, self.calls, self.stage, self.best = cost, [], "start", 0.0

    def costs(self, thetas):
        self.calls.append((self.stage, np.array(thetas)))
        return self.cost(np.array(thetas))


def _advance_like_gwo(gen, n_agents, dim, n_iter):
    gen.random((n_agents, dim))
    for _ in range(n_iter):
        gen.random((3, n_agents, dim))
        gen.random((3, n_agents, dim))


def test_best_start_wolves_sobol_points_and_the_likeliest_start(monkeypatch):
    lower, upper = np.array([-1.0, -0.5]), np.array([1.0, 0.5])
    centre = np.array([0.3, -0.2])
    duck = _Duck(lambda th: np.sum((th - centre) ** 2, axis=1))
    locals_ = []

    def local(problem, x0, lo, up, nfev, rounds):
        locals_.append((np.array(x0), nfev, rounds, problem.best, problem.stage))
        return SimpleNamespace(x=np.array(x0) + 0.01, nfev=len(locals_))

    scores = {}
    monkeypatch.setattr(oe, "_local", local)
    monkeypatch.setattr(oe, "_log_likelihood_score", lambda problem, x: scores.setdefault(len(scores), [5.0, 1.0, 3.0, 1.0, 2.0][len(scores)]))
    ls, g, nfev = oe._best_start(duck, lower, upper, global_start="gwo", n_agents=6, n_iter=4, n_starts=3,
                                 start_nfev=7, rng=11)
    # the wolves: the start values first, then uniform draws of the seed's generator
    gen = np.random.default_rng(11)
    init = lower + (upper - lower) * gen.random((6, 2))
    np.testing.assert_array_equal(duck.calls[0][1][0], [0.0, 0.0])
    np.testing.assert_allclose(duck.calls[0][1][1:], init[1:], rtol=1e-14)
    assert [s for s, _ in duck.calls] == ["global"] * 5 and len(duck.calls) == 5
    # the Sobol points: the same generator, after the Grey Wolf's draws
    gen = np.random.default_rng(11)
    _advance_like_gwo(gen, 6, 2, 4)
    points = lower + (upper - lower) * qmc.Sobol(2, seed=gen).random(64)
    np.testing.assert_allclose(duck.calls[4][1], points, rtol=1e-14)
    best3 = points[np.argsort(np.sum((points - centre) ** 2, axis=1))[:3]]
    starts = [x for x, *_ in locals_]
    np.testing.assert_allclose(starts[0], np.clip(g.x, lower, upper))
    np.testing.assert_array_equal(starts[1], [0.0, 0.0])
    np.testing.assert_allclose(np.array(starts[2:]), best3, rtol=1e-14)
    assert all(n == 7 and r == 2 and b == math.inf and s == "local" for _, n, r, b, s in locals_)
    assert nfev == 1 + 2 + 3 + 4 + 5
    np.testing.assert_allclose(ls.x, starts[1] + 0.01)  # score 1.0 first (the tie at 1.0 goes to the earlier)
    assert g.x.shape == (2,) and g.fun == pytest.approx(float(np.sum((g.x - centre) ** 2)))


def test_best_start_without_wolves_or_sobol_and_with_a_generator(monkeypatch):
    lower, upper = np.array([-1.0]), np.array([1.0])
    duck = _Duck(lambda th: (th[:, 0] - 0.4) ** 2)
    locals_ = []

    def local(problem, x0, lo, up, nfev, rounds):
        locals_.append(np.array(x0))
        return SimpleNamespace(x=np.array(x0), nfev=2)

    monkeypatch.setattr(oe, "_local", local)
    monkeypatch.setattr(oe, "_log_likelihood_score", lambda problem, x: float(abs(x[0] - 0.4)))
    gen = np.random.default_rng(5)
    ls, g, nfev = oe._best_start(duck, lower, upper, global_start="none", n_agents=6, n_iter=4, n_starts=2,
                                 start_nfev=3, rng=gen)
    assert g is None and len(duck.calls) == 1 and duck.calls[0][0] == "start"
    want = lower + (upper - lower) * qmc.Sobol(1, seed=np.random.default_rng(5)).random(64)
    np.testing.assert_allclose(duck.calls[0][1], want, rtol=1e-14)  # the Generator given is the one used
    best2 = want[np.argsort((want[:, 0] - 0.4) ** 2)[:2]]
    np.testing.assert_allclose(np.array(locals_), np.vstack([[0.0], best2]), rtol=1e-14)
    assert nfev == 6 and ls.x[0] == pytest.approx(best2[0, 0])
    locals_.clear()
    oe._best_start(duck, lower, upper, global_start="none", n_agents=6, n_iter=4, n_starts=1, start_nfev=3,
                   rng=5)
    np.testing.assert_allclose(np.array(locals_), np.vstack([[0.0], best2[:1]]), rtol=1e-14)  # one Sobol start
    locals_.clear()
    duck.calls.clear()
    oe._best_start(duck, lower, upper, global_start="gwo", n_agents=4, n_iter=2, n_starts=0, start_nfev=3, rng=0)
    assert len(duck.calls) == 2 and len(locals_) == 1 and locals_[0][0] == 0.0  # the start values won
    locals_.clear()
    duck.cost = lambda th: (th[:, 0] + 0.5) ** 2
    oe._best_start(duck, lower, upper, global_start="gwo", n_agents=4, n_iter=2, n_starts=0, start_nfev=3, rng=0)
    assert len(locals_) == 2 and locals_[1][0] == 0.0 and locals_[0][0] < -0.1  # the best wolf, then 0
    # every wolf non-finite: the Grey Wolf finds nothing and the start values are the only start
    locals_.clear()
    duck.cost = lambda th: np.full(len(th), np.inf)
    ls, g, _ = oe._best_start(duck, lower, upper, global_start="gwo", n_agents=4, n_iter=2, n_starts=0,
                              start_nfev=3, rng=0)
    assert not np.isfinite(g.fun) and len(locals_) == 1 and locals_[0][0] == 0.0


def test_fit_checks_channels_bounds_segments_and_hands_over(sim, monkeypatch):
    got = {}

    def finish(joint, ls, lower, upper, **kw):
        got.update(joint=joint, ls=ls, lower=lower, upper=upper, **kw)
        return "RESULT"

    monkeypatch.setattr(me, "finish", finish)
    recs = [_record(1.0, source="a.csv"), _record(0.8, source="b.csv")]
    experiment = Experiment(PLANT, daq=Daq(noise_rms=0.005))
    val = _record(0.5, a=1.2, b=0.8, source="v.csv")
    lengths = []
    real_set = oe._Joint.set_length
    monkeypatch.setattr(oe._Joint, "set_length", lambda self, length: (lengths.append(length),
                                                                         real_set(self, length))[1])
    out = oe.fit(recs, experiment, ["Ksv", "Ap"], bounds={"Ksv": (0.5 * KSV0, 2 * KSV0), "Ap": (0.5 * AP0, 2 * AP0)},
                 n_agents=6, n_iter=3, max_nfev=30, first_segment=0.3, n_starts=2, start_nfev=5, rng=0,
                 validation=val, mc_runs=3)
    assert out == "RESULT"
    assert lengths == pytest.approx([0.3, 0.3, 0.6, 1.0])
    joint, ls = got["joint"], got["ls"]
    assert [p.data for p in joint.parts] == recs  # the whole records at the end
    assert joint.channels == ["y", "P1"]
    for p, d in zip(joint.parts, recs):
        assert p.sigma == {"y": pytest.approx(0.005 / PLANT.params.Kf), "P1": pytest.approx(noise_floor(d.channels["P1"]))}
    np.testing.assert_allclose(got["lower"], [math.log(0.5)] * 2, rtol=1e-12)
    np.testing.assert_allclose(got["upper"], [math.log(2.0)] * 2, rtol=1e-12)
    # the curves' parameters found, ls.fun and cost at the estimate
    np.testing.assert_allclose(np.exp(ls.x), [1.2, 0.8], rtol=1e-3)
    res = np.concatenate([_hand_res(*np.exp(ls.x), d, p.sigma) for d, p in zip(recs, joint.parts)])
    np.testing.assert_allclose(ls.fun, res, rtol=1e-9, atol=1e-9)
    assert ls.cost == pytest.approx(0.5 * float(res @ res), rel=1e-9)
    assert ls.nfev >= 3 and got["gwo_result"].x.shape == (2,) and got["mc_runs"] == 3
    assert 0.0 < got["t_start"] <= __import__("time").perf_counter()
    vp = got["validation"]
    assert vp.data is val and vp.channels == ["y", "P1"] and vp.free == joint.free
    assert vp.sigma == {"y": pytest.approx(0.005 / PLANT.params.Kf), "P1": pytest.approx(noise_floor(val.channels["P1"]))}
    # without the pressures; a validation record without P1; no Grey Wolf
    oe.fit(recs[0], experiment, ["Ksv"], use_pressures=False, global_start="none", n_starts=0, max_nfev=5,
           first_segment=5.0, validation=_record(0.5, pressures=False))
    assert got["joint"].channels == ["y"] and got["validation"].channels == ["y"] and got["gwo_result"] is None
    oe.fit(recs[0], experiment, ["Ksv"], global_start="none", n_starts=0, max_nfev=5, first_segment=5.0,
           validation=_record(0.5, pressures=False))
    assert got["joint"].channels == ["y", "P1"] and got["validation"].channels == ["y"]
    assert got["validation"].sigma == {"y": pytest.approx(0.005 / PLANT.params.Kf)}
    assert got["mc_runs"] == 24 and got["validation"] is not None


def test_fit_signed_bounds_and_refusals(sim, monkeypatch):
    got = {}
    monkeypatch.setattr(me, "finish", lambda joint, ls, lower, upper, **kw: got.update(lower=lower, upper=upper))
    bench = BenchPlant()
    oe.fit(_record(), Experiment(bench), ["Ksv", "spool_lap"], bounds={"spool_lap": (-0.05, 0.1)},
           global_start="none", n_starts=0, max_nfev=2, first_segment=5.0)
    lap = bench.bench.spool_lap
    np.testing.assert_allclose(got["lower"], [math.log(1 / 3), math.log(0.95 / (1 + lap))], rtol=1e-12)
    np.testing.assert_allclose(got["upper"], [math.log(3.0), math.log(1.1 / (1 + lap))], rtol=1e-12)
    with pytest.raises(ValueError) as err:
        oe.fit([], Experiment(PLANT), ["Ksv"])
    assert str(err.value) == "data: give at least one estimation record"
    with pytest.raises(ValueError) as err:
        oe.fit(_record(), Experiment(PLANT), ["Ksv"], global_start="de")
    assert str(err.value) == "global_start: must be 'gwo' or 'none' (got 'de')"
    with pytest.raises(ValueError, match="must share the sample rate"):
        oe.fit([_record(), _record(ts=0.02)], Experiment(PLANT), ["Ksv"])
    t = np.arange(3) * TS
    short = dataset_from_arrays({"t": t, "u": t, "y": 0.001 * t}, source="short.csv")
    with pytest.raises(DataError, match="3 samples, fewer than needed for 3 free parameter"):
        oe.fit([_record(pressures=False), short], Experiment(PLANT), ["Ksv", "Ap", "Kf"])
    oe.fit(short, Experiment(PLANT), ["Ksv", "Ap"], global_start="none", n_starts=0, max_nfev=2, first_segment=5.0)
    assert sim.calls  # three samples are enough for two parameters


def test_the_duration_tolerance_is_one_part_in_1e9(sim):
    assert oe._segment_lengths(1.0, 1.0 - 1.5e-9) == [1.0 - 1.5e-9, 1.0]
    assert oe._segment_lengths(1.0, 1.0 - 0.5e-9) == [1.0]
    assert oe._segment_lengths(1.0, 1.0 * (1 - 1e-9)) == [1.0]  # exactly at the tolerance: the duration
    full = [_record(1.0, source="a.csv")]
    joint = oe._Joint([_problem(full[0])], full)
    np.testing.assert_allclose(joint.values(np.log([2.0, 0.5])), [2.0 * KSV0, 0.5 * AP0], rtol=1e-14)  # one record
    joint.set_length(1.0 - 0.5e-9)
    assert joint.parts[0].data is full[0]
    joint.set_length(full[0].duration * (1 - 1e-9))  # exactly at the tolerance: the whole record
    assert joint.parts[0].data is full[0]
    joint.set_length(1.0 - 1.5e-9)
    assert joint.parts[0].data is not full[0] and joint.parts[0].data.n == 100  # the last sample cut off


def test_fit_defaults_reach_the_stages(sim, monkeypatch):
    got = {}
    monkeypatch.setattr(me, "finish", lambda joint, ls, lower, upper, **kw: got.update(kw, joint=joint, ls=ls))
    starts, locals_ = [], []

    def best_start(problem, lower, upper, **kw):
        starts.append(kw)
        return SimpleNamespace(x=np.zeros(2), nfev=1), None, 1

    def local(problem, theta, lower, upper, max_nfev, max_rounds):
        locals_.append((max_nfev, max_rounds, problem.parts[0].data.duration))
        return SimpleNamespace(x=np.zeros(2), nfev=2)

    monkeypatch.setattr(oe, "_best_start", best_start)
    monkeypatch.setattr(oe, "_local", local)
    rec = _record(4.0)
    oe.fit(rec, Experiment(PLANT), ["Ksv", "Ap"])
    assert starts == [{"global_start": "gwo", "n_agents": 20, "n_iter": 15, "n_starts": 8, "start_nfev": 15,
                       "rng": 0}]
    assert [(n, r) for n, r, _ in locals_] == [(60, 4)] * 3
    np.testing.assert_allclose([d for *_, d in locals_], [1.5, 3.0, 4.0])
    assert got["mc_runs"] == 24 and got["validation"] is None and got["joint"].channels == ["y", "P1"]
    assert got["ls"].nfev == 1 + 3 * 2  # the start's evaluations and every segment's


def test_problem_counters_start_at_zero(sim):
    import time

    p = _problem(_record())
    assert (p.stage, p.nsim, p.ncall, p.sim_time, p.best, p.callback, p._cache) == ("start", 0, 0, 0.0, math.inf,
                                                                                   None, {})
    before = time.perf_counter()
    p.simulate(np.zeros((2, 2)))
    assert 0.0 < p.sim_time <= time.perf_counter() - before


def test_problem_sim_time_adds_up(sim, monkeypatch):
    ticks = iter([10.0, 11.0, 20.0, 22.5])
    monkeypatch.setattr(oe, "time", SimpleNamespace(perf_counter=lambda: next(ticks)))
    p = _problem(_record())
    p.simulate(np.zeros((1, 2)))
    p.simulate(np.zeros((3, 2)))
    assert p.sim_time == 3.5 and (p.nsim, p.ncall) == (4, 2)
