"""The model-error part of the intervals, pinned by hand (issue 25, mutation testing).

``identify/model_error.py``'s ``finish`` on a small duck-typed joint fit (two records of
``y = Kf (1 - exp(-b t))``, ``b`` moved through a signed parameter with an offset, and a
validation record): every number of the result is recomputed here from the module
docstring's definitions with statsmodels' Newey-West meat (``S_hac_simple``, the bandwidth
rule from its ``acf``), the blocks cut by hand, the Gauss-Newton step from the normal
equations and the z value from ``scipy.stats.norm``. No fit of a plant: a few ms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.stats import norm
from statsmodels.stats.sandwich_covariance import S_hac_simple
from statsmodels.tsa.stattools import acf

import ehservo.identify.model_error as me
from ehservo.identify.parameters import FreeParameter
from ehservo.model.bench import BenchPlant

Z = norm.ppf(0.975)
FREE = [FreeParameter("Kf", "plant", 40.0, 10.0, 100.0, "V/m"),
        FreeParameter("spool_lap", "bench", 0.02, -0.05, 0.1, "1", 1.0)]
OFF = np.array([0.0, 1.0])


def _values(theta):
    return (np.array([p.start for p in FREE]) + OFF) * np.exp(theta) - OFF


class _Data:
    def __init__(self, n, ts):
        self.n, self.ts, self.source = n, ts, f"rec{n}.csv"


class _Experiment:
    plant = BenchPlant()


class _Part:
    """One record's residual problem, the attributes ``finish`` and ``summarise`` read."""

    def __init__(self, n, seed, ts=0.01, scale=0.3):
        rng = np.random.default_rng(seed)
        self.t = np.arange(n) * ts
        noise = np.convolve(rng.standard_normal(n + 20), np.ones(8) / 8, mode="same")[10:10 + n] * scale
        self.y = 50.0 * (1.0 - np.exp(-1.5 * self.t)) + noise + 0.4 * np.sin(3.0 * self.t)  # + a model error
        self.free, self.channels, self.sigma = FREE, ["y"], {"y": 0.1}
        self.data, self.experiment = _Data(n, ts), _Experiment()
        self.nsim, self.ncall, self.sim_time = 5, 2, 0.5
        self._cache = {}

    def model(self, theta):
        kf, lap = _values(theta)
        return kf * (1.0 - np.exp(-(lap + 1.0) * 1.2 * self.t))

    def values(self, theta):
        return _values(theta)

    def fun(self, theta, lower=None, upper=None):
        self._cache["jac"] = self.jac(theta)
        return (self.model(theta) - self.y) / 0.1

    def jac(self, theta, lower=None, upper=None):
        kf, lap = _values(theta)
        b = (lap + 1.0) * 1.2  # (lap + 1) = 1.02 exp(theta_1): d b / d theta_1 = b
        return np.column_stack([kf * (1.0 - np.exp(-b * self.t)), kf * self.t * b * np.exp(-b * self.t)]) / 0.1

    def simulate(self, thetas):
        return {"y": np.array([self.model(th) for th in thetas])}, np.zeros(len(thetas), bool)

    def measured(self, c):
        return self.y


class _Joint:
    def __init__(self, parts):
        self.parts, self.free = parts, FREE
        self.nsim, self.ncall, self.sim_time = 17, 4, 1.25

    def values(self, theta):
        return _values(theta)


def _lag(x):
    n = len(x)
    r = acf(x, nlags=n - 1, fft=False)
    below = np.flatnonzero(r < 0.1)
    return min(max(2 * (int(below[0]) if below.size else n), 4), n // 4)


#: the blocks of 1 s (100 samples) of the two records, cut by hand: 2.5 s is 100, 100, 50 (a tail of
#: 50 >= 100 // 2 stays); 2.3 s is 100, 130 (a tail of 30 joins the last block)
BLOCKS = {250: [(0, 100), (100, 200), (200, 250)], 230: [(0, 100), (100, 230)]}


def _setup(validation=True):
    parts = [_Part(250, 1), _Part(230, 2)]  # 2.5 s: blocks 100, 100, 50; 2.3 s: 100, 130 (a 30-sample tail joins)
    parts[1].nsim, parts[1].ncall, parts[1].sim_time = 50, 20, 5.0  # not the first record's counters
    parts[1].data.ts = 0.01 * 1.0009  # within identify's 0.1 % tolerance: the first record's period counts
    joint = _Joint(parts)
    ls = least_squares(lambda th: np.concatenate([p.fun(th) for p in parts]), np.zeros(2), method="lm")
    val = _Part(200, 3) if validation else None
    if val is not None:
        val.y = val.y + 0.5 * val.t  # another excitation, another pseudo-true value
    return joint, ls, val


def _by_hand(joint, ls, val):
    theta = ls.x
    jacs = [p.jac(theta) for p in joint.parts]
    ress = [(p.model(theta) - p.y) / 0.1 for p in joint.parts]
    a_mat = sum(j.T @ j for j in jacs)
    inv = np.linalg.inv(a_mat)
    meat, lags = np.zeros((2, 2)), []
    for j, r in zip(jacs, ress):
        lag = _lag(r)
        lags.append(lag)
        a_i = j.T @ j
        inv_i = np.linalg.inv(a_i)
        cov_i = inv_i @ S_hac_simple(j * r[:, None], nlags=lag) @ inv_i
        meat += a_i @ cov_i @ a_i
    cov_hac = inv @ meat @ inv
    scores = [j[a:b].T @ r[a:b] for j, r in zip(jacs, ress) for a, b in BLOCKS[len(r)]]
    assert len(scores) == 5
    g = np.array(scores)
    cov_block = inv @ (g.T @ g) @ inv * 5 / 4
    se_hac, se_block = np.sqrt(np.diag(cov_hac)), np.sqrt(np.diag(cov_block))
    step = np.zeros(2)
    if val is not None:
        jv, rv = val.jac(theta), (val.model(theta) - val.y) / 0.1
        step = np.linalg.solve(jv.T @ jv, -jv.T @ rv)
    se = np.sqrt(np.maximum(se_hac, se_block) ** 2 + step**2 / 2.0)
    m = sum(r.size for r in ress)
    s2 = sum(r @ r for r in ress) / (m - 2)
    return dict(theta=theta, jacs=jacs, cov_hac=cov_hac, se_hac=se_hac, se_block=se_block, se=se, step=step,
                lag=max(lags), white=np.sqrt(np.diag(s2 * inv)))


def test_finish_is_the_block_hac_and_validation_formulas():
    joint, ls, val = _setup()
    before = joint.parts[0].nsim, joint.parts[0].ncall, joint.parts[0].sim_time
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, validation=val,
                    mc_runs=0)
    h = _by_hand(joint, ls, val)
    names = ["Kf", "spool_lap"]
    q = _values(h["theta"]) + OFF
    assert np.any(h["se_block"] > h["se_hac"])  # the block term counts
    assert np.all(np.abs(h["step"]) > 0)
    for i, n in enumerate(names):
        assert got.std_error[n] == pytest.approx(q[i] * h["se"][i], rel=1e-9)
        assert got.ci_low[n] == pytest.approx(q[i] * math.exp(-Z * h["se"][i]) - OFF[i], rel=1e-9)
        assert got.ci_high[n] == pytest.approx(q[i] * math.exp(Z * h["se"][i]) - OFF[i], rel=1e-9)
        assert got.std_error_conditional[n] == pytest.approx(q[i] * h["se_hac"][i], rel=1e-9)
        assert got.std_error_hac[n] == pytest.approx(q[i] * h["se_hac"][i], rel=1e-9)
        assert got.ci_conditional[n] == pytest.approx((q[i] * math.exp(-Z * h["se_hac"][i]) - OFF[i],
                                                       q[i] * math.exp(Z * h["se_hac"][i]) - OFF[i]), rel=1e-9)
        assert got.std_error_model[n] == pytest.approx(q[i] * math.sqrt(h["se"][i] ** 2 - h["se_hac"][i] ** 2),
                                                       rel=1e-9)
        assert got.std_error_white[n] == pytest.approx(q[i] * h["white"][i], rel=1e-9)
        assert got.validation_step[n] == pytest.approx(h["step"][i], rel=1e-9)
    sd = np.sqrt(np.diag(h["cov_hac"]))
    np.testing.assert_allclose(got.correlation, h["cov_hac"] / np.outer(sd, sd), rtol=1e-9)
    corr = h["cov_hac"][0, 1] / (sd[0] * sd[1])
    assert got.flagged_pairs == ([("Kf", "spool_lap", pytest.approx(corr, rel=1e-9))] if abs(corr) > 0.95 else [])
    jac_all = np.vstack(h["jacs"])
    assert got.condition == pytest.approx(np.linalg.cond(jac_all / np.linalg.norm(jac_all, axis=0)), rel=1e-9)
    assert got.hac_lag == h["lag"] and got.block_seconds == pytest.approx(1.0, rel=1e-12)
    assert got.covariance == "sqrt(max(newey-west, block)^2 + validation^2)"
    assert (got.cost, got.nsim, got.nbatch, got.nfev_local, got.sim_time) == (float(ls.cost), 17, 4, ls.nfev, 1.25)
    assert got.records == [p.data for p in joint.parts]
    assert got.estimate == pytest.approx(dict(zip(names, _values(h["theta"]))), rel=1e-12)
    # the validation run's work is added to the first record's counters
    assert (joint.parts[0].nsim, joint.parts[0].ncall, joint.parts[0].sim_time) == (
        before[0] + 5, before[1] + 2, before[2] + 0.5)


def test_without_validation_or_with_a_failed_one_there_is_no_validation_term():
    joint, ls, _ = _setup(validation=False)
    h = _by_hand(joint, ls, None)
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=0)
    se = np.maximum(h["se_hac"], h["se_block"])
    q = _values(h["theta"]) + OFF
    assert [got.std_error[n] for n in ("Kf", "spool_lap")] == pytest.approx(q * se, rel=1e-9)
    assert got.validation_step == {}
    # a validation run that failed (its residual at the penalty, 1e3 - 1 or more) adds nothing
    bad = _Part(200, 3)
    bad.fun = lambda theta, lower=None, upper=None: (bad._cache.__setitem__("jac", bad.jac(theta)),
                                                     np.full(200, 999.0))[1]
    got_bad = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0,
                        validation=bad, mc_runs=0)
    assert got_bad.validation_step == {} and got_bad.std_error == pytest.approx(got.std_error, rel=1e-12)
    bad.fun = lambda theta, lower=None, upper=None: (bad._cache.__setitem__("jac", bad.jac(theta)),
                                                     np.full(200, 998.9))[1]
    just = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0,
                     validation=bad, mc_runs=0)
    assert set(just.validation_step) == {"Kf", "spool_lap"}


def test_monte_carlo_noise_takes_over_where_larger(monkeypatch):
    joint, ls, _ = _setup(validation=False)
    h = _by_hand(joint, ls, None)
    # each record's Monte Carlo covariance of the residuals: 9 times its HAC in Kf's direction only
    calls = []

    def fake_noise(part, theta, jac, res, n_runs):
        calls.append(n_runs)
        a_i = jac.T @ jac
        inv_i = np.linalg.inv(a_i)
        lag = _lag(res)
        cov = inv_i @ S_hac_simple(jac * res[:, None], nlags=lag) @ inv_i
        return cov * np.array([[9.0, 3.0], [3.0, 1.0]])

    monkeypatch.setattr(me, "noise_covariance", fake_noise)
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=7)
    assert calls == [7, 7]
    inv = np.linalg.inv(sum(j.T @ j for j in h["jacs"]))
    meat = sum((j.T @ j) @ (np.linalg.inv(j.T @ j) @ S_hac_simple(j * r[:, None], nlags=_lag(r))
                            @ np.linalg.inv(j.T @ j) * np.array([[9.0, 3.0], [3.0, 1.0]])) @ (j.T @ j)
               for j, r in zip(h["jacs"], [(p.model(h["theta"]) - p.y) / 0.1 for p in joint.parts]))
    cov_mc = inv @ meat @ inv
    se_noise = np.maximum(h["se_hac"], np.sqrt(np.diag(cov_mc)))
    q = _values(h["theta"]) + OFF
    assert [got.std_error_conditional[n] for n in ("Kf", "spool_lap")] == pytest.approx(q * se_noise, rel=1e-9)
    se = np.maximum(se_noise, h["se_block"])
    assert [got.std_error[n] for n in ("Kf", "spool_lap")] == pytest.approx(q * se, rel=1e-9)
    sd = np.sqrt(np.diag(cov_mc))
    np.testing.assert_allclose(got.correlation, cov_mc / np.outer(sd, sd), rtol=1e-9)
    assert got.covariance == "sqrt(max(noise, block)^2 + validation^2); noise = max(newey-west, monte-carlo)"
    # one record without a Monte Carlo covariance: none is used
    answers = iter([np.eye(2), None])
    monkeypatch.setattr(me, "noise_covariance", lambda *a, **k: next(answers))
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=7)
    assert got.covariance == "sqrt(max(newey-west, block)^2 + validation^2)"
    assert [got.std_error_conditional[n] for n in ("Kf", "spool_lap")] == pytest.approx(q * h["se_hac"], rel=1e-9)


def test_block_covariance_edges():
    with pytest.raises(ValueError) as info:
        me.block_covariance([np.ones((4, 1))], [np.ones(4)], [4], 0)
    assert str(info.value) == "block: must be >= 1 sample (got 0)"
    assert me.BLOCK_SECONDS == 1.0
    # one block: no B / (B - 1) correction (B = 1); J = [1, 1, 1, 1], e = [1, 2, 3, 4]: A = 4, g = 10
    cov = me.block_covariance([np.ones((4, 1))], [np.array([1.0, 2.0, 3.0, 4.0])], [4], 8)
    assert cov.tolist() == [[10.0 * 10.0 / 16.0]]
    # blocks of 1 sample: g = 1, 2, 3, 4; B/(B-1) = 4/3: 4/3 30 / 16
    cov = me.block_covariance([np.ones((4, 1))], [np.array([1.0, 2.0, 3.0, 4.0])], [4], 1)
    assert cov.tolist() == [[pytest.approx(4.0 / 3.0 * 30.0 / 16.0, rel=1e-15)]]
    # blocks of 2: g = 3, 7; B/(B-1) = 2: 2 (9 + 49) / 16
    cov = me.block_covariance([np.ones((4, 1))], [np.array([1.0, 2.0, 3.0, 4.0])], [4], 2)
    assert cov.tolist() == [[2.0 * 58.0 / 16.0]]
    # blocks of 3 over 4 samples: a tail of 1 >= 3 // 2 stays: g = 6, 4
    cov = me.block_covariance([np.ones((4, 1))], [np.array([1.0, 2.0, 3.0, 4.0])], [4], 3)
    assert cov.tolist() == [[2.0 * 52.0 / 16.0]]
    # blocks of 4 over 5 samples: a tail of 1 < 2 joins: one block
    cov = me.block_covariance([np.ones((5, 1))], [np.array([1.0, 2.0, 3.0, 4.0, 5.0])], [5], 4)
    assert cov.tolist() == [[15.0 * 15.0 / 25.0]]


def test_records_shorter_than_four_samples_have_a_bandwidth_of_zero():
    """The HAC lag is min(max(2 lag, 4), n // 4): 0 for records of 3 samples, and so the fit's."""
    from scipy.optimize import OptimizeResult

    parts = [_Part(3, 1), _Part(3, 2)]
    joint = _Joint(parts)
    res = np.concatenate([p.fun(np.zeros(2)) for p in parts])  # at the start: no fit of 6 samples
    ls = OptimizeResult(x=np.zeros(2), fun=res, cost=0.5 * float(res @ res), nfev=1, success=True, message="start")
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=0)
    assert got.hac_lag == 0


def test_a_correlation_exactly_at_the_flag_is_not_flagged(monkeypatch):
    """"|corr| > CORR_FLAG": with the flag set to the pair's correlation itself the pair is not flagged."""
    import ehservo.identify.uncertainty as unc

    joint, ls, _ = _setup(validation=False)
    monkeypatch.setattr(unc, "CORR_FLAG", 0.0)
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=0)
    corr = got.correlation[0, 1]
    assert got.flagged_pairs == [("Kf", "spool_lap", corr)] and corr != 0.0
    monkeypatch.setattr(unc, "CORR_FLAG", abs(corr))
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=0)
    assert got.flagged_pairs == []


def _tiny(n_parts=1, n=3, ts=0.01):
    from scipy.optimize import OptimizeResult

    parts = [_Part(n, k + 1, ts=ts) for k in range(n_parts)]
    res = np.concatenate([p.fun(np.zeros(2)) for p in parts])
    ls = OptimizeResult(x=np.zeros(2), fun=res, cost=0.5 * float(res @ res), nfev=1, success=True, message="start")
    return _Joint(parts), ls, res


def test_one_spare_residual_divides_by_one():
    """s2 = e^T e / max(m - k, 1): 3 residuals and 2 parameters leave 1."""
    joint, ls, res = _tiny()
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=0)
    jac = joint.parts[0].jac(np.zeros(2))
    white = np.sqrt(np.diag(float(res @ res) / 1.0 * np.linalg.inv(jac.T @ jac)))
    q = _values(np.zeros(2)) + OFF
    assert [got.std_error_white[n] for n in ("Kf", "spool_lap")] == pytest.approx(q * white, rel=1e-9)


def test_monte_carlo_runs_default_and_one_run(monkeypatch):
    calls = []

    def fake(part, theta, jac, res, n_runs):
        calls.append(n_runs)
        return np.eye(2) * 1e-6

    monkeypatch.setattr(me, "noise_covariance", fake)
    joint, ls, _ = _setup(validation=False)
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0)
    assert calls == [24, 24] and "monte-carlo" in got.covariance
    calls.clear()
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=0.0, mc_runs=1)
    assert calls == [1, 1] and "monte-carlo" in got.covariance


def test_blocks_of_slow_records_and_the_wall_time():
    import time

    joint, ls, _ = _tiny(n_parts=2, n=12, ts=1.0)  # 1 s per sample: blocks of 1 sample
    start = time.perf_counter()
    got = me.finish(joint, ls, np.full(2, -5.0), np.full(2, 5.0), gwo_result=None, t_start=start, mc_runs=0)
    assert got.block_seconds == 1.0
    assert 0.0 <= got.wall_time < 60.0
