"""Adequacy tests (Ljung 16.6), model-error intervals and the structure ladder, against
independent computations: statsmodels' acf/ccf, direct numpy sums, scipy.stats.chi2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.stats import chi2
from statsmodels.tsa.stattools import acf, ccf

from ehservo.identify.adequacy import Z99, covariances, independence_test, whiteness_test
from ehservo.identify.model_error import block_covariance, validation_step
from ehservo.identify.structures import (AUTO, ELEMENTS, Candidate, information_criteria, parse_structures,
                                         rank)


def _direct_cov(a, b, tau):
    a = a - a.mean()
    b = b - b.mean()
    n = a.size
    if tau >= 0:
        return float(np.sum(a[tau:] * b[:n - tau]) / n)
    return float(np.sum(a[:n + tau] * b[-tau:]) / n)


@given(st.integers(min_value=30, max_value=300), st.integers(min_value=0, max_value=2**31 - 1))
@settings(max_examples=25, deadline=None)
def test_covariances_match_the_direct_sum(n, seed):
    gen = np.random.default_rng(seed)
    a, b = gen.standard_normal(n), gen.standard_normal(n)
    lag = min(7, n - 1)
    r = covariances(a, b, lag)
    for tau in range(-lag, lag + 1):
        assert r[lag + tau] == pytest.approx(_direct_cov(a, b, tau), abs=1e-12)


def test_whiteness_statistic_is_ljungs_with_statsmodels_acf():
    gen = np.random.default_rng(3)
    e = signal.lfilter([1.0], [1.0, -0.3], gen.standard_normal(2000))
    test = whiteness_test(e, lags=25)
    rho = acf(e, nlags=25, fft=False)[1:]  # statsmodels: sum/N with the mean removed, as Ljung
    assert np.allclose(test.values, rho, atol=1e-12)
    assert test.statistic == pytest.approx(2000 * np.sum(rho**2), rel=1e-10)
    assert test.threshold == pytest.approx(chi2.ppf(0.99, 25))
    assert test.band[0] == pytest.approx(2.5758293 / math.sqrt(2000), rel=1e-6)
    assert not test.passed  # AR(1) with 0.3: clearly coloured


def test_whiteness_rejects_white_noise_about_one_percent_of_the_time():
    gen = np.random.default_rng(11)
    rejected = sum(not whiteness_test(gen.standard_normal(1000)).passed for _ in range(400))
    # Binomial(400, 0.01): mean 4; P(X > 12) < 1e-4. The statistic is asymptotically chi2(25)
    assert rejected <= 12


def test_independence_cross_covariance_matches_statsmodels_ccf():
    gen = np.random.default_rng(5)
    u = signal.lfilter([1.0], [1.0, -0.9], gen.standard_normal(3000))
    e = gen.standard_normal(3000)
    test = independence_test(e, u, [0, 3, 6, 9])
    # ccf(x, y)[k] = corr(x(t + k), y(t)): with x = e, y = u, lag k is R_eu(k) / (sd_e sd_u)
    ref = ccf(e, u, adjusted=False)[[0, 3, 6, 9]] * np.std(e) * np.std(u)
    assert np.allclose(test.values, ref, rtol=1e-9, atol=1e-12)


def test_independence_band_is_the_coloured_variance_of_ljung():
    """P_jj = sum_k R_e(k) R_u(k): for AR(1) e (a) and u (b) it is sum_k a^|k| b^|k| s_e^2 s_u^2."""
    a, b = 0.6, 0.8
    n = 200_000
    gen = np.random.default_rng(7)
    e = signal.lfilter([1.0], [1.0, -a], gen.standard_normal(n))
    u = signal.lfilter([1.0], [1.0, -b], gen.standard_normal(n))
    test = independence_test(e, u, [0], window=200)
    var_e, var_u = 1 / (1 - a * a), 1 / (1 - b * b)
    p_exact = var_e * var_u * (1 + a * b) / (1 - a * b)  # sum_k (ab)^|k|
    # the Bartlett weights shrink the sum by about sum |k|/(K+1) (ab)^|k|: under 2 % at K = 200
    assert test.band[0] == pytest.approx(Z99 * math.sqrt(p_exact / n), rel=0.05)


def test_independence_holds_its_level_for_coloured_residuals():
    """Coloured residual independent of a coloured input: rejected about 1 % of the time."""
    gen = np.random.default_rng(17)
    rejected = 0
    for _ in range(150):
        e = signal.lfilter([1.0], [1.0, -0.7], gen.standard_normal(2000))
        u = signal.lfilter([1.0], [1.0, -0.95], gen.standard_normal(2000))
        rejected += not independence_test(e, u, [0, 5, 10, 15, 20], window=200).passed
    assert rejected <= 8  # Binomial(150, 0.01): mean 1.5, P(X > 8) < 1e-4


def test_independence_detects_a_residual_driven_by_the_input():
    gen = np.random.default_rng(19)
    u = signal.lfilter([1.0], [1.0, -0.95], gen.standard_normal(4000))
    e = 0.05 * signal.lfilter([0.0, 0.2], [1.0, -0.8], u) + gen.standard_normal(4000)
    test = independence_test(e, u, list(range(0, 21, 2)), window=200)
    assert not test.passed and test.ratio > 1
    assert test.threshold == pytest.approx(chi2.ppf(0.99, 11))
    # the chi-square statistic equals N R^T P^-1 R computed here from the definition
    lags = list(range(0, 21, 2))
    r = np.array([_direct_cov(e, u, t) for t in lags])
    k_win = 200
    w = {k: 1 - abs(k) / (k_win + 1) for k in range(-k_win, k_win + 1)}
    re = {k: _direct_cov(e, e, k) for k in w}
    ru = {k: _direct_cov(u, u, k) for k in range(-k_win - 25, k_win + 26)}
    p = np.array([[sum(w[k] * re[k] * ru[k + tk - tj] for k in w) for tk in lags] for tj in lags])
    assert test.statistic == pytest.approx(4000 * r @ np.linalg.solve(p, r), rel=1e-6)


def test_block_covariance_is_the_cluster_sandwich():
    gen = np.random.default_rng(23)
    jacs = [gen.standard_normal((2 * 50, 3)), gen.standard_normal((2 * 40, 3))]
    ress = [gen.standard_normal(100), gen.standard_normal(80)]
    cov = block_covariance(jacs, ress, [50, 40], 20)
    # by hand: per record, rows c*n + t; blocks [0,20), [20,40), [40,50) (10 >= 20 // 2 stays);
    # record 2: [0, 20), [20, 40)
    scores = []
    for jac, res, n, edges in ((jacs[0], ress[0], 50, [0, 20, 40, 50]), (jacs[1], ress[1], 40, [0, 20, 40])):
        for a, b in zip(edges[:-1], edges[1:]):
            rows = [c * n + t for c in range(2) for t in range(a, b)]
            scores.append(jac[rows].T @ res[rows])
    g = np.array(scores)
    a_mat = jacs[0].T @ jacs[0] + jacs[1].T @ jacs[1]
    inv = np.linalg.inv(a_mat)
    expect = inv @ (g.T @ g) @ inv * len(scores) / (len(scores) - 1)
    assert np.allclose(cov, expect, rtol=1e-10)


def test_validation_step_is_the_gauss_newton_step():
    gen = np.random.default_rng(29)
    jac = gen.standard_normal((200, 4))
    step_true = np.array([0.1, -0.2, 0.05, 0.0])
    res = -jac @ step_true  # a residual the step removes exactly
    assert np.allclose(validation_step(jac, res), step_true, atol=1e-12)


def test_information_criteria_by_hand():
    ic = information_criteria({"y": 1e-8, "P1": 4e8}, 1000, 6)
    core = 1000 * math.log(1e-8) + 1000 * math.log(4e8)
    assert ic["bic"] == pytest.approx(core + 6 * math.log(1000))
    assert ic["aic"] == pytest.approx(core + 12)


def test_rank_puts_adequate_first_then_bic():
    cands = [Candidate("default", False, -100.0, -110.0, 95.0, 96.0, 5),
             Candidate("lap", True, -90.0, -95.0, 97.0, 97.0, 6),
             Candidate("lap+spool", True, -95.0, -99.0, 97.1, 97.2, 8)]
    assert [c.name for c in rank(cands)] == ["lap+spool", "lap", "default"]


def test_parse_structures_names_and_errors():
    assert [s.name for s in parse_structures("auto")] == list(AUTO)
    s = parse_structures("lap+friction")[0]
    assert s.free(["mt", "Ksv"]) == ["mt", "Ksv", "spool_lap", "friction_asymmetry", "stribeck_velocity"]
    assert s.bounds(["mt"], {"spool_lap": (-0.01, 0.05)})["spool_lap"] == (-0.01, 0.05)
    assert s.bounds(["mt"], None)["friction_asymmetry"] == ELEMENTS["friction"][0][1:]
    with pytest.raises(ValueError, match="'gravity' is not a structure element"):
        parse_structures("gravity")
    with pytest.raises(ValueError, match="given twice"):
        parse_structures("default,default")
    with pytest.raises(ValueError, match="names an element twice"):
        parse_structures("lap+lap")


def test_extensions_add_each_missing_element_once():
    from ehservo.identify.structures import Structure, extensions

    best = parse_structures("lap+friction")[0]
    names = [s.name for s in extensions(best, {"lap+friction", "lap+friction+air"})]
    assert names == ["lap+friction+spool", "lap+friction+supply"]
    full = Structure("all", tuple(ELEMENTS))
    assert extensions(full, set()) == []
    assert parse_structures("supply")[0].free(["mt"]) == ["mt", "supply_drop", "supply_time_constant"]
    # the spool speed limit is fitted only when named: never an extension, never in auto
    rate = parse_structures("lap+rate")[0]
    assert rate.free(["mt"]) == ["mt", "spool_lap", "spool_rate_limit"]
    assert rate.bounds(["mt"], None)["spool_rate_limit"] == (5.0, 500.0)
    assert "rate" not in "+".join(AUTO) and all("rate" not in s.name for s in extensions(best, set()))


def test_rest_pressures_checked_against_the_model_and_ps():
    """A record whose rest pressures sit 10 % of Ps above the model's fails the check."""
    from types import SimpleNamespace

    from ehservo.control import PID
    from ehservo.identify.adequacy import check_record
    from ehservo.identify.data import dataset_from_result
    from ehservo.identify.output_error import Experiment
    from ehservo.model.bench import BenchPlant
    from ehservo.sim.estimators import make_estimator
    from ehservo.sim.signals import parse_reference
    from ehservo.sim.simulation import simulate

    plant = BenchPlant()
    ctrl = PID(kp=4, ki=0.5)
    run = simulate(plant, ctrl, parse_reference("step:final=5mm,at=0.1s"), duration=0.6, ts=1e-3,
                   estimator=make_estimator("fd"))
    data = dataset_from_result(run, pressure_noise=5e3, rng=1)
    exp = Experiment(plant=plant, controller=ctrl, estimator=make_estimator("fd"))
    result = SimpleNamespace(experiment=exp, plant=plant, fit_percent={"y": 0, "P1": 0, "P2": 0})
    ok = check_record(result, data, "estimation")
    assert not any("rest" in f for f in ok.failures)
    assert ok.rest_measured["P1"] == pytest.approx(plant.rest_pressure, abs=3e3)
    shifted = type(data)(data.source, data.t, data.u, data.y, data.r,
                         {**data.channels, "P1": data.channels["P1"] + 0.1 * plant.params.Ps}, data.y_column)
    bad = check_record(result, shifted, "estimation")
    assert any("rest P1" in f and "differs by 10.0 % of Ps" in f for f in bad.failures), bad.failures
