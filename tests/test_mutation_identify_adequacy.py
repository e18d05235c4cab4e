"""The adequacy checks by hand (issue 25, mutation testing): ``identify/adequacy.py``.

Ljung's whiteness and independence statistics recomputed from direct sums on short
residuals, ``scipy.stats.chi2`` for the thresholds, the refusals' whole messages, the
verdict's lines, the leading samples at rest, and ``check_record`` on a record whose
simulation is injected (a fake ``simulate_experiment``): the channels' fits and mean
squares, the independence lags, the rest-pressure checks at their edges and the warnings.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import chi2

import ehservo.identify.experiment as experiment_module
from ehservo.identify import adequacy as ad
from ehservo.identify.data import dataset_from_arrays
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear3Plant


def _cov(a, b, tau):
    a, b = a - a.mean(), b - b.mean()
    n = a.size
    return float(np.sum(a[tau:] * b[:n - tau]) / n) if tau >= 0 else float(np.sum(a[:n + tau] * b[-tau:]) / n)


def _message(call, *args, **kwargs):
    with pytest.raises(ValueError) as info:
        call(*args, **kwargs)
    return str(info.value)


def test_constants_are_the_documented_ones():
    assert ad.Z99 == pytest.approx(2.5758293035489, rel=1e-13) and ad.WHITENESS_LAGS == 25
    assert (ad.INDEPENDENCE_SPAN, ad.INDEPENDENCE_LAGS, ad.REST_TOLERANCE, ad.REST_SAMPLES) == (0.5, 21, 0.05, 5)
    assert (ad.PRESSURE_WARN, ad.POSITION_GOOD, ad.ALPHA) == (50.0, 90.0, 0.01)


def test_whiteness_by_hand_on_a_short_residual():
    eps = np.array([0.3, -1.2, 0.8, 2.0, -0.5, -0.1, 1.1, -2.2, 0.4, 0.9, -0.7, 0.2])
    test = ad.whiteness_test(eps, lags=3)
    r0 = _cov(eps, eps, 0)
    rho = np.array([_cov(eps, eps, k) / r0 for k in (1, 2, 3)])
    assert test.name == "whiteness" and test.lags == [1, 2, 3] and test.dof == 3
    assert test.values == pytest.approx(rho.tolist(), abs=1e-12)
    assert test.statistic == pytest.approx(12 * np.sum(rho**2), rel=1e-10)
    assert test.threshold == pytest.approx(chi2.ppf(0.99, 3), rel=1e-12)
    assert test.p_value == pytest.approx(chi2.sf(12 * np.sum(rho**2), 3), rel=1e-9)
    band = 2.5758293035489004 / math.sqrt(12)
    assert test.band == [band] * 3 and test.outside == int(np.sum(np.abs(rho) > band))
    assert ad.whiteness_test(eps, lags=3, alpha=0.05).threshold == pytest.approx(chi2.ppf(0.95, 3), rel=1e-12)
    assert ad.whiteness_test(eps[:5], lags=3).dof == 3  # 5 > 3 + 1 samples
    assert _message(ad.whiteness_test, eps[:4], lags=3) == "eps: 4 samples, need more than 4"
    assert _message(ad.whiteness_test, np.full(30, 2.0)) == "eps: zero residual; the tests need a residual"


def test_an_alternating_residual_is_outside_the_band():
    eps = np.tile([1.0, -1.0], 20)
    test = ad.whiteness_test(eps, lags=4)
    assert test.outside == 4 and not test.passed and test.ratio > 1


def test_independence_by_hand_on_a_short_record():
    gen = np.random.default_rng(7)
    n, lags, k_win = 60, [0, 2, 4], 5
    eps, u = gen.standard_normal(n), gen.standard_normal(n)
    test = ad.independence_test(eps, u, lags, window=k_win)
    r_hat = np.array([_cov(eps, u, t) for t in lags])
    w = {k: 1 - abs(k) / (k_win + 1) for k in range(-k_win, k_win + 1)}
    p = np.array([[sum(w[k] * _cov(eps, eps, k) * _cov(u, u, k + tk - tj) for k in w) for tk in lags]
                  for tj in lags])
    assert test.name == "independence" and test.lags == lags and test.dof == 3
    assert test.values == pytest.approx(r_hat.tolist(), abs=1e-12)
    assert test.statistic == pytest.approx(n * r_hat @ np.linalg.solve(p, r_hat), rel=1e-8)
    assert test.threshold == pytest.approx(chi2.ppf(0.99, 3), rel=1e-12)
    assert test.p_value == pytest.approx(chi2.sf(test.statistic, 3), rel=1e-9)
    band = 2.5758293035489004 * np.sqrt(np.diag(p) / n)
    assert test.band == pytest.approx(band.tolist(), rel=1e-9)
    assert test.outside == int(np.sum(np.abs(r_hat) > band))
    # the default window is N // 10 = 6
    assert ad.independence_test(eps, u, lags).statistic == pytest.approx(
        ad.independence_test(eps, u, lags, window=6).statistic, rel=1e-15)
    assert ad.independence_test(eps[:9], u[:9], [0, 1]).dof == 2  # window max(0, 1) = 1
    # lags need not start at 0: the span is max - min
    shifted = ad.independence_test(eps, u, [3, 5], window=k_win)
    assert shifted.values == pytest.approx([_cov(eps, u, 3), _cov(eps, u, 5)], abs=1e-12)


def test_independence_refusals():
    eps = np.arange(10.0)
    assert _message(ad.independence_test, eps, np.zeros(9), [0]) == "u: 9 samples, eps has 10"
    assert _message(ad.independence_test, eps, eps, []) == "lags: need 0 <= lag < N/2 (got []...)"
    assert _message(ad.independence_test, eps, eps, [-1, 2]) == "lags: need 0 <= lag < N/2 (got [-1, 2]...)"
    assert _message(ad.independence_test, eps, eps, [0, 1, 2, 5]) == "lags: need 0 <= lag < N/2 (got [0, 1, 2]...)"
    assert ad.independence_test(eps, np.sin(eps), [0, 4]).dof == 2
    # an odd record: the largest lag is below N // 2 (13 samples: lag 6 refused, 5 allowed)
    odd = np.sin(np.arange(13.0))
    assert _message(ad.independence_test, odd, np.cos(odd), [0, 6]) == "lags: need 0 <= lag < N/2 (got [0, 6]...)"
    assert ad.independence_test(odd, np.cos(np.arange(13.0)), [0, 5]).dof == 2


def test_passed_at_the_threshold_and_the_ratio():
    t = ad.ResidualTest("whiteness", 3.0, 3.0, 1, 0.5, [1], [0.0], [1.0], 0)
    assert t.passed and t.ratio == 1.0
    assert not ad.ResidualTest("w", 3.5, 3.0, 1, 0.5, [1], [0.0], [1.0], 0).passed
    assert ad.ResidualTest("w", 1.0, 0.0, 1, 0.5, [1], [0.0], [1.0], 0).ratio == math.inf
    assert ad.ResidualTest("w", 1.5, 3.0, 1, 0.5, [1], [0.0], [1.0], 0).ratio == 0.5


def _check(source="a.csv", ratio=0.5, failures=(), warnings=()):
    test = ad.ResidualTest("independence", ratio * 4.0, 4.0, 2, 0.3, [0, 1], [0.1, 0.2], [0.5, 0.5], 0)
    white = ad.ResidualTest("whiteness", 1.0, 2.0, 1, 0.4, [1], [0.1], [0.3], 0)
    return ad.RecordCheck(source, "estimation", {"y": 95.0}, white, test, {"P1": 1e6}, 1.1e6, 5e6, 100,
                          {"y": 1e-8}, list(warnings), list(failures))


def test_record_and_verdict_dicts_and_lines():
    c = _check()
    d = c.to_dict()
    assert d["independence"]["passed"] is True and d["independence"]["ratio"] == 0.5
    assert d["whiteness"]["passed"] is True and d["whiteness"]["ratio"] == 0.5 and d["whiteness"]["dof"] == 1
    assert (d["source"], d["role"], d["samples"], d["rest_model"], d["mse"]) == ("a.csv", "estimation", 100, 1.1e6,
                                                                                 {"y": 1e-8})
    default = ad.RecordCheck("s", "validation", {}, c.whiteness, c.independence, {}, 0.0, 5e6)
    assert (default.samples, default.mse, default.warnings, default.failures) == (0, {}, [], [])
    good = ad.Adequacy(True, [], ["w1"], [_check(ratio=0.5), _check(ratio=0.75)])
    assert good.verdict() == ("verdict: adequate (residuals independent of the input on 2 record(s), worst statistic "
                              "0.75 of its 1 % threshold; rest pressures match)")
    assert good.to_dict() == {"adequate": True, "failures": [], "warnings": ["w1"],
                              "records": [r.to_dict() for r in good.records]}
    bad = ad.Adequacy(False, ["f1", "f2"], [], [_check()])
    assert bad.verdict() == "verdict: NOT adequate: f1; f2 (intervals are conditional on the model)"


def test_leading_samples_at_rest():
    n = 80
    t = np.arange(n) * 1e-3
    u = np.zeros(n)
    u[7:] = 1.0
    d = dataset_from_arrays({"t": t, "u": u, "y": np.linspace(0, 1e-3, n)})
    assert ad._rest_samples(d) == 7  # open loop: until u moves by more than 1e-9 V
    u = np.zeros(n)
    u[60:] = 1.0  # beyond the first 50: at most 50
    assert ad._rest_samples(dataset_from_arrays({"t": t, "u": u, "y": np.linspace(0, 1e-3, n)})) == 50
    u = np.zeros(n)
    u[3] = 1e-9  # not more than 1e-9
    u[4:] = 2e-9
    assert ad._rest_samples(dataset_from_arrays({"t": t, "u": u, "y": np.linspace(0, 1e-3, n)})) == 4
    r = np.zeros(n)
    r[9] = 1e-6  # closed loop: r within 1 um of its start
    r[10:] = 2e-6
    d = dataset_from_arrays({"t": t, "u": np.sin(t), "y": np.linspace(0, 1e-3, n), "r": r})
    assert ad._rest_samples(d) == 10
    # moved relative to the first sample, not the second
    u = np.zeros(n)
    u[1], u[2:7], u[7:] = 0.5e-9, 1.2e-9, 1.0
    assert ad._rest_samples(dataset_from_arrays({"t": t, "u": u, "y": np.linspace(0, 1e-3, n)})) == 2
    r = np.full(n, 1e-3)
    r[1], r[2:10], r[10:] = 1e-3 + 0.6e-6, 1e-3 + 1.5e-6, 2e-3
    d = dataset_from_arrays({"t": t, "u": np.sin(t), "y": np.linspace(0, 1e-3, n), "r": r})
    assert ad._rest_samples(d) == 2
    r = np.full(n, 1e-3)
    r[10:] = 2e-3
    d = dataset_from_arrays({"t": t, "u": np.sin(t), "y": np.linspace(0, 1e-3, n), "r": r})
    assert ad._rest_samples(d) == 10
    short = dataset_from_arrays({"t": t[:30], "u": np.zeros(30), "y": np.linspace(0, 1e-3, 30)})
    assert ad._rest_samples(short) == 30
    moved = dataset_from_arrays({"t": t[:30], "u": np.r_[0.0, np.ones(29)], "y": np.linspace(0, 1e-3, 30)})
    assert ad._rest_samples(moved) == 1
    u = np.full(n, 0.5)  # an open loop at rest on a non-zero command: moved relative to it
    u[12:] = 1.0
    assert ad._rest_samples(dataset_from_arrays({"t": t, "u": u, "y": np.linspace(0, 1e-3, n)})) == 12


# --------------------------------------------------------------------------- check_record, simulation injected
N = 400  # 0.4 s at 1 ms: lags 0, 25, ..., 175 (step round(0.5 / 1e-3 / 20) = 25, below N // 2 = 200)


def _record(p1=None, r=None, u=None):
    t = np.arange(N) * 1e-3
    gen = np.random.default_rng(5)
    y = 1e-3 * np.sin(2 * np.pi * 3 * t) + 1e-6 * gen.standard_normal(N)
    cols = {"t": t, "u": np.sin(2 * np.pi * 5 * t) if u is None else u, "y": y}
    if r is not None:
        cols["r"] = r
    if p1 is not None:
        cols["P1"] = p1
    return dataset_from_arrays(cols, source="rec.csv")


def _result(plant, channels=("y",), closed=False):
    return SimpleNamespace(experiment=SimpleNamespace(closed_loop=closed), plant=plant,
                           fit_percent={c: 0.0 for c in channels})


def _fake(monkeypatch, y_sim, p1_sim=None, failed=False):
    seen = {}

    def simulate(experiment, data, plants, channels):
        seen["channels"] = list(channels)
        out = {"y": y_sim[None, :]}
        if p1_sim is not None:
            out["P1"] = p1_sim[None, :]
        return out, np.array([failed])

    monkeypatch.setattr(experiment_module, "simulate_experiment", simulate)
    return seen


def test_check_record_fits_lags_and_the_residual(monkeypatch):
    data = _record()
    y_sim = data.y + 2e-6 * np.cos(7 * np.arange(N))
    seen = _fake(monkeypatch, y_sim)
    check = ad.check_record(_result(Linear3Plant(), ("y", "P1")), data, "validation")
    assert seen["channels"] == ["y"]  # P1 is not in the record
    eps = data.y - y_sim
    fit = 100 * (1 - np.linalg.norm(eps) / np.linalg.norm(data.y - data.y.mean()))
    assert check.fit_percent == {"y": pytest.approx(fit, rel=1e-12)}
    assert check.mse == {"y": pytest.approx(np.mean(eps**2), rel=1e-12)}
    assert check.independence.lags == list(range(0, 200, 25))
    assert check.whiteness.values == pytest.approx(ad.whiteness_test(eps).values, rel=1e-12)
    # the input of an open-loop record is u
    assert check.independence.values == pytest.approx(
        ad.independence_test(eps, data.u, list(range(0, 200, 25))).values, rel=1e-12)
    assert (check.source, check.role, check.samples, check.supply_pressure) == ("rec.csv", "validation", N, 5e6)
    assert math.isnan(check.rest_model) and check.rest_measured == {}  # a linear plant has no rest pressure
    w = check.whiteness
    assert not w.passed and check.warnings[-1] == (
        f"validation rec.csv: position residual not white (statistic {w.statistic:.0f} > {w.threshold:.1f}); "
        "expected for an output-error fit, its colour widens the intervals")
    # closed loop with a reference: the reference is the input
    r = np.r_[np.zeros(100), np.full(N - 100, 1e-3)]
    data_r = _record(r=r)
    _fake(monkeypatch, data_r.y + 2e-6 * np.cos(7 * np.arange(N)))
    closed = ad.check_record(_result(Linear3Plant(), closed=True), data_r, "estimation")
    assert closed.independence.values == pytest.approx(
        ad.independence_test(data_r.y - (data_r.y + 2e-6 * np.cos(7 * np.arange(N))), r,
                             list(range(0, 200, 25))).values, rel=1e-12)


def test_check_record_of_a_failed_simulation(monkeypatch):
    data = _record()
    _fake(monkeypatch, np.full(N, np.nan), failed=True)
    check = ad.check_record(_result(Linear3Plant()), data, "estimation")
    assert check.fit_percent == {"y": -math.inf} and check.mse == {"y": math.inf}
    assert check.failures[0] == "estimation rec.csv: the identified model fails on this record"
    # the residual is the record about its mean
    assert check.whiteness.values == pytest.approx(ad.whiteness_test(data.y - data.y.mean()).values, rel=1e-12)


def test_rest_pressures_at_their_edges(monkeypatch):
    plant = BenchPlant()
    ps = plant.params.Ps
    u = np.r_[np.zeros(10), np.cos(np.arange(N - 10))]  # 10 samples at rest
    p0 = float(plant.initial_state(float(_record(u=u).y[0]))[2])
    assert 0.1 * ps < p0 < 0.9 * ps and (1 + 0.05) * ps == 5.25e6 and 0.05 * ps == 2.5e5
    cases = [(p0 + 0.049 * ps, None), (p0 - 0.049 * ps, None), (p0 + 0.051 * ps, "differs"),
             (p0 - 0.051 * ps, "differs"), (1.0501 * ps, "outside"), (5.25e6, "differs"),
             (-0.0501 * ps, "outside"), (-2.5e5, "differs")]  # at -5 % and 105 % of Ps exactly: inside
    for value, verdict in cases:
        p1 = np.full(N, 2e6)
        p1[:10] = value
        data = _record(p1=p1, u=u)
        _fake(monkeypatch, data.y + 1e-6 * np.cos(np.arange(N)), p1_sim=np.full(N, 2e6))
        check = ad.check_record(_result(plant, ("y", "P1")), data, "estimation")
        assert check.rest_measured == {"P1": pytest.approx(value, rel=1e-12)}
        assert check.rest_model == p0 and check.supply_pressure == ps
        rest = [f for f in check.failures if "rest P1" in f]
        got = check.rest_measured["P1"]
        if verdict is None:
            assert rest == [], (value, rest)
        elif verdict == "outside":
            assert rest == [f"estimation rec.csv: rest P1 {got:.4g} Pa outside [0, Ps = {ps:.4g} Pa]: wrong Ps?"]
        else:
            assert rest == [f"estimation rec.csv: rest P1 {got:.4g} Pa, the model's {p0:.4g} Pa (differs by "
                            f"{100 * abs(got - p0) / ps:.1f} % of Ps; allowed 5 %): check Ps, Kc and the leakage"]
    # fewer than REST_SAMPLES at rest: no check
    u4 = np.r_[np.zeros(4), np.cos(np.arange(N - 4))]
    p1 = np.full(N, 2e6)
    p1[:4] = 1.2 * ps
    data = _record(p1=p1, u=u4)
    _fake(monkeypatch, data.y + 1e-6 * np.cos(np.arange(N)), p1_sim=np.full(N, 2e6))
    assert ad.check_record(_result(plant, ("y", "P1")), data, "estimation").rest_measured == {}
    u5 = np.r_[np.zeros(5), np.cos(np.arange(N - 5))]
    data = _record(p1=np.r_[np.full(5, 1.2 * ps), np.full(N - 5, 2e6)], u=u5)
    _fake(monkeypatch, data.y + 1e-6 * np.cos(np.arange(N)), p1_sim=np.full(N, 2e6))
    assert list(ad.check_record(_result(plant, ("y", "P1")), data, "estimation").rest_measured) == ["P1"]


def test_a_pressure_that_fits_badly_beside_a_good_position_is_a_warning(monkeypatch):
    plant = BenchPlant()
    data = _record(p1=2e6 + 1e5 * np.sin(np.arange(N) / 9.0))
    y_sim = data.y + 1e-6 * np.cos(np.arange(N))
    _fake(monkeypatch, y_sim, p1_sim=np.full(N, 2e6) + 3e5 * np.cos(np.arange(N) / 5.0))
    check = ad.check_record(_result(plant, ("y", "P1")), data, "estimation")
    y_fit, p_fit = check.fit_percent["y"], check.fit_percent["P1"]
    assert y_fit > 90.0 and p_fit < 50.0
    assert check.warnings[0] == (f"estimation rec.csv: P1 fits {p_fit:.1f} % while the position fits {y_fit:.1f} %: "
                                 "the force balance may be wrong (mass, friction, supply)")
    # a pressure that fits well: no such warning
    _fake(monkeypatch, y_sim, p1_sim=data.channels["P1"] + 1.0)
    assert not any("force balance" in w for w in ad.check_record(_result(plant, ("y", "P1")), data,
                                                                "estimation").warnings)


def test_assess_collects_every_record(monkeypatch):
    data = _record()
    _fake(monkeypatch, data.y + 1e-6 * np.cos(np.arange(N)))
    result = _result(Linear3Plant())
    one = ad.assess(result, [data])
    assert [c.role for c in one.records] == ["estimation"] and one.adequate == (not one.failures)
    two = ad.assess(result, [data, data], validation=data)
    assert [c.role for c in two.records] == ["estimation", "estimation", "validation"]
    assert two.warnings == [w for c in two.records for w in c.warnings]
    _fake(monkeypatch, np.full(N, np.nan), failed=True)
    failed = ad.assess(result, [data], validation=data)
    assert not failed.adequate and failed.failures[:1] == ["estimation rec.csv: the identified model fails on this record"]
    assert "validation rec.csv: the identified model fails on this record" in failed.failures


def test_a_residual_driven_by_the_input_fails_with_its_numbers(monkeypatch):
    data = _record(u=np.random.default_rng(9).standard_normal(N))
    _fake(monkeypatch, data.y - 1e-4 * data.u)  # the residual is the (white) input itself
    check = ad.check_record(_result(Linear3Plant()), data, "estimation")
    i = check.independence
    assert not i.passed and i.outside > 0
    assert check.failures == [
        f"estimation rec.csv: position residual correlated with the input (independence statistic "
        f"{i.statistic:.1f} > {i.threshold:.1f}, x{i.ratio:.1f}; {i.outside} of {i.dof} lags outside the 99 % band)"]


def test_coarse_sampling_tests_every_sample_lag(monkeypatch):
    """At ts = 50 ms, 0.5 s / 20 lags is 0.5 sample: the step is 1 sample, lags 0 .. 20."""
    n = 400
    t = np.arange(n) * 0.05
    data = dataset_from_arrays({"t": t, "u": np.sin(0.7 * t), "y": 1e-3 * np.sin(0.3 * t)}, source="c.csv")
    _fake(monkeypatch, data.y + 1e-6 * np.cos(np.arange(n) * 1.3))
    assert ad.check_record(_result(Linear3Plant()), data, "estimation").independence.lags == list(range(21))


def test_both_chambers_rest_pressures_are_checked(monkeypatch):
    plant = BenchPlant()
    ps = plant.params.Ps
    u = np.r_[np.zeros(10), np.cos(np.arange(N - 10))]
    p2 = np.full(N, 2e6)
    p2[:10] = 1.2 * ps
    data = _record(u=u)
    data = dataset_from_arrays({"t": data.t, "u": data.u, "y": data.y, "P2": p2}, source="rec.csv")
    _fake(monkeypatch, data.y + 1e-6 * np.cos(np.arange(N)))
    check = ad.check_record(_result(plant), data, "estimation")
    assert check.rest_measured == {"P2": pytest.approx(1.2 * ps, rel=1e-12)}
    assert [f for f in check.failures if "rest" in f] == [
        f"estimation rec.csv: rest P2 {1.2 * ps:.4g} Pa outside [0, Ps = {ps:.4g} Pa]: wrong Ps?"]


def test_independence_inverts_p_with_a_1e_10_cutoff(monkeypatch):
    """The statistic uses the pseudo-inverse of P cut at 1e-10 of its largest singular value."""
    real = np.linalg.pinv
    seen = []

    def pinv(a, rcond=None, **kw):
        seen.append(rcond)
        return real(a, rcond=rcond, **kw)

    monkeypatch.setattr(np.linalg, "pinv", pinv)
    rng = np.random.default_rng(4)
    eps, u = rng.standard_normal(60), rng.standard_normal(60)
    ad.independence_test(eps, u, [0, 2, 4])
    assert seen == [1e-10]
