"""Is the identified model adequate? Residual tests, channel fits, rest pressures.

The residual tests are those of Ljung, *System Identification: Theory for the User*,
2nd ed. (1999), section 16.6, with ``eps`` the output-error residual (measured minus
simulated position) of a record of ``N`` samples and sample covariances
``R_eps(tau) = 1/N sum_t eps(t) eps(t - tau)`` (means removed):

* **whiteness** (Ljung eq. 16.59-16.60)::

      zeta_w = N / R_eps(0)^2 sum_{tau=1}^{M} R_eps(tau)^2  ~  chi^2(M)

  with the 99 % band ``+/- 2.576 / sqrt(N)`` on the normalised autocorrelation;
* **independence of the input** (Ljung eq. 16.61-16.64): with ``phi(t) = [u(t -
  tau_1), ..., u(t - tau_M)]`` and ``R_hat = 1/N sum_t eps(t) phi(t)``::

      zeta_i = N R_hat^T P^-1 R_hat  ~  chi^2(M),
      P_jk   = sum_kappa R_eps(kappa) R_u(kappa + tau_k - tau_j)

  (``P`` the asymptotic covariance of ``sqrt(N) R_hat`` for a residual independent of
  ``u``, coloured or not; the sum is truncated at ``|kappa| <= K`` with Bartlett
  weights, which keeps it positive semi-definite), and the 99 % band ``+/- 2.576
  sqrt(P_jj / N)`` on each cross-covariance.

The "input" is what drives the simulation from outside: the reference ``r`` for
closed-loop data (the logged command carries the sensor noise through the feedback,
so it is correlated with the residual even for the true model), the command ``u``
in open loop. An output-error model does not model the noise (its noise model is
1), so its residual need not be white: the whiteness test is reported, the
independence test decides (Ljung 16.6: "for output-error models ... the residuals
should be independent of past inputs"). A structure error that the input drives,
such as a dead band the model lacks, leaves a residual correlated with the input.

The verdict ``adequate`` is false when, on any record (estimation or validation):

* the position residual fails the independence test at 1 % (``zeta_i`` above the
  99 % quantile of ``chi^2(M)``), or
* the measured rest pressures (mean of the leading samples at rest, at least
  ``REST_SAMPLES`` of them, else not checked) differ from the model's by more than
  ``REST_TOLERANCE`` of ``Ps``, or lie outside ``[0, Ps]``.

A pressure channel that fits below ``PRESSURE_WARN`` % while the position fits
above ``POSITION_GOOD`` % is a warning (a model can fit the position with wrong
force balance: the issue's "absurd" fit).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.stats import chi2

from ehservo.identify.data import Dataset

__all__ = ["ResidualTest", "whiteness_test", "independence_test", "RecordCheck", "Adequacy", "assess",
           "covariances", "Z99", "REST_TOLERANCE"]

#: two-sided 99 % quantile of the standard normal distribution
Z99 = 2.5758293035489004
#: lags of the whiteness test (Ljung's and MATLAB resid's default)
WHITENESS_LAGS = 25
#: lags of the independence test: 0 .. 0.5 s in 21 steps
INDEPENDENCE_SPAN = 0.5
INDEPENDENCE_LAGS = 21
#: allowed difference of measured and modelled rest pressure, as a fraction of Ps
REST_TOLERANCE = 0.05
#: fewest leading samples at rest for the rest-pressure check
REST_SAMPLES = 5
PRESSURE_WARN = 50.0
POSITION_GOOD = 90.0
ALPHA = 0.01


@dataclass(frozen=True)
class ResidualTest:
    """One chi-square residual test.

    Attributes
    ----------
    name : str
        ``"whiteness"`` or ``"independence"``.
    statistic, threshold : float
        ``zeta`` and the ``1 - alpha`` quantile of ``chi^2(dof)``.
    dof : int
    p_value : float
    lags : list of int
        The lags tested [samples].
    values, band : list of float
        Normalised auto- (whiteness) or raw cross-covariances (independence), and
        their 99 % half-band per lag.
    outside : int
        Lags whose value lies outside the band.
    """

    name: str
    statistic: float
    threshold: float
    dof: int
    p_value: float
    lags: list[int]
    values: list[float]
    band: list[float]
    outside: int

    @property
    def passed(self) -> bool:
        """True when ``statistic <= threshold``."""
        return bool(self.statistic <= self.threshold)

    @property
    def ratio(self) -> float:
        """``statistic / threshold``: by how much the test fails (> 1) or passes."""
        return self.statistic / self.threshold if self.threshold > 0 else math.inf


def covariances(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``R_ab(tau) = 1/N sum_t a(t) b(t - tau)`` for ``tau = -max_lag .. max_lag`` (means removed).

    Index ``max_lag + tau`` of the result holds lag ``tau``.
    """
    a = np.asarray(a, dtype=np.float64) - np.mean(a)
    b = np.asarray(b, dtype=np.float64) - np.mean(b)
    n = a.size
    size = 1 << int(math.ceil(math.log2(2 * n)))
    fa, fb = np.fft.rfft(a, size), np.fft.rfft(b, size)
    full = np.fft.irfft(fa * np.conj(fb), size) / n  # lag tau at index tau mod size
    lags = np.arange(-max_lag, max_lag + 1)
    return full[lags % size]


def whiteness_test(eps: np.ndarray, lags: int = WHITENESS_LAGS, alpha: float = ALPHA) -> ResidualTest:
    """Ljung's whiteness test of ``eps`` over lags ``1 .. lags`` (module docstring)."""
    eps = np.asarray(eps, dtype=np.float64)
    n = eps.size
    if n <= lags + 1:
        raise ValueError(f"eps: {n} samples, need more than {lags + 1}")
    r = covariances(eps, eps, lags)[lags:]
    if r[0] <= 0.0:
        raise ValueError("eps: zero residual; the tests need a residual")
    rho = r[1:] / r[0]
    zeta = float(n * np.sum(rho**2))
    band = Z99 / math.sqrt(n)
    return ResidualTest("whiteness", zeta, float(chi2.ppf(1 - alpha, lags)), lags, float(chi2.sf(zeta, lags)),
                        list(range(1, lags + 1)), rho.tolist(), [band] * lags, int(np.sum(np.abs(rho) > band)))


def independence_test(eps: np.ndarray, u: np.ndarray, lags: Sequence[int], *, window: int | None = None,
                      alpha: float = ALPHA) -> ResidualTest:
    """Ljung's test that ``eps`` is independent of the input ``u`` at ``lags`` (module docstring).

    ``window`` is the truncation ``K`` of the sum defining ``P`` (default
    ``N // 10``), weighted by the Bartlett window ``1 - |kappa| / (K + 1)``.
    """
    eps = np.asarray(eps, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    n = eps.size
    lags = [int(v) for v in lags]
    if u.size != n:
        raise ValueError(f"u: {u.size} samples, eps has {n}")
    if not lags or min(lags) < 0 or max(lags) >= n // 2:
        raise ValueError(f"lags: need 0 <= lag < N/2 (got {lags[:3]}...)")
    k_win = int(window if window is not None else max(n // 10, 1))
    span = max(lags) - min(lags)
    r_eps = covariances(eps, eps, k_win)
    r_u = covariances(u, u, k_win + span)
    r_eu = covariances(eps, u, max(lags))
    r_hat = np.array([r_eu[max(lags) + tau] for tau in lags])
    kappa = np.arange(-k_win, k_win + 1)
    w = 1.0 - np.abs(kappa) / (k_win + 1.0)
    m = len(lags)
    p_mat = np.empty((m, m))
    for j in range(m):
        for k in range(m):
            shift = lags[k] - lags[j]
            p_mat[j, k] = float(np.sum(w * r_eps * r_u[k_win + span + kappa + shift]))
    p_mat = 0.5 * (p_mat + p_mat.T)
    zeta = float(n * r_hat @ np.linalg.pinv(p_mat, rcond=1e-10) @ r_hat)
    band = Z99 * np.sqrt(np.maximum(np.diag(p_mat), 0.0) / n)
    return ResidualTest("independence", zeta, float(chi2.ppf(1 - alpha, m)), m, float(chi2.sf(zeta, m)),
                        lags, r_hat.tolist(), band.tolist(), int(np.sum(np.abs(r_hat) > band)))


@dataclass(frozen=True)
class RecordCheck:
    """The diagnostics of one record."""

    source: str
    role: str
    fit_percent: dict[str, float]
    whiteness: ResidualTest
    independence: ResidualTest
    rest_measured: dict[str, float]
    rest_model: float
    supply_pressure: float
    samples: int = 0
    mse: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for name in ("whiteness", "independence"):
            test = getattr(self, name)
            out[name] = {**asdict(test), "passed": test.passed, "ratio": test.ratio}
        return out


@dataclass(frozen=True)
class Adequacy:
    """The verdict over every record, with the failing tests and by how much."""

    adequate: bool
    failures: list[str]
    warnings: list[str]
    records: list[RecordCheck]

    def to_dict(self) -> dict[str, Any]:
        return {"adequate": self.adequate, "failures": self.failures, "warnings": self.warnings,
                "records": [r.to_dict() for r in self.records]}

    def verdict(self) -> str:
        """One terminal line."""
        if self.adequate:
            worst = max(r.independence.ratio for r in self.records)
            return (f"verdict: adequate (residuals independent of the input on {len(self.records)} record(s), "
                    f"worst statistic {worst:.2f} of its 1 % threshold; rest pressures match)")
        return "verdict: NOT adequate: " + "; ".join(self.failures) + " (intervals are conditional on the model)"


def _input_of(experiment, data: Dataset) -> np.ndarray:
    return data.r if experiment.closed_loop and data.r is not None else data.u


def check_record(result, data: Dataset, role: str) -> RecordCheck:
    """Diagnostics of ``result``'s model on ``data`` (``role``: ``"estimation"`` or ``"validation"``)."""
    from ehservo.identify.experiment import fit_percent, simulate_experiment

    experiment = result.experiment
    channels = [c for c in result.fit_percent if c == "y" or c in data.channels]
    out, failed = simulate_experiment(experiment, data, [result.plant], channels)
    fits, mse = {}, {}
    for c in channels:
        measured = data.y if c == "y" else data.channels[c]
        fits[c] = -math.inf if failed[0] else fit_percent(measured, out[c][0])
        mse[c] = math.inf if failed[0] else float(np.mean((out[c][0] - measured) ** 2))
    if failed[0]:
        eps = data.y - np.mean(data.y)
    else:
        eps = data.y - out["y"][0]
    ts = data.ts
    step = max(int(round(INDEPENDENCE_SPAN / ts / (INDEPENDENCE_LAGS - 1))), 1)
    lags = [j * step for j in range(INDEPENDENCE_LAGS) if j * step < data.n // 2]
    white = whiteness_test(eps)
    indep = independence_test(eps, _input_of(experiment, data), lags)
    plant = result.plant
    ps = plant.params.Ps
    n0 = _rest_samples(data)
    # at least REST_SAMPLES leading samples at rest, or the record did not start at rest: no check
    rest = ({c: float(np.mean(data.channels[c][:n0])) for c in ("P1", "P2") if c in data.channels}
            if n0 >= REST_SAMPLES else {})
    p0 = float(plant.initial_state(float(np.clip(data.y[0], -plant.params.stroke, plant.params.stroke)))[2]) \
        if hasattr(plant, "rest_pressure") else math.nan
    warnings, failures = [], []
    name = f"{role} {data.source}"
    if failed[0]:
        failures.append(f"{name}: the identified model fails on this record")
    if not indep.passed:
        failures.append(f"{name}: position residual correlated with the input (independence statistic "
                        f"{indep.statistic:.1f} > {indep.threshold:.1f}, x{indep.ratio:.1f}; "
                        f"{indep.outside} of {indep.dof} lags outside the 99 % band)")
    for c, value in rest.items():
        if value < -REST_TOLERANCE * ps or value > (1 + REST_TOLERANCE) * ps:
            failures.append(f"{name}: rest {c} {value:.4g} Pa outside [0, Ps = {ps:.4g} Pa]: wrong Ps?")
        elif math.isfinite(p0) and abs(value - p0) > REST_TOLERANCE * ps:
            failures.append(f"{name}: rest {c} {value:.4g} Pa, the model's {p0:.4g} Pa (differs by "
                            f"{100 * abs(value - p0) / ps:.1f} % of Ps; allowed {100 * REST_TOLERANCE:.0f} %): "
                            "check Ps, Kc and the leakage")
    y_fit = fits.get("y", -math.inf)
    for c in ("P1", "P2"):
        if c in fits and y_fit > POSITION_GOOD and fits[c] < PRESSURE_WARN:
            warnings.append(f"{name}: {c} fits {fits[c]:.1f} % while the position fits {y_fit:.1f} %: "
                            "the force balance may be wrong (mass, friction, supply)")
    if not white.passed:
        warnings.append(f"{name}: position residual not white (statistic {white.statistic:.0f} > "
                        f"{white.threshold:.1f}); expected for an output-error fit, its colour widens the "
                        "intervals")
    return RecordCheck(data.source, role, fits, white, indep, rest, p0, ps, data.n, mse, warnings, failures)


def _rest_samples(data: Dataset) -> int:
    """The leading samples at rest: while ``r`` stays within 1 um of its start (at most 50)."""
    if data.r is None:
        moved = np.flatnonzero(np.abs(data.u[:50] - data.u[0]) > 1e-9)
    else:
        moved = np.flatnonzero(np.abs(data.r[:50] - data.r[0]) > 1e-6)
    return max(int(moved[0]) if moved.size else min(50, data.n), 1)


def assess(result, records: Sequence[Dataset], validation: Dataset | None = None) -> Adequacy:
    """The diagnostics of every estimation record and the validation record; the verdict."""
    checks = [check_record(result, d, "estimation") for d in records]
    if validation is not None:
        checks.append(check_record(result, validation, "validation"))
    failures = [f for c in checks for f in c.failures]
    warnings = [w for c in checks for w in c.warnings]
    return Adequacy(not failures, failures, warnings, checks)
