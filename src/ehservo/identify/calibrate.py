"""Calibration to published metrics: fit plant parameters so that runs reproduce numbers.

The machinery of ``ehservo.identify.output_error`` with metric targets in place
of time series: every ``MetricRun`` is a closed-loop run (controller,
reference, duration, estimator, DAQ, seed) and a set of target values of
metrics computed from its ``SimulationResult`` by a caller-supplied function
(for the paper's tables: ``ehservo.study.run.run_metrics``); the residual is
``(metric - target) / scale`` per target. Metrics such as rise or settling
times are piecewise constant in the parameters, so the search is a Grey Wolf
run in the log box followed by ``least_squares`` with a coarse (2 %) forward
difference; every evaluation simulates all candidates of a run in one
``simulate_batch`` call. ``benchmarks/calibrate_paper.py`` applies it to the
paper's Tables 3 and 4 (docs/identify.md reports the result).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from ehservo.control.base import Controller
from ehservo.identify.parameters import FreeParameter, apply_values, free_parameters
from ehservo.model.base import Plant
from ehservo.model.parameters import SystemParameters
from ehservo.optimize import gwo
from ehservo.sim.simulation import simulate_batch

__all__ = ["MetricRun", "CalibrationResult", "calibrate", "metric_table", "run_metrics_of"]

#: scaled residual of a metric the run does not produce (e.g. no settling)
_MISSING = 20.0


@dataclass(frozen=True)
class MetricRun:
    """One run and its target metrics.

    Attributes
    ----------
    name : str
        Label (``"g1_step/dsvsc"``).
    controller : Controller
    reference : Reference
    duration : float
    metrics : callable
        ``metrics(SimulationResult) -> {key: value or None}``.
    targets : Mapping
        ``key -> target value`` (units of ``metrics``).
    scales : Mapping
        ``key -> scale`` of the residual (what counts as one unit of misfit).
    estimator, daq : optional
        State source and DAQ (default: the plant's).
    model : SystemParameters, optional
        The controller's design model (default: the start plant's parameters).
    seed : int
        Sensor noise seed.
    """

    name: str
    controller: Controller
    reference: Any
    duration: float
    metrics: Callable[[Any], Mapping[str, float | None]]
    targets: Mapping[str, float]
    scales: Mapping[str, float]
    estimator: Any = None
    daq: Any = None
    model: SystemParameters | None = None
    seed: int = 0
    ts: float = 1e-3


@dataclass(frozen=True)
class CalibrationResult:
    """Result of ``calibrate``: the plant, the estimates and the metric misfits."""

    plant: Plant
    free: list[FreeParameter]
    estimate: dict[str, float]
    cost: float
    table: list[dict[str, Any]]
    nsim: int
    wall_time: float
    message: str = ""
    start_table: list[dict[str, Any]] = field(default_factory=list)


def run_metrics_of(plants: Sequence[Plant], run: MetricRun, start: Plant) -> list[dict[str, float | None]]:
    """Metrics of ``run`` for every plant (one batched simulation)."""
    batch = simulate_batch(
        list(plants), run.controller, run.reference, duration=run.duration, ts=run.ts,
        estimator=run.estimator, daq=run.daq, model=run.model or start.params, rng=run.seed, log=True,
    )
    return [({} if failed else dict(run.metrics(res))) for res, failed in zip(batch.runs, batch.failed)]


def _residuals(metrics: Sequence[dict], runs: Sequence[MetricRun]) -> np.ndarray:
    """Scaled residuals (B, n_targets) from per-run lists of per-plant metric dicts."""
    cols = []
    for run, per_plant in zip(runs, metrics):
        for key, target in run.targets.items():
            col = []
            for values in per_plant:
                v = values.get(key)
                col.append(_MISSING if v is None or not math.isfinite(v) else (v - target) / run.scales[key])
            cols.append(col)
    return np.clip(np.array(cols).T, -1e3, 1e3)


def metric_table(plant: Plant, runs: Sequence[MetricRun], start: Plant) -> list[dict[str, Any]]:
    """Per target: run, metric, target and the value ``plant`` gives (``start``: design model)."""
    out = []
    for run in runs:
        values = run_metrics_of([plant], run, start)[0]
        for key, target in run.targets.items():
            out.append({"run": run.name, "metric": key, "target": target, "value": values.get(key)})
    return out


def calibrate(plant: Plant, runs: Sequence[MetricRun], free: Sequence[str], *,
              bounds: dict[str, tuple[float, float]] | None = None, n_agents: int = 12, n_iter: int = 10,
              max_nfev: int = 15, diff_step: float = 0.02, rng: int = 0,
              callback: Callable[[int, float], Any] | None = None) -> CalibrationResult:
    """Fit ``free`` parameters of ``plant`` so that ``runs`` reproduce their target metrics.

    Returns a ``CalibrationResult`` whose ``table`` lists, per target, the
    target and the calibrated value (``start_table``: the start plant's).
    """
    t0 = time.perf_counter()
    pars = free_parameters(plant, list(free), bounds)
    start = np.array([p.start for p in pars])
    lower = np.log([p.low / p.start for p in pars])
    upper = np.log([p.high / p.start for p in pars])
    counter = {"nsim": 0, "best": math.inf}

    def plants_at(thetas):
        out = []
        for th in thetas:
            try:
                out.append(apply_values(plant, pars, start * np.exp(th)))
            except ValueError:
                out.append(None)
        return out

    def residuals(thetas: np.ndarray) -> np.ndarray:
        cands = plants_at(thetas)
        ok = [p for p in cands if p is not None]
        res = np.full((len(cands), sum(len(r.targets) for r in runs)), _MISSING)
        if ok:
            metrics = [run_metrics_of(ok, run, plant) for run in runs]
            res[[i for i, p in enumerate(cands) if p is not None]] = _residuals(metrics, runs)
        counter["nsim"] += len(ok) * len(runs)
        return res

    def costs(thetas: np.ndarray) -> np.ndarray:
        res = residuals(thetas)
        cost = 0.5 * np.einsum("ij,ij->i", res, res)
        counter["best"] = min(counter["best"], float(cost.min()))
        if callback is not None:
            callback(counter["nsim"], counter["best"])
        return cost

    gen = np.random.default_rng(rng)
    init = lower + (upper - lower) * gen.random((n_agents, len(pars)))
    init[0] = 0.0
    g = gwo.minimize(costs, list(zip(lower, upper)), n_agents=n_agents, n_iter=n_iter, rng=gen,
                     vectorized=True, init=init)
    theta = np.clip(g.x, lower, upper) if np.all(np.isfinite(g.x)) else np.zeros(len(pars))
    cache: dict[str, Any] = {}

    def fun(th):
        h = np.where(th + diff_step > upper, -diff_step, diff_step)
        res = residuals(np.vstack([th, th + np.diag(h)]))
        cache.update(theta=th.copy(), jac=(res[1:] - res[0]).T / h)
        return res[0]

    def jac(th):
        if not cache or not np.array_equal(cache["theta"], th):
            fun(th)
        return cache["jac"]

    ls = least_squares(fun, theta, jac=jac, bounds=(lower, upper), method="trf", max_nfev=max_nfev)
    best = ls.x if ls.cost <= g.fun else theta
    fitted = apply_values(plant, pars, start * np.exp(best))
    return CalibrationResult(
        plant=fitted, free=pars, estimate=dict(zip([p.name for p in pars], (start * np.exp(best)).tolist())),
        cost=float(min(ls.cost, g.fun)), table=metric_table(fitted, runs, plant), nsim=counter["nsim"],
        wall_time=time.perf_counter() - t0, message=str(ls.message), start_table=metric_table(plant, runs, plant),
    )
