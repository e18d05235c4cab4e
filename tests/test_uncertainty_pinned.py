"""What ``identify/uncertainty.py`` computes, pinned against independent computations.

A small fitted problem (``scipy.optimize.least_squares`` on a two-parameter curve with
coloured noise) goes through ``summarise``; every number of the result is recomputed here
from its definition: the z value from ``scipy.stats.norm``, the HAC meat from statsmodels'
``S_hac_simple`` (Bartlett weights), the bandwidth rule from statsmodels' ``acf``, the
condition number from ``numpy.linalg.cond``, the Monte Carlo sandwich from its formula
with the noise drawn here. None of the expected values comes from the module under test
(issue 25: found by mutation testing).
"""

import math

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.stats import norm
from statsmodels.stats.sandwich_covariance import S_hac_simple
from statsmodels.tsa.stattools import acf

import ehservo.identify.uncertainty as unc
from ehservo.identify.parameters import FreeParameter
from ehservo.model.linear import Linear3Plant

Z = norm.ppf(0.975)


def _lag_by_hand(x):
    """The bandwidth rule of the module docstring, from statsmodels' autocorrelation."""
    n = len(x)
    if np.all(x == x[0]):
        return 4
    r = acf(x, nlags=n - 1, fft=False)
    below = np.flatnonzero(r < 0.1)
    first = int(below[0]) if below.size else n
    return min(max(2 * first, 4), n // 4)


class _Data:
    def __init__(self, n):
        self.n, self.source = n, "rig.csv"


class _Daq:
    def __init__(self, rms):
        self.noise_rms = rms


class _Experiment:
    def __init__(self, rms=0.0):
        self.plant, self._rms = Linear3Plant(), rms

    def rig_daq(self):
        return _Daq(self._rms)


class _Gwo:
    nit = 7


class Problem:
    """The duck-typed fit problem ``summarise`` reads: y = Kf (1 - exp(-t mt / 25)), one channel."""

    def __init__(self, t, y, sigma=0.05, failed=False, rms=0.0):
        self.t, self.y = t, y
        self.free = [FreeParameter("Kf", "plant", 40.0, 10.0, 100.0, "V/m"),
                     FreeParameter("mt", "plant", 20.0, 5.0, 80.0, "kg")]
        self.channels, self.sigma = ["y"], {"y": sigma}
        self.data, self.experiment = _Data(len(t)), _Experiment(rms)
        self.nsim, self.ncall, self.sim_time, self._failed = 11, 3, 0.25, failed

    def values(self, theta):
        return np.array([p.start for p in self.free]) * np.exp(theta)

    def model(self, theta):
        kf, mt = self.values(theta)
        return kf * (1.0 - np.exp(-self.t * mt / 25.0))

    def residual(self, theta):
        return (self.model(theta) - self.y) / self.sigma["y"]

    def simulate(self, thetas):
        return {"y": np.array([self.model(th) for th in thetas])}, np.array([self._failed] * len(thetas))

    def measured(self, c):
        return self.y


def _fit(n=240, seed=3, **kw):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0, n)
    noise = np.convolve(rng.standard_normal(n + 30), np.ones(12) / 12, mode="same")[15:15 + n] * 0.3
    y = 50.0 * (1.0 - np.exp(-t * 30.0 / 25.0)) + noise
    problem = Problem(t, y, **kw)
    ls = least_squares(problem.residual, np.zeros(2), method="lm")
    return problem, ls


def _hac_by_hand(jac, e, n_samples):
    m, k = jac.shape
    g = np.zeros((n_samples, k))
    for row in range(m):  # g_t = sum over channels of J_ct e_ct
        g[row % n_samples] += jac[row] * e[row]
    lag = _lag_by_hand(e.reshape(-1, n_samples).sum(axis=0))
    inv = np.linalg.inv(jac.T @ jac)
    return inv @ S_hac_simple(g, nlags=lag) @ inv, lag


def test_intervals_are_the_log_normal_hac_formulas():
    problem, ls = _fit()
    jac = ls.jac
    res = unc.summarise(problem, ls, jac, gwo_result=None, wall_time=1.5, mc_runs=0)
    p = problem.values(ls.x)
    cov, lag = _hac_by_hand(jac, ls.fun, 240)
    assert lag > 4 and res.hac_lag == lag
    se = np.sqrt(np.diag(cov))
    for i, name in enumerate(("Kf", "mt")):
        assert res.estimate[name] == pytest.approx(p[i], rel=1e-12)
        assert res.std_error[name] == pytest.approx(p[i] * se[i], rel=1e-9)
        assert res.std_error_hac[name] == pytest.approx(p[i] * se[i], rel=1e-9)
        assert res.ci_low[name] == pytest.approx(p[i] * math.exp(-Z * se[i]), rel=1e-9)
        assert res.ci_high[name] == pytest.approx(p[i] * math.exp(Z * se[i]), rel=1e-9)
    # white-noise errors: s^2 = ||e||^2 / (m - n) with m = 240, n = 2
    s2 = float(ls.fun @ ls.fun) / 238.0
    white = np.sqrt(np.diag(s2 * np.linalg.inv(jac.T @ jac)))
    assert res.std_error_white["Kf"] == pytest.approx(p[0] * white[0], rel=1e-9)
    assert res.std_error_white["mt"] == pytest.approx(p[1] * white[1], rel=1e-9)
    assert res.std_error["Kf"] > res.std_error_white["Kf"]  # coloured noise: HAC wider
    corr = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])
    np.testing.assert_allclose(res.correlation, [[1.0, corr], [corr, 1.0]], rtol=1e-9)
    assert res.covariance == "newey-west"
    assert res.condition == pytest.approx(np.linalg.cond(jac / np.linalg.norm(jac, axis=0)), rel=1e-9)
    yhat = problem.model(ls.x)
    fit = 100.0 * (1.0 - np.linalg.norm(problem.y - yhat) / np.linalg.norm(problem.y - problem.y.mean()))
    assert res.fit_percent == {"y": pytest.approx(fit, rel=1e-12)}
    np.testing.assert_array_equal(res.simulated["y"], yhat)
    assert (res.cost, res.nsim, res.nbatch, res.nit_global, res.nfev_local) == (ls.cost, 11, 3, 0, ls.nfev)
    assert (res.wall_time, res.sim_time, res.success, res.message) == (1.5, 0.25, True, str(ls.message))
    assert res.plant.params.Kf == pytest.approx(p[0]) and res.plant.params.mt == pytest.approx(p[1])
    assert res.names == ["Kf", "mt"] and res.sigma == {"y": 0.05} and res.free == problem.free
    assert res.experiment is problem.experiment and res.data is problem.data
    assert res.flagged_pairs == [(a, b, c) for a, b, c in [("Kf", "mt", corr)] if abs(c) > 0.95]
    assert res.unidentifiable == []


def test_degrees_of_freedom_with_one_and_zero_spare_residuals():
    for n in (3, 2):  # m - n = 1 and 0: dof = 1 in both
        t = np.linspace(0.5, 2.0, n)
        problem = Problem(t, 50.0 * (1.0 - np.exp(-t * 30.0 / 25.0)) + np.array([0.01, -0.02, 0.015][:n]))
        ls = least_squares(problem.residual, np.array([0.1, -0.1]), method="trf")
        res = unc.summarise(problem, ls, ls.jac, gwo_result=_Gwo(), wall_time=0.0, mc_runs=0)
        s2 = float(ls.fun @ ls.fun) / 1.0
        white = np.sqrt(np.diag(s2 * np.linalg.pinv(ls.jac.T @ ls.jac)))
        p = problem.values(ls.x)
        assert res.std_error_white["Kf"] == pytest.approx(p[0] * white[0], rel=1e-6, abs=1e-300)
        assert res.hac_lag == 0 and res.nit_global == 7  # n // 4 = 0 caps the bandwidth


def test_a_failed_final_simulation_is_no_success():
    problem, ls = _fit(failed=True)
    assert unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0).success is False


def test_monte_carlo_errors_take_over_where_larger_and_give_the_correlation(monkeypatch):
    problem, ls = _fit()
    cov_hac, _ = _hac_by_hand(ls.jac, ls.fun, 240)
    # the Monte Carlo variance: 4x HAC for Kf, a quarter for mt; correlation -0.97
    v0, v1 = 4.0 * cov_hac[0, 0], 0.25 * cov_hac[1, 1]
    c = -0.97 * math.sqrt(v0 * v1)
    cov_mc = np.array([[v0, c], [c, v1]])
    seen = {}

    def fake(problem_, theta, jac, residual, **kw):
        seen.update(theta=theta, kw=kw)
        return cov_mc

    monkeypatch.setattr(unc, "noise_covariance", fake)
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=24)
    p = problem.values(ls.x)
    se = [math.sqrt(v0), math.sqrt(cov_hac[1, 1])]  # elementwise max(HAC, MC)
    for i, name in enumerate(("Kf", "mt")):
        assert res.std_error[name] == pytest.approx(p[i] * se[i], rel=1e-9)
        assert res.ci_high[name] == pytest.approx(p[i] * math.exp(Z * se[i]), rel=1e-9)
        assert res.std_error_hac[name] == pytest.approx(p[i] * math.sqrt(cov_hac[i, i]), rel=1e-9)
    np.testing.assert_allclose(res.correlation, [[1.0, -0.97], [-0.97, 1.0]], rtol=1e-12)
    assert res.flagged_pairs == [("Kf", "mt", pytest.approx(-0.97))]
    assert res.covariance == "max(newey-west, monte-carlo noise)"
    np.testing.assert_array_equal(seen["theta"], ls.x)
    assert seen["kw"] == {"n_runs": 24}
    unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0)  # default: 24 runs
    assert seen["kw"] == {"n_runs": 24}
    unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=5)
    assert seen["kw"] == {"n_runs": 5}
    # a correlation of 0.94 is not flagged, and mc_runs = 0 never calls the Monte Carlo
    monkeypatch.setattr(unc, "noise_covariance", lambda *a, **k: np.array([[1.0, 0.94], [0.94, 1.0]]) * 1e-6)
    assert unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=1).flagged_pairs == []
    monkeypatch.setattr(unc, "noise_covariance", lambda *a, **k: pytest.fail("called"))
    unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0)
    monkeypatch.setattr(unc, "noise_covariance", lambda *a, **k: None)
    assert unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=5).covariance == "newey-west"


def test_a_negative_variance_gives_a_zero_error_and_a_zero_correlation(monkeypatch):
    problem, ls = _fit()
    monkeypatch.setattr(unc, "noise_covariance", lambda *a, **k: np.array([[-1.0, 0.0], [0.0, 1e-6]]))
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=24)
    cov_hac, _ = _hac_by_hand(ls.jac, ls.fun, 240)
    p = problem.values(ls.x)
    assert res.std_error["Kf"] == pytest.approx(p[0] * math.sqrt(cov_hac[0, 0]), rel=1e-9)  # HAC kept
    assert res.std_error["mt"] == pytest.approx(p[1] * max(math.sqrt(cov_hac[1, 1]), 1e-3), rel=1e-9)
    np.testing.assert_array_equal(res.correlation, [[0.0, 0.0], [0.0, 1.0]])


# --------------------------------------------------------------------------- HAC and its bandwidth
@pytest.mark.parametrize("channels, width, seed", [(1, 10, 0), (2, 6, 1), (3, 20, 2)])
def test_hac_covariance_is_statsmodels_newey_west(channels, width, seed):
    rng = np.random.default_rng(seed)
    n, k = 200, 3
    jac = rng.standard_normal((channels * n, k))
    e = np.concatenate([np.convolve(rng.standard_normal(n + width), np.ones(width) / width, "valid")[:n]
                        for _ in range(channels)])
    cov, lag = unc.hac_covariance(jac, e, n)
    ref, ref_lag = _hac_by_hand(jac, e, n)
    assert lag == ref_lag
    np.testing.assert_allclose(cov, ref, rtol=1e-9, atol=1e-14 * np.abs(ref).max())
    np.testing.assert_array_equal(cov, cov.T)


def test_hac_with_a_fixed_lag_by_the_double_sum():
    """The Newey-West meat written out for L = 3 (weights 3/4, 2/4, 1/4) on a 6-sample case."""
    jac = np.array([[1.0, 0.0], [0.5, 1.0], [0.0, 2.0], [1.0, 1.0], [2.0, -1.0], [0.0, 0.5]] * 4)
    e = np.array([1.0, 2.0, 1.0, 2.0, 1.0, 2.0] * 4) + np.repeat([0.0, 1.0, 2.0, 3.0], 6)
    n = jac.shape[0]
    g = jac * e[:, None]
    meat = g.T @ g
    for lag, w in ((1, 0.75), (2, 0.5), (3, 0.25)):
        gamma = sum(np.outer(g[t], g[t - lag]) for t in range(lag, n))
        meat = meat + w * (gamma + gamma.T)
    inv = np.linalg.inv(jac.T @ jac)
    ref = inv @ meat @ inv
    real = unc._bandwidth

    try:
        unc._bandwidth = lambda x: 3
        cov, lag = unc.hac_covariance(jac, e, n)
    finally:
        unc._bandwidth = real
    assert lag == 3
    np.testing.assert_allclose(cov, ref, rtol=1e-10)


@pytest.mark.parametrize("series, expected", [
    (np.full(40, 2.0), 4),                          # no variance: the floor
    (np.tile([1.0, -1.0], 40), 4),                  # white-ish: 2 x 1 -> floor 4
    (np.sin(np.linspace(0, 2 * np.pi, 400)), 100),  # slow: capped at N/4
    (np.arange(8.0), 2),                            # N/4 = 2 wins over the floor of 4
])
def test_bandwidth_by_hand(series, expected):
    assert unc._bandwidth(series) == expected


@pytest.mark.parametrize("width, seed", [(5, 0), (9, 1), (15, 2), (30, 3)])
def test_bandwidth_is_twice_the_first_lag_below_a_tenth(width, seed):
    rng = np.random.default_rng(seed)
    x = np.convolve(rng.standard_normal(600 + width), np.ones(width), "valid")[:600]
    assert unc._bandwidth(x) == _lag_by_hand(x)
    assert 4 < unc._bandwidth(x) <= 150


def test_bandwidth_of_a_series_whose_acf_never_drops():
    x = np.zeros(40)
    x[0] = 1.0  # one spike: acf is 1 at lag 0 and -1/39-ish after it -> first lag below 0.1 is 1
    assert unc._bandwidth(x) == 4
    y = np.concatenate([np.ones(20), -np.ones(20)])
    assert unc._bandwidth(y) == _lag_by_hand(y) == 10


# --------------------------------------------------------------------------- identifiability
def _two_columns(ratio, norms=(3.0, 0.5)):
    """A 2-column Jacobian whose normalised singular values have the ratio ``ratio``."""
    c = (1.0 - ratio**2) / (1.0 + ratio**2)  # cos of the angle between the columns
    cols = np.array([[1.0, c], [0.0, math.sqrt(1.0 - c * c)]])
    return cols * np.array(norms)


def test_unidentifiable_direction_flag_and_its_exponents():
    out, cond = unc._unidentifiable(_two_columns(5e-3), ["beta_e", "Vt"])
    # normalised columns of equal norm: the weak direction is (1, -1); back to theta / norms (3, 0.5):
    # (1/3, -2) -> divided by -2 -> (-0.17, 1)
    assert out == ["beta_e^-0.17 Vt^1 (relative singular value 5.0e-03)"]
    assert cond == pytest.approx(200.0, rel=1e-6)
    assert unc._unidentifiable(_two_columns(2e-2), ["a", "b"]) == ([], pytest.approx(50.0, rel=1e-6))
    out, cond = unc._unidentifiable(np.zeros((4, 2)), ["a", "b"])
    assert (out, cond) == (["a b"], math.inf)


def test_a_zero_column_is_unidentifiable_and_small_exponents_are_dropped():
    jac = np.array([[1.0, 0.0, 0.01], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    out, cond = unc._unidentifiable(jac, ["a", "b", "c"])
    assert out == ["b^1 (relative singular value 0.0e+00)"] and cond == math.inf
    assert unc.CORR_FLAG == 0.95 and unc.SINGULAR_FLAG == 1e-2


def test_product_parameters_are_flagged_from_a_fit():
    """y = (beta_e / Vt) t: only the ratio is seen; raising both by one factor is the blind direction."""
    t = np.linspace(0.1, 1.0, 20)
    jac = np.column_stack([t, -t])  # d y / d log(beta_e), d y / d log(Vt)
    out, cond = unc._unidentifiable(jac, ["beta_e", "Vt"])
    assert len(out) == 1 and out[0].startswith("beta_e^1 Vt^1 (relative singular value ")
    assert cond > 1e12


# --------------------------------------------------------------------------- Monte Carlo sandwich
def _mc_problem(n=50, rms=1e-3, channels=("y",)):
    t = np.linspace(0.0, 1.0, n)
    problem = Problem(t, 50.0 * (1.0 - np.exp(-t * 30.0 / 25.0)), rms=rms)
    problem.channels = list(channels)
    problem.sigma = {c: 0.1 * (i + 1) for i, c in enumerate(channels)}
    return problem


def _fake_simulation(n, channels, bad=(), plants_seen=None):
    def simulate_experiment(experiment, data, plants, chans, noisy=False, rng=None):
        assert list(chans) == list(channels) and len(plants) == 1
        if plants_seen is not None:
            plants_seen.append(plants[0])
        if not noisy:
            return {c: np.zeros((1, n)) for c in chans}, np.array(["clean" in bad])
        noise = np.random.default_rng(1000 + rng)
        return {c: noise.standard_normal((1, n)) * 0.01 for c in chans}, np.array([rng in bad])
    return simulate_experiment


def test_noise_covariance_is_the_sandwich_of_the_scores(monkeypatch):
    import ehservo.identify.experiment as experiment

    n = 50
    problem = _mc_problem(n)
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["y"], bad=(12346,)))
    rng = np.random.default_rng(9)
    jac = rng.standard_normal((n, 2))
    cov = unc.noise_covariance(problem, np.zeros(2), jac, np.zeros(n), n_runs=6, seed=12345)
    scores = []
    for k in range(6):
        if 12345 + k == 12346:
            continue  # the failed run is left out
        d = -np.random.default_rng(1000 + 12345 + k).standard_normal(n) * 0.01 / 0.1
        scores.append(jac.T @ d)
    g = np.array(scores)
    inv = np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(cov, inv @ (g.T @ g / 5) @ inv, rtol=1e-10)


def test_noise_covariance_adds_the_white_level_of_the_pressure_residuals(monkeypatch):
    import ehservo.identify.experiment as experiment

    n = 40
    problem = _mc_problem(n, channels=("y", "pA"))  # sigma y 0.1, pA 0.2
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["y", "pA"]))
    rng = np.random.default_rng(4)
    jac = rng.standard_normal((2 * n, 2))
    residual = np.concatenate([np.zeros(n), np.full(n, 0.5)])  # pA residual 0.5 * 0.2 = 0.1 (SI)
    cov = unc.noise_covariance(problem, np.zeros(2), jac, residual, n_runs=4, seed=7)
    gen = np.random.default_rng(7)
    white = None
    scores = []
    for k in range(4):
        noise = np.random.default_rng(1000 + 7 + k)
        dy = -noise.standard_normal((1, n))[0] * 0.01
        dp = -noise.standard_normal((1, n))[0] * 0.01
        if white is None:
            white = math.sqrt(0.1**2 - np.mean(dp**2))
        dp = dp - white * gen.standard_normal(n)
        scores.append(jac.T @ np.concatenate([dy / 0.1, dp / 0.2]))
    g = np.array(scores)
    inv = np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(cov, inv @ (g.T @ g / 4) @ inv, rtol=1e-10)


def test_noise_covariance_gives_up_without_noise_or_runs(monkeypatch):
    import ehservo.identify.experiment as experiment

    n = 30
    jac = np.random.default_rng(0).standard_normal((n, 2))
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["y"]))
    assert unc.noise_covariance(_mc_problem(n, rms=0.0), np.zeros(2), jac, np.zeros(n)) is None
    assert unc.noise_covariance(_mc_problem(n), np.zeros(2), jac, np.zeros(n), n_runs=3) is None  # < 4 runs
    assert unc.noise_covariance(_mc_problem(n), np.zeros(2), jac, np.zeros(n), n_runs=4) is not None
    assert unc.noise_covariance(_mc_problem(n), np.zeros(2), jac, np.zeros(n), n_runs=5,
                                seed=12345).shape == (2, 2)
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["y"], bad=("clean",)))
    assert unc.noise_covariance(_mc_problem(n), np.zeros(2), jac, np.zeros(n)) is None
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["y"], bad=(12345, 12346)))
    assert unc.noise_covariance(_mc_problem(n), np.zeros(2), jac, np.zeros(n), n_runs=5) is None  # 3 left


def test_default_monte_carlo_runs_and_seed(monkeypatch):
    import ehservo.identify.experiment as experiment

    n = 20
    seeds = []
    fake = _fake_simulation(n, ["y"])

    def recording(*a, **k):
        if k.get("noisy"):
            seeds.append(k["rng"])
        return fake(*a, **k)

    monkeypatch.setattr(experiment, "simulate_experiment", recording)
    jac = np.random.default_rng(0).standard_normal((n, 2))
    unc.noise_covariance(_mc_problem(n), np.zeros(2), jac, np.zeros(n))
    assert seeds == list(range(12345, 12345 + 24))


# --------------------------------------------------------------------------- fit.json
def test_to_dict_is_the_documented_json():
    problem, ls = _fit()
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=1.5, mc_runs=0)
    d = res.to_dict()
    kf = d["parameters"]["Kf"]
    assert kf == {"unit": "V/m", "table": "plant", "start": 40.0, "bounds": [10.0, 100.0],
                  "estimate": res.estimate["Kf"], "std_error": res.std_error["Kf"],
                  "std_error_white_noise": res.std_error_white["Kf"], "std_error_hac": res.std_error_hac["Kf"],
                  "ci95": [res.ci_low["Kf"], res.ci_high["Kf"]], "at_bound": False,
                  # summarise alone: no model-error part (ehservo.identify.model_error adds it in fit)
                  "std_error_conditional": None, "ci95_conditional": None, "std_error_model": None}
    assert list(d["parameters"]) == ["Kf", "mt"]
    assert {k: v for k, v in d.items() if k != "parameters"} == {
        "data": "rig.csv", "records": ["rig.csv"], "block_seconds": 0.0, "validation_step_theta": {},
        "correlation": {"names": ["Kf", "mt"], "matrix": np.round(res.correlation, 6).tolist()},
        "flagged_pairs": [], "unidentifiable": [], "jacobian_condition": res.condition,
        "covariance": "newey-west", "hac_bandwidth_samples": res.hac_lag, "channel_sigma": {"y": 0.05},
        "fit_percent": res.fit_percent, "cost": ls.cost, "simulations": 11, "batched_calls": 3,
        "gwo_iterations": 0, "least_squares_evaluations": ls.nfev, "wall_time_s": 1.5,
        "simulation_time_s": 0.25, "success": True, "message": str(ls.message)}


def test_to_dict_marks_estimates_at_a_bound_and_flagged_pairs():
    import dataclasses

    problem, ls = _fit()
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0)
    at_low = dataclasses.replace(res, estimate={"Kf": 10.0 * (1 + 1e-8), "mt": 80.0 * (1 - 1e-8)},
                                 flagged_pairs=[("Kf", "mt", -0.99)])
    d = at_low.to_dict()
    assert d["parameters"]["Kf"]["at_bound"] is True and d["parameters"]["mt"]["at_bound"] is True
    assert d["flagged_pairs"] == [{"a": "Kf", "b": "mt", "corr": -0.99}]
    inside = dataclasses.replace(res, estimate={"Kf": 10.0 * (1 + 1e-5), "mt": 80.0 * (1 - 1e-5)})
    assert [inside.to_dict()["parameters"][n]["at_bound"] for n in ("Kf", "mt")] == [False, False]
    assert dataclasses.replace(res, data=None).to_dict()["data"] is None


def test_at_bound_is_relative_for_a_tiny_parameter():
    """Bug (issue 25): ``np.isclose``'s default ``atol=1e-8`` (SI) marked a leakage coefficient at its bound."""
    import dataclasses

    from ehservo.identify.parameters import FreeParameter

    problem, ls = _fit()
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0)
    tiny = [FreeParameter("Ctp", "plant", 5e-18, 1e-18, 2.5e-17, "m^3/s/Pa")]
    one = {"Ctp": 1e-19}
    inside = dataclasses.replace(res, free=tiny, estimate={"Ctp": 5e-18}, std_error=one, ci_low=one, ci_high=one)
    assert inside.to_dict()["parameters"]["Ctp"]["at_bound"] is False
    top = dataclasses.replace(inside, estimate={"Ctp": 2.5e-17 * (1 - 5e-7)})
    assert top.to_dict()["parameters"]["Ctp"]["at_bound"] is True


def test_bandwidth_does_not_depend_on_the_scale():
    rng = np.random.default_rng(8)
    x = np.convolve(rng.standard_normal(420), np.ones(20), "valid")[:400]
    assert unc._bandwidth(1e-4 * x) == unc._bandwidth(x) == _lag_by_hand(x) > 4


def test_fit_result_is_frozen_with_documented_defaults():
    import dataclasses

    problem, ls = _fit()
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.cost = 0.0
    required = {f.name: getattr(res, f.name) for f in dataclasses.fields(res)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    bare = unc.FitResult(**required)
    assert (bare.std_error_white, bare.hac_lag, bare.std_error_hac, bare.covariance) == ({}, 0, {}, "newey-west")
    assert (bare.experiment, bare.simulated, bare.data) == (None, {}, None)
    text = repr(res)
    assert "estimate=" in text and "experiment=" not in text and "simulated=" not in text and "data=" not in text


def test_noise_covariance_simulates_the_identified_plant(monkeypatch):
    import ehservo.identify.experiment as experiment

    n = 20
    seen = []
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["y"], plants_seen=seen))
    jac = np.random.default_rng(0).standard_normal((n, 2))
    unc.noise_covariance(_mc_problem(n), np.array([0.1, -0.2]), jac, np.zeros(n), n_runs=4)
    assert len(seen) == 5  # the clean run and 4 noisy ones, all of the plant at theta
    for plant in seen:
        assert plant.params.Kf == pytest.approx(40.0 * math.exp(0.1), rel=1e-12)
        assert plant.params.mt == pytest.approx(20.0 * math.exp(-0.2), rel=1e-12)


def test_flag_edges_singular_value_correlation_and_bound(monkeypatch):
    import dataclasses

    out, _ = unc._unidentifiable(_two_columns(8e-3), ["a", "b"])  # 8e-3 < 1e-2 of the largest: flagged
    assert len(out) == 1 and out[0].endswith("(relative singular value 8.0e-03)")
    problem, ls = _fit()
    monkeypatch.setattr(unc, "noise_covariance", lambda *a, **k: np.array([[1.0, 0.95], [0.95, 1.0]]))
    assert unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0).flagged_pairs == []  # not > 0.95
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0)
    near = dataclasses.replace(res, estimate={"Kf": 10.0 * (1 + 1.5e-6), "mt": 30.0})  # 1.5e-5 > 1e-6 * 10 (relative only)
    assert near.to_dict()["parameters"]["Kf"]["at_bound"] is False


# --------------------------------------------------------------------------- second mutation run (issue 25)
#: an integer series whose autocorrelation (direct sums) is exactly 0.1 at lag 4 and below it
#: first at lag 5: "first falls below 0.1" is strict, so the bandwidth is 2 x 5 = 10 (= N/4), not 2 x 4 = 8
#: (one of the few such series whose FFT autocorrelation also comes out at exactly 0.1: found by a search)
_ACF_EDGE = [0.0, 0.0, -2.0, -4.0, -2.0, -2.0, -2.0, -2.0, -2.0, -2.0, 0.0, 0.0, 0.0, 0.0, -2.0, -2.0, 0.0, 0.0,
             0.0, 0.0, -2.0, -2.0, -2.0, 0.0, 2.0, 4.0, 2.0, 2.0, 2.0, 0.0, -2.0, 0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 4.0,
             4.0, 4.0]


def test_bandwidth_at_an_autocorrelation_of_exactly_a_tenth():
    x = np.array(_ACF_EDGE)
    assert x.sum() == 0.0  # integer sums: exact in floating point
    sums = np.array([x[:x.size - lag] @ x[lag:] for lag in range(6)])
    assert sums[0] == 10 * sums[4] and np.all(10 * sums[:4] > sums[0]) and 10 * sums[5] < sums[0]
    assert unc._bandwidth(x) == 10  # the first lag strictly below 0.1 is 5


def test_singular_value_exactly_at_the_flag_is_not_flagged(monkeypatch):
    """"below 1e-2 of the largest": a relative singular value of exactly 1e-2 is seen (SVD injected)."""
    def svd(a, full_matrices=True):
        return np.eye(2), np.array([2.0, 0.02]), np.eye(2)

    monkeypatch.setattr(np.linalg, "svd", svd)
    assert unc._unidentifiable(np.eye(2), ["a", "b"]) == ([], 100.0)


def test_one_nonzero_singular_value_names_the_dead_direction_only():
    out, cond = unc._unidentifiable(np.array([[1.0, 0.0], [2.0, 0.0]]), ["a", "b"])
    assert out == ["b^1 (relative singular value 0.0e+00)"] and cond == math.inf


def test_one_monte_carlo_run_is_asked_for(monkeypatch):
    problem, ls = _fit()
    calls = []

    def fake(*a, **k):
        calls.append(k)
        return np.array([[1.0, 0.0], [0.0, 1.0]]) * 1e-2

    monkeypatch.setattr(unc, "noise_covariance", fake)
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=1)
    assert calls == [{"n_runs": 1}] and res.covariance == "max(newey-west, monte-carlo noise)"


def test_noise_covariance_white_level_of_a_pressure_channel_before_another(monkeypatch):
    """The white level of each pressure channel comes from that channel's residual slice alone."""
    import ehservo.identify.experiment as experiment

    n = 30
    problem = _mc_problem(n, channels=("pA", "pB"))  # sigma pA 0.1, pB 0.2
    monkeypatch.setattr(experiment, "simulate_experiment", _fake_simulation(n, ["pA", "pB"]))
    jac = np.random.default_rng(6).standard_normal((2 * n, 2))
    residual = np.concatenate([np.full(n, 1.0), np.full(n, 3.0)])  # pA 0.1 SI, pB 0.6 SI
    cov = unc.noise_covariance(problem, np.zeros(2), jac, residual, n_runs=4, seed=3)
    gen = np.random.default_rng(3)
    white, scores = {}, []
    for k in range(4):
        noise = np.random.default_rng(1000 + 3 + k)
        parts = []
        for c, sigma, level in (("pA", 0.1, 0.1), ("pB", 0.2, 0.6)):
            d = -noise.standard_normal((1, n))[0] * 0.01
            white.setdefault(c, math.sqrt(level**2 - np.mean(d**2)))
            parts.append((d - white[c] * gen.standard_normal(n)) / sigma)
        scores.append(jac.T @ np.concatenate(parts))
    g = np.array(scores)
    inv = np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(cov, inv @ (g.T @ g / 4) @ inv, rtol=1e-10)


def test_to_dict_records_conditional_and_model_parts_and_the_high_bound():
    import dataclasses

    class _Record:
        def __init__(self, source):
            self.source = source

    problem, ls = _fit()
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=0)
    full = dataclasses.replace(res, records=[_Record("a.csv"), _Record("b.csv")],
                               std_error_conditional={"Kf": 0.5}, ci_conditional={"Kf": (39.0, 41.0)},
                               std_error_model={"Kf": 0.25}, block_seconds=0.5,
                               validation_step={"Kf": 0.01},
                               estimate={"Kf": 40.0, "mt": 80.0 * (1 - 1.5e-6)})
    d = full.to_dict()
    assert d["records"] == ["a.csv", "b.csv"] and d["block_seconds"] == 0.5
    assert d["validation_step_theta"] == {"Kf": 0.01}
    kf, mt = d["parameters"]["Kf"], d["parameters"]["mt"]
    assert (kf["std_error_conditional"], kf["ci95_conditional"], kf["std_error_model"]) == (0.5, [39.0, 41.0], 0.25)
    assert (mt["std_error_conditional"], mt["ci95_conditional"], mt["std_error_model"]) == (None, None, None)
    # 80 (1 - 1.5e-6) is 1.2e-4 from the upper bound: more than 1e-8 + 1e-6 * 80 = 8.001e-5
    assert mt["at_bound"] is False
    assert "records=" not in repr(full)


def test_an_exponent_of_exactly_0_05_is_dropped(monkeypatch):
    """Exponents "> 0.05" are printed: with the weak direction (1, 0.05) injected only a^1 remains."""
    def svd(a, full_matrices=True):
        return np.eye(2), np.array([1.0, 1e-3]), np.array([[0.0, 1.0], [1.0, 0.05]])

    monkeypatch.setattr(np.linalg, "svd", svd)
    out, cond = unc._unidentifiable(np.eye(2), ["a", "b"])
    assert out == ["a^1 (relative singular value 1.0e-03)"] and cond == pytest.approx(1e3)


def test_condition_number_of_three_columns_is_numpys():
    jac = np.random.default_rng(2).standard_normal((30, 3)) * np.array([1.0, 10.0, 0.1])
    jac[:, 2] += 0.3 * jac[:, 0] / 1.0  # three distinct singular values
    normalised = jac / np.linalg.norm(jac, axis=0)
    out, cond = unc._unidentifiable(jac, ["a", "b", "c"])
    sv = np.linalg.svd(normalised, compute_uv=False)
    assert out == [] and sv[1] != sv[2]
    assert cond == pytest.approx(np.linalg.cond(normalised), rel=1e-12)


def test_an_infinite_correlation_of_a_zero_variance_is_zero(monkeypatch):
    """A positive covariance next to a zero standard deviation divides to +inf: reported as 0 too."""
    problem, ls = _fit()
    monkeypatch.setattr(unc, "noise_covariance", lambda *a, **k: np.array([[-1.0, 1e-7], [1e-7, 1e-6]]))
    res = unc.summarise(problem, ls, ls.jac, gwo_result=None, wall_time=0.0, mc_runs=24)
    np.testing.assert_array_equal(res.correlation, [[0.0, 0.0], [0.0, 1.0]])
    assert res.flagged_pairs == []
