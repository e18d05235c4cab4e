"""Gray-box output-error fit of the cylinder model to one experiment.

The model is the compiled simulator: for open-loop data the plant is driven
by the logged command ``u`` (``OpenLoop``), for closed-loop data the loop is
closed with the controller that ran and the logged reference ``r``, through
the rig's computation delay but without sensor noise and converters (both
are in the data). The free parameters ``p`` enter as ``theta = log(p /
p_start)`` (every parameter is positive and known to tens of percent, so a
step in ``theta`` is a relative change). The residual stacks, per logged
channel c (position, and the pressures when logged), ``(sim_c - data_c) /
sigma_c``, sigma_c the channel's noise level. Steps:

1. global start: a short Grey Wolf search (``ehservo.optimize.gwo``) of the
   cost in the log box, one batched simulation per iteration, the start
   point among the first wolves;
2. channel scales ``sigma_c`` re-estimated from the residuals at the best
   wolf (so that a channel counts by how well the model can fit it);
3. ``scipy.optimize.least_squares`` (trust-region reflective, bounds) from
   there. Every residual evaluation is one ``simulate_batch`` call of the
   nominal plant and one forward-perturbed plant per free parameter, which
   gives the residual and the forward-difference Jacobian at once; the
   Jacobian callable returns the cached one.

``ehservo.identify.uncertainty`` turns the Jacobian at the optimum into
standard errors, intervals and correlations.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from ehservo.identify.data import Dataset, require_samples
from ehservo.identify.experiment import Experiment, fit_percent, simulate_experiment
from ehservo.identify.parameters import FreeParameter, apply_values, free_parameters
from ehservo.model.base import Plant
from ehservo.optimize import gwo

__all__ = ["Experiment", "FitProgress", "fit", "simulate_experiment", "fit_percent"]

#: scaled residual given to every sample of a failed (non-finite) simulation
_FAILED = 1e3
#: forward-difference step in theta = log(p / p_start)
DIFF_STEP = 1e-4


@dataclass
class FitProgress:
    """What a progress callback receives: stage, simulations so far, best cost."""

    stage: str
    nsim: int
    cost: float


@dataclass
class _Problem:
    """The residual of one fit on the compiled simulator (internal, mutable counters)."""

    experiment: Experiment
    data: Dataset
    free: list[FreeParameter]
    channels: list[str]
    sigma: dict[str, float]
    callback: Callable[[FitProgress], Any] | None = None
    stage: str = "start"
    nsim: int = 0
    ncall: int = 0
    sim_time: float = 0.0
    best: float = math.inf
    _cache: dict = field(default_factory=dict)

    @property
    def start(self) -> np.ndarray:
        return np.array([p.start for p in self.free])

    @property
    def offset(self) -> np.ndarray:
        return np.array([p.offset for p in self.free])

    def values(self, theta: np.ndarray) -> np.ndarray:
        """``(p_start + offset) exp(theta) - offset`` (offset 0: ``p_start exp(theta)``)."""
        off = self.offset
        return (self.start + off) * np.exp(theta) - off

    def plants(self, thetas: np.ndarray) -> tuple[list[Plant], np.ndarray]:
        """Plants at ``thetas``; rows whose values are invalid get the start plant and a fail flag."""
        plants, bad = [], np.zeros(len(thetas), dtype=bool)
        for i, theta in enumerate(thetas):
            try:
                plants.append(apply_values(self.experiment.plant, self.free, self.values(theta)))
            except ValueError:
                plants.append(self.experiment.plant)
                bad[i] = True
        return plants, bad

    def simulate(self, thetas: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        plants, bad = self.plants(np.atleast_2d(thetas))
        t0 = time.perf_counter()
        out, failed = simulate_experiment(self.experiment, self.data, plants, self.channels)
        self.sim_time += time.perf_counter() - t0
        self.nsim += len(plants)
        self.ncall += 1
        return out, failed | bad

    def measured(self, channel: str) -> np.ndarray:
        return self.data.y if channel == "y" else self.data.channels[channel]

    def residuals(self, out: dict[str, np.ndarray], failed: np.ndarray) -> np.ndarray:
        """Scaled residuals, shape (B, channels * N)."""
        parts = [(out[c] - self.measured(c)[None, :]) / self.sigma[c] for c in self.channels]
        res = np.concatenate(parts, axis=1)
        res[failed] = _FAILED
        res[~np.isfinite(res)] = _FAILED
        return res

    def costs(self, thetas: np.ndarray) -> np.ndarray:
        """``0.5 ||residual||^2`` per row (GWO objective, vectorised)."""
        res = self.residuals(*self.simulate(thetas))
        cost = 0.5 * np.einsum("ij,ij->i", res, res)
        self._report(float(cost.min()))
        return cost

    def _report(self, cost: float) -> None:
        self.best = min(self.best, cost)
        if self.callback is not None:
            self.callback(FitProgress(self.stage, self.nsim, self.best))

    def steps(self, theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Signed forward-difference steps that stay inside the bounds."""
        h = np.full(theta.size, DIFF_STEP)
        return np.where(theta + h > upper, -h, h)

    def fun(self, theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Residual at ``theta``; the same batch gives the Jacobian (cached for ``jac``)."""
        h = self.steps(theta, lower, upper)
        thetas = np.vstack([theta, theta + np.diag(h)])
        res = self.residuals(*self.simulate(thetas))
        jac = (res[1:] - res[0][None, :]).T / h[None, :]
        self._cache = {"theta": theta.copy(), "jac": jac}
        self._report(0.5 * float(res[0] @ res[0]))
        return res[0]

    def jac(self, theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        cached = self._cache
        if not cached or not np.array_equal(cached["theta"], theta):
            self.fun(theta, lower, upper)
        return self._cache["jac"]

    def channel_rms(self, theta: np.ndarray) -> dict[str, float]:
        """Unscaled residual rms per channel at ``theta``."""
        out, failed = self.simulate(theta[None, :])
        if failed[0]:
            return {}
        return {c: float(np.sqrt(np.mean((out[c][0] - self.measured(c)) ** 2))) for c in self.channels}


class _Joint:
    """Several records, one parameter vector: residuals and Jacobians stacked (internal).

    Duck-types the parts of ``_Problem`` that the search uses (``costs``, ``fun``,
    ``jac``, ``channel_rms``, ``stage``, ``best``); ``parts`` are the records'
    problems, each on its current segment.
    """

    def __init__(self, parts: list[_Problem], full: list[Dataset],
                 callback: Callable[[FitProgress], Any] | None = None) -> None:
        self.parts = parts
        self.full = full
        self.callback = callback
        self.best = math.inf
        self._stage = "start"
        self._cache: dict = {}
        self.free = parts[0].free
        self.channels = parts[0].channels

    @property
    def stage(self) -> str:
        return self._stage

    @stage.setter
    def stage(self, value: str) -> None:
        self._stage = value
        for p in self.parts:
            p.stage = value

    @property
    def nsim(self) -> int:
        return sum(p.nsim for p in self.parts)

    @property
    def ncall(self) -> int:
        return sum(p.ncall for p in self.parts)

    @property
    def sim_time(self) -> float:
        return sum(p.sim_time for p in self.parts)

    def values(self, theta: np.ndarray) -> np.ndarray:
        return self.parts[0].values(theta)

    def set_length(self, length: float) -> None:
        """Each record cut to its first ``length`` seconds (the whole record when shorter)."""
        for p, d in zip(self.parts, self.full):
            p.data = d.segment(0.0, length) if length < d.duration * (1 - 1e-9) else d
            p._cache = {}
        self._cache = {}

    def _report(self, cost: float) -> None:
        self.best = min(self.best, cost)
        if self.callback is not None:
            self.callback(FitProgress(self.stage, self.nsim, self.best))

    def costs(self, thetas: np.ndarray) -> np.ndarray:
        total = 0.0
        for p in self.parts:
            res = p.residuals(*p.simulate(thetas))
            total = total + 0.5 * np.einsum("ij,ij->i", res, res)
        self._report(float(np.min(total)))
        return total

    def fun(self, theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        res = [p.fun(theta, lower, upper) for p in self.parts]
        self._cache = {"theta": theta.copy(), "jac": np.vstack([p._cache["jac"] for p in self.parts])}
        out = np.concatenate(res)
        self._report(0.5 * float(out @ out))
        return out

    def jac(self, theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        cached = self._cache
        if not cached or not np.array_equal(cached["theta"], theta):
            self.fun(theta, lower, upper)
        return self._cache["jac"]

    def channel_rms(self, theta: np.ndarray) -> dict[str, float]:
        """Residual rms per channel over all records (empty when a simulation failed)."""
        sums: dict[str, float] = {}
        count = 0
        for p in self.parts:
            rms = p.channel_rms(theta)
            if not rms:
                return {}
            for c, v in rms.items():
                sums[c] = sums.get(c, 0.0) + v * v * p.data.n
            count += p.data.n
        return {c: math.sqrt(v / count) for c, v in sums.items()}


def check_records(records: Sequence[Dataset]) -> None:
    """Estimation records must share the sampling period and the logged columns.

    Raises ``ValueError`` naming the first record that differs from the first one.
    """
    first = records[0]
    cols = sorted(first.channels) + (["r"] if first.r is not None else [])
    for d in records[1:]:
        if not math.isclose(d.ts, first.ts, rel_tol=1e-3):
            raise ValueError(f"estimation records: {d.source} is sampled every {d.ts:.6g} s, {first.source} every "
                             f"{first.ts:.6g} s; estimation records must share the sample rate")
        other = sorted(d.channels) + (["r"] if d.r is not None else [])
        if other != cols:
            raise ValueError(f"estimation records: {d.source} has columns {', '.join(['t', 'u', 'y'] + other)}, "
                             f"{first.source} has {', '.join(['t', 'u', 'y'] + cols)}; estimation records "
                             "must log the same columns")


def _initial_sigma(experiment: Experiment, data: Dataset, channels: Sequence[str]) -> dict[str, float]:
    from ehservo.identify.data import noise_floor

    sigma = {"y": experiment.position_noise() or max(noise_floor(data.y), 1e-9)}
    for c in channels:
        if c != "y":
            values = data.channels[c]
            sigma[c] = max(noise_floor(values), 1e-6 * max(float(np.ptp(values)), 1.0))
    return sigma


def _local(problem: _Problem, theta: np.ndarray, lower: np.ndarray, upper: np.ndarray, max_nfev: int,
           max_rounds: int):
    """Rounds of ``least_squares`` from ``theta`` while the estimate moves; the last result.

    A round ends when the trust region collapses; the next starts with a fresh one.
    """
    ls, nfev = None, 0
    for _ in range(max_rounds):
        new = least_squares(problem.fun, theta, jac=problem.jac, bounds=(lower, upper), method="trf",
                            x_scale=1.0, max_nfev=max(max_nfev - nfev, 1), args=(lower, upper),
                            xtol=1e-6, ftol=1e-8)
        nfev += new.nfev
        moved = ls is None or float(np.max(np.abs(new.x - ls.x))) > 1e-3
        ls, theta = new, new.x
        if not moved or nfev >= max_nfev:
            break
    ls.nfev = nfev
    return ls


def _best_start(problem: _Problem, lower: np.ndarray, upper: np.ndarray, *, global_start: str,
                n_agents: int, n_iter: int, n_starts: int, start_nfev: int, rng):
    """Global stage on ``problem.data``: GWO, Sobol points, short local fits; the likeliest fit.

    Returns ``(least_squares result, GWO result or None, evaluations)``.
    """
    theta = np.zeros(lower.size)
    gwo_result = None
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    if global_start == "gwo":
        problem.stage = "global"
        init = lower + (upper - lower) * gen.random((n_agents, theta.size))
        init[0] = theta  # the start values are one of the wolves
        gwo_result = gwo.minimize(problem.costs, list(zip(lower, upper)), n_agents=n_agents,
                                  n_iter=n_iter, rng=gen, vectorized=True, init=init)
        if np.all(np.isfinite(gwo_result.x)):
            theta = np.clip(gwo_result.x, lower, upper)
    starts = [theta] if not np.any(theta) else [theta, np.zeros_like(theta)]
    if n_starts > 0:  # the best points of a scrambled Sobol design of the box
        points = lower + (upper - lower) * qmc.Sobol(theta.size, seed=gen).random(64)
        costs = problem.costs(points)
        starts += [points[i] for i in np.argsort(costs)[:n_starts]]
    problem.stage = "local"
    best, nfev = None, 0
    for x0 in starts:  # short local fits from every start: keep the likeliest
        problem.best = math.inf
        ls = _local(problem, x0, lower, upper, start_nfev, 2)
        nfev += ls.nfev
        score = _log_likelihood_score(problem, ls.x)
        if best is None or score < best[0]:
            best = (score, ls)
    return best[1], gwo_result, nfev


def _segment_lengths(duration: float, first: float) -> list[float]:
    """``first, 2 first, 4 first, ...`` below ``duration``, then ``duration``."""
    if not first > 0:
        raise ValueError(f"first_segment: must be > 0 (got {first!r})")
    out = []
    length = first
    while length < duration * (1 - 1e-9):
        out.append(length)
        length *= 2.0
    return out + [duration]


def _log_likelihood_score(problem: _Problem, theta: np.ndarray) -> float:
    """``sum_c log(rms_c)``: minus the Gaussian log-likelihood per sample with unknown channel variances."""
    rms = problem.channel_rms(theta)
    if not rms:
        return math.inf
    return float(sum(math.log(max(v, 1e-300)) for v in rms.values()))


def fit(
    data: Dataset | Sequence[Dataset],
    experiment: Experiment,
    free: Sequence[str],
    *,
    bounds: dict[str, tuple[float, float]] | None = None,
    use_pressures: bool = True,
    global_start: str = "gwo",
    n_agents: int = 20,
    n_iter: int = 15,
    max_nfev: int = 60,
    max_rounds: int = 4,
    first_segment: float = 1.5,
    n_starts: int = 8,
    start_nfev: int = 15,
    rng: int | np.random.Generator | None = 0,
    callback: Callable[[FitProgress], Any] | None = None,
    validation: Dataset | None = None,
    mc_runs: int = 24,
):
    """Fit the free parameters of ``experiment.plant`` to ``data``.

    Parameters
    ----------
    data : Dataset or sequence of Dataset
        The estimation record(s) (``ehservo.identify.data``). Several records
        (same sample rate and columns, ``check_records``) are fitted jointly:
        one parameter vector, their residuals stacked into one cost.
    experiment : Experiment
        Plant (fixed parameters, start values), controller, estimator, DAQ.
    free : sequence of str
        Names of the free parameters (fields of ``SystemParameters`` or, on
        the bench, ``BenchParameters``).
    bounds : dict, optional
        ``name -> (low, high)`` in SI (``parse_bounds``); default a factor 3
        either side of the start value.
    use_pressures : bool
        Put the logged pressure channels into the residual (default True).
    global_start : {"gwo", "none"}
        Grey Wolf search before the local fit (``n_agents`` x ``n_iter``
        simulations), or start the local fit at the start values.
    max_nfev : int
        Largest number of residual evaluations of ``least_squares`` over all
        rounds (each one batched call of ``len(free) + 1`` simulations).
    max_rounds : int
        Restarts of ``least_squares`` (channel scales renewed each round)
        while the estimate still moves.
    first_segment : float
        Length [s] of the first segment: the global search and the first
        local fits use the record's first ``first_segment`` seconds, then the
        local fit is repeated on segments of twice the length, up to the whole
        record, each from the previous optimum (continuation: a short record
        has fewer local minima, and the search is cheaper).
    n_starts : int
        Extra local starts: the best ``n_starts`` of 64 scrambled Sobol points
        of the box (``scipy.stats.qmc``), besides the best wolf and the start
        values. Each start gets a short local fit (``start_nfev``
        evaluations) on the first segment; the likeliest is continued.
    rng : int or Generator
        Seed of the Grey Wolf search and the Sobol design.
    callback : callable, optional
        Called with a ``FitProgress`` after every batched simulation.
    validation : Dataset, optional
        A validation record: it enters the model-error part of the intervals
        (``ehservo.identify.model_error``), never the fit.
    mc_runs : int
        Monte Carlo runs of the noise sandwich per record (0: none).

    Returns
    -------
    FitResult
        See ``ehservo.identify.uncertainty.FitResult``; ``std_error``,
        ``ci_low``, ``ci_high`` include the model-error part
        (``ehservo.identify.model_error``), the noise-only ones are in
        ``std_error_conditional``, ``ci_conditional``.
    """
    from ehservo.identify.model_error import finish

    t_start = time.perf_counter()
    records = [data] if isinstance(data, Dataset) else list(data)
    if not records:
        raise ValueError("data: give at least one estimation record")
    check_records(records)
    free_pars = free_parameters(experiment.plant, list(free), bounds)
    for d in records:
        require_samples(d, len(free_pars))
    if global_start not in ("gwo", "none"):
        raise ValueError(f"global_start: must be 'gwo' or 'none' (got {global_start!r})")
    channels = ["y"] + (sorted(records[0].pressures) if use_pressures else [])
    longest = max(d.duration for d in records)
    lengths = _segment_lengths(longest, first_segment)
    parts = [_Problem(experiment, d, free_pars, channels, _initial_sigma(experiment, d, channels))
             for d in records]
    joint = _Joint(parts, records, callback=callback)
    joint.set_length(lengths[0])
    lower = np.log([(p.low + p.offset) / (p.start + p.offset) for p in free_pars])
    upper = np.log([(p.high + p.offset) / (p.start + p.offset) for p in free_pars])
    ls, gwo_result, nfev = _best_start(joint, lower, upper, global_start=global_start, n_agents=n_agents,
                                       n_iter=n_iter, n_starts=n_starts, start_nfev=start_nfev, rng=rng)
    for length in lengths:  # the first segment again with the full budget, then longer ones
        joint.set_length(length)
        joint.best = math.inf
        ls = _local(joint, ls.x, lower, upper, max_nfev, max_rounds)
        nfev += ls.nfev
    ls.nfev = nfev
    ls.fun = joint.fun(ls.x, lower, upper)
    ls.cost = 0.5 * float(ls.fun @ ls.fun)
    val_problem = None
    if validation is not None:
        val_channels = [c for c in channels if c == "y" or c in validation.channels]
        val_problem = _Problem(experiment, validation, free_pars, val_channels,
                               _initial_sigma(experiment, validation, val_channels))
    return finish(joint, ls, lower, upper, gwo_result=gwo_result, t_start=t_start, validation=val_problem,
                  mc_runs=mc_runs)
