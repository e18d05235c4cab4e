"""Uncertainty of the estimates and the result object of a fit.

At the optimum ``theta*`` (``theta = log(p / p_start)``) with the scaled
residual ``e`` (m values) and its Jacobian ``J`` (m x n)::

    s^2       = ||e||^2 / (m - n)
    Cov_white = s^2 (J^T J)^-1                      (white residuals)
    Cov_hac   = (J^T J)^-1 S (J^T J)^-1             (Newey-West, used)
    S         = sum_{|l| <= L} (1 - |l|/(L+1)) sum_k g_k g_(k-l)^T,  g_k = sum_c J_ck e_ck

An output-error residual is not white (the closed loop filters the sensor
noise, and model error is smooth), so the white-noise covariance
understates the spread of the estimates; the heteroscedasticity- and
autocorrelation-consistent (HAC) sandwich with Bartlett weights does not
assume whiteness. Its bandwidth ``L`` is twice the lag at which the
autocorrelation of the summed scaled residual first falls below 0.1 (at least
4, at most N/4). Standard errors of ``p`` are ``p * se(theta)`` (delta
method); the 95 % interval is ``p exp(+/- 1.96 se(theta))`` (log-normal, so
it stays positive).

In closed loop the sensor noise also drives the loop: the logged command
carries it, the noiseless simulation does not, and the difference reaches
the pressures and the position as a coloured, parameter-correlated error.
A Monte Carlo sandwich measures it: the identified model is run ``K`` times
(default 24) with the rig's DAQ noise (fresh seeds), and its measured
channels (plus white measurement noise of the level left in the pressure
residuals) give residual samples ``d_k`` at the optimum::

    Cov_mc = (J^T J)^-1 [ mean_k (J^T d_k)(J^T d_k)^T ] (J^T J)^-1

the spread of the linearised Gauss-Newton step ``(J^T J)^-1 J^T e`` under
that noise. Each standard error is the larger of the HAC and the Monte Carlo
one; the correlations are those of the Monte Carlo covariance when it ran.

Identifiability: pairs with ``|corr| > 0.95`` are flagged, and the right
singular vectors of the column-normalised ``J`` whose singular value is below
``1e-2`` of the largest are reported as combinations the data do not see
(``beta_e^0.71 Vt^0.71``: raising both by the same factor changes nothing,
only ``beta_e / Vt`` is seen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ehservo.identify.parameters import FreeParameter, apply_values
from ehservo.model.base import Plant

__all__ = ["FitResult", "summarise", "hac_covariance", "CORR_FLAG", "SINGULAR_FLAG"]

#: correlation magnitude above which a pair is flagged
CORR_FLAG = 0.95
#: relative singular value below which a direction counts as not identifiable
SINGULAR_FLAG = 1e-2
_Z95 = 1.959963984540054


@dataclass(frozen=True)
class FitResult:
    """Result of ``ehservo.identify.fit``.

    Attributes
    ----------
    plant : Plant
        The start plant with the estimates in place (``write_params`` writes it).
    free : list of FreeParameter
        The free parameters (start values and bounds).
    estimate, std_error, ci_low, ci_high : dict
        Per parameter name, SI.
    correlation : ndarray (n, n)
        Parameter correlation matrix (of ``theta``).
    flagged_pairs : list of (str, str, float)
        Pairs with ``|corr| > CORR_FLAG``.
    unidentifiable : list of str
        Combinations the data do not determine (see the module docstring).
    condition : float
        Condition number of the column-normalised Jacobian.
    sigma : dict
        Channel scale [SI] of each residual channel.
    fit_percent : dict
        NRMSE fit [%] of every channel on the estimation data.
    cost : float
        ``0.5 ||scaled residual||^2`` at the optimum.
    nsim, nbatch : int
        Simulations run and batched calls they took.
    nit_global, nfev_local : int
        Grey Wolf iterations and ``least_squares`` residual evaluations.
    wall_time, sim_time : float
        Total time and time spent inside ``simulate_batch`` [s].
    success : bool
    message : str
    """

    plant: Plant
    free: list[FreeParameter]
    estimate: dict[str, float]
    std_error: dict[str, float]
    ci_low: dict[str, float]
    ci_high: dict[str, float]
    correlation: np.ndarray
    flagged_pairs: list[tuple[str, str, float]]
    unidentifiable: list[str]
    condition: float
    sigma: dict[str, float]
    fit_percent: dict[str, float]
    cost: float
    nsim: int
    nbatch: int
    nit_global: int
    nfev_local: int
    wall_time: float
    sim_time: float
    success: bool
    message: str
    std_error_white: dict[str, float] = field(default_factory=dict)
    hac_lag: int = 0
    std_error_hac: dict[str, float] = field(default_factory=dict)
    covariance: str = "newey-west"
    experiment: Any = field(default=None, repr=False)
    simulated: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    data: Any = field(default=None, repr=False)
    #: noise-only (conditional on the model) standard errors and 95 % intervals
    std_error_conditional: dict[str, float] = field(default_factory=dict)
    ci_conditional: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: the model-error part of the standard error (``ehservo.identify.model_error``)
    std_error_model: dict[str, float] = field(default_factory=dict)
    block_seconds: float = 0.0
    validation_step: dict[str, float] = field(default_factory=dict)
    #: every estimation record (``data`` is the first)
    records: list = field(default_factory=list, repr=False)

    @property
    def names(self) -> list[str]:
        """Free parameter names in order."""
        return [p.name for p in self.free]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (``fit.json``)."""
        params = {}
        for p in self.free:
            params[p.name] = {
                "unit": p.unit, "table": p.table, "start": p.start, "bounds": [p.low, p.high],
                "estimate": self.estimate[p.name], "std_error": self.std_error[p.name],
                "std_error_white_noise": self.std_error_white.get(p.name),
                "std_error_hac": self.std_error_hac.get(p.name),
                "ci95": [self.ci_low[p.name], self.ci_high[p.name]],
                "std_error_conditional": self.std_error_conditional.get(p.name),
                "ci95_conditional": list(self.ci_conditional[p.name]) if p.name in self.ci_conditional else None,
                "std_error_model": self.std_error_model.get(p.name),
                # relative only: numpy's default atol (1e-8, SI) would put a leakage coefficient at its bounds
                "at_bound": bool(np.isclose(self.estimate[p.name], p.low, rtol=1e-6, atol=0.0)
                                 or np.isclose(self.estimate[p.name], p.high, rtol=1e-6, atol=0.0)),
            }
        return {
            "data": getattr(self.data, "source", None),
            "records": [getattr(d, "source", None) for d in self.records] or [getattr(self.data, "source", None)],
            "block_seconds": self.block_seconds,
            "validation_step_theta": self.validation_step,
            "parameters": params,
            "correlation": {"names": self.names, "matrix": np.round(self.correlation, 6).tolist()},
            "flagged_pairs": [{"a": a, "b": b, "corr": c} for a, b, c in self.flagged_pairs],
            "unidentifiable": self.unidentifiable,
            "jacobian_condition": self.condition,
            "covariance": self.covariance,
            "hac_bandwidth_samples": self.hac_lag,
            "channel_sigma": self.sigma,
            "fit_percent": self.fit_percent,
            "cost": self.cost,
            "simulations": self.nsim,
            "batched_calls": self.nbatch,
            "gwo_iterations": self.nit_global,
            "least_squares_evaluations": self.nfev_local,
            "wall_time_s": self.wall_time,
            "simulation_time_s": self.sim_time,
            "success": self.success,
            "message": self.message,
        }


def _bandwidth(e_sum: np.ndarray) -> int:
    """Twice the first lag where the autocorrelation of ``e_sum`` drops below 0.1."""
    n = e_sum.size
    x = e_sum - e_sum.mean()
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n]
    if acf[0] <= 0:
        return 4
    acf = acf / acf[0]
    below = np.flatnonzero(acf < 0.1)
    lag = int(below[0]) if below.size else n
    return int(min(max(2 * lag, 4), n // 4))


def hac_covariance(jac: np.ndarray, res: np.ndarray, n_samples: int) -> tuple[np.ndarray, int]:
    """Newey-West covariance of ``theta`` for residuals stacked channel-wise (see module docstring)."""
    m, k = jac.shape
    n_ch = m // n_samples
    jr = (jac * res[:, None]).reshape(n_ch, n_samples, k).sum(axis=0)  # g_k, shape (N, n)
    lag = _bandwidth(res.reshape(n_ch, n_samples).sum(axis=0))
    spec = np.fft.rfft(jr, 2 * n_samples, axis=0)
    cross = np.fft.irfft(spec[:, :, None] * np.conj(spec[:, None, :]), axis=0)  # (2N, n, n)
    s_mat = cross[0].copy()
    for lag_i in range(1, lag + 1):
        w = 1.0 - lag_i / (lag + 1.0)
        gamma = cross[lag_i]  # sum_k g_(k+l) g_k^T
        s_mat += w * (gamma + gamma.T)
    inv = np.linalg.pinv(jac.T @ jac)
    cov = inv @ s_mat @ inv
    return 0.5 * (cov + cov.T), lag


def noise_covariance(problem, theta: np.ndarray, jac: np.ndarray, residual: np.ndarray, *,
                     n_runs: int = 24, seed: int = 12345) -> np.ndarray | None:
    """Monte Carlo sandwich covariance of ``theta`` under the rig's noise (module docstring).

    None when the DAQ has no noise (nothing to propagate).
    """
    from ehservo.identify.experiment import simulate_experiment

    experiment, data = problem.experiment, problem.data
    daq = experiment.rig_daq()
    if daq.noise_rms == 0.0:
        return None
    plant = apply_values(experiment.plant, problem.free, problem.values(theta))
    clean, failed = simulate_experiment(experiment, data, [plant], problem.channels)
    if failed[0]:
        return None
    n = data.n
    gen = np.random.default_rng(seed)
    scores = []
    white: dict[str, float] = {}
    for k in range(n_runs):
        noisy, bad = simulate_experiment(experiment, data, [plant], problem.channels, noisy=True,
                                         rng=seed + k)
        if bad[0]:
            continue
        parts = []
        for i, c in enumerate(problem.channels):
            d = clean[c][0] - noisy[c][0]
            if c != "y":
                if c not in white:
                    res_c = residual[i * n:(i + 1) * n] * problem.sigma[c]
                    white[c] = math.sqrt(max(float(np.mean(res_c**2) - np.mean(d**2)), 0.0))
                d = d - white[c] * gen.standard_normal(n)
            parts.append(d / problem.sigma[c])
        scores.append(jac.T @ np.concatenate(parts))
    if len(scores) < 4:
        return None
    g = np.array(scores)
    inv = np.linalg.pinv(jac.T @ jac)
    cov = inv @ (g.T @ g / len(scores)) @ inv
    return 0.5 * (cov + cov.T)


def _unidentifiable(jac: np.ndarray, names: list[str]) -> tuple[list[str], float]:
    norms = np.linalg.norm(jac, axis=0)
    norms[norms == 0] = 1.0
    _, sv, vt = np.linalg.svd(jac / norms, full_matrices=False)
    out = []
    if sv[0] == 0:
        return [" ".join(names)], math.inf
    for s, v in zip(sv, vt):
        if s / sv[0] < SINGULAR_FLAG:
            v = v / norms  # back to theta: the direction along which the residual does not change
            v = v / v[np.argmax(np.abs(v))]  # largest exponent +1
            terms = [f"{n}^{c:.2g}" for n, c in zip(names, v) if abs(c) > 0.05]
            out.append(" ".join(terms) + f" (relative singular value {s / sv[0]:.1e})")
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    return out, cond


def summarise(problem, ls, jac: np.ndarray, *, gwo_result, wall_time: float,
              mc_runs: int = 24) -> FitResult:
    """Build the ``FitResult`` of a finished fit (internal to ``fit``)."""
    from ehservo.identify.experiment import fit_percent

    free = problem.free
    names = [p.name for p in free]
    theta = ls.x
    values = problem.values(theta)
    res = ls.fun
    m, k = jac.shape
    dof = max(m - k, 1)
    s2 = float(res @ res) / dof
    cov_white = s2 * np.linalg.pinv(jac.T @ jac)
    cov, lag = hac_covariance(jac, res, problem.data.n)
    cov_mc = noise_covariance(problem, theta, jac, res, n_runs=mc_runs) if mc_runs > 0 else None
    se_theta = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se_hac = se_theta.copy()
    if cov_mc is not None:
        se_mc = np.sqrt(np.maximum(np.diag(cov_mc), 0.0))
        se_theta = np.maximum(se_theta, se_mc)
        cov = cov_mc
    se_white = np.sqrt(np.maximum(np.diag(cov_white), 0.0))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr = np.nan_to_num(corr, nan=0.0, posinf=0.0, neginf=0.0)  # a zero (or rounded-negative) variance: 0
    flagged = [(names[i], names[j], float(corr[i, j])) for i in range(k) for j in range(i + 1, k)
               if abs(corr[i, j]) > CORR_FLAG]
    unident, cond = _unidentifiable(jac, names)
    out, failed = problem.simulate(theta[None, :])
    simulated = {c: out[c][0] for c in problem.channels}
    fits = {c: fit_percent(problem.measured(c), simulated[c]) for c in problem.channels}
    plant = apply_values(problem.experiment.plant, free, values)
    return FitResult(
        plant=plant, free=list(free),
        estimate=dict(zip(names, values.tolist())),
        std_error=dict(zip(names, (values * se_theta).tolist())),
        ci_low=dict(zip(names, (values * np.exp(-_Z95 * se_theta)).tolist())),
        ci_high=dict(zip(names, (values * np.exp(_Z95 * se_theta)).tolist())),
        correlation=corr, flagged_pairs=flagged, unidentifiable=unident, condition=cond,
        sigma=dict(problem.sigma), fit_percent=fits, cost=float(ls.cost),
        nsim=problem.nsim, nbatch=problem.ncall,
        nit_global=int(gwo_result.nit) if gwo_result is not None else 0,
        nfev_local=int(ls.nfev), wall_time=wall_time, sim_time=problem.sim_time,
        success=bool(ls.success) and not bool(failed[0]), message=str(ls.message),
        std_error_white=dict(zip(names, (values * se_white).tolist())), hac_lag=lag,
        std_error_hac=dict(zip(names, (values * se_hac).tolist())),
        covariance="max(newey-west, monte-carlo noise)" if cov_mc is not None else "newey-west",
        experiment=problem.experiment, simulated=simulated, data=problem.data,
    )
