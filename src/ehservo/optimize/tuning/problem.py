"""Tuning problems: a vector of parameters -> a controller -> closed-loop runs -> a cost.

A :class:`TuningProblem` turns a vector of controller parameters into a number:
it builds the controller (:meth:`TuningProblem.to_controller`), simulates it on
every scenario (a reference and a duration) and sums a tracking-error index
over the scenarios (docs/equations.md §6).
:func:`ehservo.optimize.tuning.standard.make_problem` builds the standard problem of any
controller from the search space the controller class declares (``search_space``,
:mod:`ehservo.control.space`).

The scenarios are ``tuning/scenarios.py``, the cost terms of a batch (error index,
overshoot, total variation) and :class:`CostBreakdown` ``tuning/cost.py``; both are
re-exported here.

Cost
----
For a candidate ``x`` and scenarios ``s`` with weights ``w_s``::

    J(x) = sum_s w_s * ( I_s + w_os * OS_s + w_tv * TV_s )

* ``I_s`` the error index of the run, ``e = r - y`` in metres
  (:func:`ehservo.analysis.metrics.iae` or :func:`ehservo.analysis.metrics.itae`, trapezoid rule):
  ``"iae"``: ``int |e| dt`` [m s]; ``"itae"``: ``int t |e| dt`` [m s^2] with
  ``t`` measured from the start of the run (not from the step instant);
* ``OS_s`` the overshoot [m] of a step-like reference: the largest excursion
  of ``y`` beyond the final value in the direction of the step, 0 if none,
  taken from ``y`` directly; 0 for a sine;
* ``TV_s`` the total variation of the command ``sum |u[k+1] - u[k]|`` [V]
  (:func:`ehservo.analysis.metrics.total_variation`), a chattering penalty;
* ``w_os`` [s for IAE] and ``w_tv`` [m s / V for IAE] are the optional weights
  ``overshoot_weight`` and ``tv_weight`` (default 0: the pure error index).

Constraints (:mod:`ehservo.optimize.tuning.constraints`) are feasibility, not
weights: a candidate that violates one costs ``penalty * (1/2 + v / (2 (1 + v)))``
with ``v`` the summed relative violation, i.e. between half the penalty and the
penalty, above every feasible cost and graded so that the pack is drawn back
towards the feasible region. With several ``noise_seeds`` every scenario is run
once per seed and its term is the mean over the seeds.

Integration (``integrator_used``): ``"dp54"`` without a ``tol`` runs at :data:`TUNING_TOL`,
not at ``DEFAULT_TOL``: the cost's integration error there is a fraction of its sensitivity
to the noise realisation (docs/tuning.md, "Integration accuracy of the cost").

Infeasible candidates get the finite ``penalty`` (default 1e3, far above any
cost a run can reach: the actuator limit bounds the speed of the cylinder to
``Kv u0 / Kf``, about 0.23 m/s on Table 1, so a 10 s IAE stays below 12 m s)
and never NaN: a controller whose constructor or design raises ``ValueError``
(non-Hurwitz ...) is not simulated, a run the loop reports as failed
(non-finite state) and a non-finite cost are penalised. The feasible candidates of a population are
simulated as one batch per scenario (``simulate_batch(..., log=False)``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehservo.control import CONTROLLERS, Controller
from ehservo.control.space import Parameter
from ehservo.model.integrator import Integrator
from ehservo.optimize.tuning.pruning import complete_stopped, limits, stop_values
from ehservo.optimize.tuning.constraints import Constraint, clamp_fraction
from ehservo.optimize.tuning.cost import CostBreakdown, _batch_terms, _overshoot  # noqa: F401
from ehservo.optimize.tuning.scenarios import (SCENARIO_SETS, Scenario, holdout_scenarios, paper_scenarios,
                                               validation_scenarios)
from ehservo.core.checks import check_finite
from ehservo.model.base import Plant
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.actuator import Actuator
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Estimator
from ehservo.sim.simulation import default_daq, default_estimator

__all__ = [
    "INDICES",
    "TUNING_TOL",
    "Scenario",
    "CostBreakdown",
    "TuningProblem",
    "paper_scenarios",
    "validation_scenarios",
    "holdout_scenarios",
    "SCENARIO_SETS",
]

#: selectable error indices of the cost
INDICES: tuple[str, ...] = ("iae", "itae")
#: dp54's tolerance in a tuning cost unless the problem names one (``integrator_used``, docs/tuning.md)
TUNING_TOL = 1e-5

_INFEASIBLE_ERRORS = (ValueError, ArithmeticError)


# --------------------------------------------------------------------------- the problem
@dataclass(frozen=True)
class TuningProblem:
    """A controller-tuning problem: parameters, plant, scenarios and cost.

    Parameters
    ----------
    controller : str
        Controller name in :data:`ehservo.control.CONTROLLERS`.
    parameters : sequence of Parameter
        The tuned parameters, in the order of the vector ``x``.
    plant : Plant
        The plant simulated (default the third-order linear model).
    scenarios : sequence of Scenario
        The runs whose terms are summed (default :func:`paper_scenarios`).
    index : {"iae", "itae"}
        Error index of the cost (module docstring).
    overshoot_weight, tv_weight : float
        Weights ``w_os`` and ``w_tv`` (>= 0) of the overshoot [m] and of the
        control total variation [V] terms.
    fixed : mapping, optional
        Controller gains that are not tuned (e.g. ``{"switching": "sat"}``).
    gains_map : callable, optional
        ``gains_map(values) -> gains`` turns the dict ``{parameter name: value}``
        into controller gains (e.g. closed-loop poles into a gain vector);
        default: the parameters are gains. May raise ``ValueError`` for an
        infeasible candidate.
    ts : float
        Controller period [s].
    estimator, daq : optional
        State source and data-acquisition path (default: the plant's own).
    model : SystemParameters, optional
        Nominal design model of the controller (default the plant's parameters).
    substeps : int, optional
        RK4 sub-steps for nonlinear plants (default the plant's); given alone it
        selects ``integrator="rk4"``.
    integrator : {"rk4", "dp54"}, optional
        The nonlinear plant's integrator (``ehservo.model.integrator``; default
        ``DEFAULT_METHOD``).
    tol : float, optional
        Error tolerance of ``"dp54"`` (default :data:`TUNING_TOL`, see
        ``integrator_used``); given alone it selects ``"dp54"``.
    noise_seed : int
        Seed of the sensor noise, the same for every candidate and call (common
        random numbers: candidates see the same noise, results are repeatable).
    penalty : float
        Cost of an infeasible candidate, finite and > 0.
    constraints : sequence of Constraint
        Feasibility conditions (:mod:`ehservo.optimize.tuning.constraints`);
        :func:`~ehservo.optimize.tuning.standard.make_problem` gives each controller its defaults.
    noise_seeds : sequence of int
        Several sensor-noise seeds: each scenario runs once per seed and its term
        is the mean (default: ``noise_seed`` alone).
    u_limit : float, optional
        The loop's actuator clamp [V] (default the design model's ``u0``).
    actuator : Actuator, optional
        The actuator-path stage of every run (``ehservo.sim.actuator``: dead-band
        inverse, integral action; default none).
    """

    controller: str
    parameters: tuple[Parameter, ...]
    plant: Plant = field(default_factory=Linear3Plant)
    scenarios: tuple[Scenario, ...] = field(default_factory=paper_scenarios)
    index: str = "iae"
    overshoot_weight: float = 0.0
    tv_weight: float = 0.0
    fixed: Mapping[str, Any] = field(default_factory=dict)
    gains_map: Callable[[dict[str, float]], Mapping[str, Any]] | None = field(default=None, compare=False)
    ts: float = 1e-3
    estimator: Estimator | None = None
    daq: Daq | None = None
    model: SystemParameters | None = None
    substeps: int | None = None
    integrator: str | None = None
    tol: float | None = None
    noise_seed: int = 0
    penalty: float = 1e3
    constraints: tuple[Constraint, ...] = ()
    noise_seeds: tuple[int, ...] = ()
    u_limit: float | None = None
    actuator: Actuator | None = None
    #: simulate_batch's output blocks, reused from one evaluation to the next (the batches are
    #: evaluated at once, then dropped); not compared, not pickled
    _workspace: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_workspace"] = {}  # buffers, not state: a copy (e.g. on a Dask worker) makes its own
        return state

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"controller: unknown controller {self.controller!r}; known: {', '.join(sorted(CONTROLLERS))}"
            )
        params = tuple(self.parameters)
        if not params or not all(isinstance(p, Parameter) for p in params):
            raise ValueError("parameters: need at least one ehservo.control.space.Parameter")
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f"parameters: names must be unique (got {names})")
        object.__setattr__(self, "parameters", params)
        if not isinstance(self.plant, Plant) and getattr(self.plant, "family", "") != "fmu":
            raise ValueError(f"plant: must be an ehservo.model.linear.Plant or an FmuPlant (got {self.plant!r})")
        scen = tuple(self.scenarios)
        if not scen or not all(isinstance(s, Scenario) for s in scen):
            raise ValueError("scenarios: need at least one ehservo.optimize.tuning.Scenario")
        if len({s.name for s in scen}) != len(scen):
            raise ValueError("scenarios: names must be unique")
        object.__setattr__(self, "scenarios", scen)
        if self.index not in INDICES:
            raise ValueError(f"index: must be one of {', '.join(INDICES)} (got {self.index!r})")
        for name in ("overshoot_weight", "tv_weight"):
            value = check_finite(name, getattr(self, name))
            if value < 0:
                raise ValueError(f"{name}: must be >= 0 (got {value!r})")
            object.__setattr__(self, name, value)
        penalty = check_finite("penalty", self.penalty)
        if not penalty > 0:
            raise ValueError(f"penalty: must be > 0 (got {penalty!r})")
        object.__setattr__(self, "penalty", penalty)
        ts = check_finite("ts", self.ts)
        if not ts > 0:
            raise ValueError(f"ts: must be > 0 (got {ts!r})")
        object.__setattr__(self, "ts", ts)
        fixed = dict(self.fixed)
        clash = sorted(set(fixed) & set(names))
        if clash and self.gains_map is None:
            raise ValueError(f"fixed: {', '.join(clash)} is also a tuned parameter")
        object.__setattr__(self, "fixed", MappingProxyType(fixed))
        if self.gains_map is not None and not callable(self.gains_map):
            raise ValueError("gains_map: must be callable or None")
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, (int, np.integer)) \
                or self.noise_seed < 0:
            raise ValueError(f"noise_seed: must be an int >= 0 (got {self.noise_seed!r})")
        seeds = tuple(int(x) for x in self.noise_seeds)
        if any(x < 0 for x in seeds) or len(set(seeds)) != len(seeds):
            raise ValueError(f"noise_seeds: must be distinct ints >= 0 (got {self.noise_seeds!r})")
        object.__setattr__(self, "noise_seeds", seeds)
        Integrator.resolve(self.integrator, self.substeps, self.tol)  # a bad combination fails here
        cons = tuple(self.constraints)
        if not all(isinstance(c, Constraint) for c in cons):
            raise ValueError("constraints: need ehservo.optimize.tuning.constraints.Constraint objects")
        object.__setattr__(self, "constraints", cons)

    @property
    def integrator_used(self) -> Integrator:
        """The integrator of the cost's runs: ``integrator``/``substeps``/``tol`` resolved as by
        ``simulate``, with :data:`TUNING_TOL` for ``"dp54"`` without a ``tol``."""
        integ = Integrator.resolve(self.integrator, self.substeps, self.tol)
        if integ.method == "dp54" and integ.tol is None:
            return Integrator("dp54", tol=TUNING_TOL)
        return integ

    @property
    def seeds(self) -> tuple[int, ...]:
        """The sensor-noise seeds every scenario runs with."""
        return self.noise_seeds or (int(self.noise_seed),)

    # ----------------------------------------------------------------- the vector
    @property
    def dim(self) -> int:
        """Number of tuned parameters."""
        return len(self.parameters)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the tuned parameters, in vector order."""
        return tuple(p.name for p in self.parameters)

    @property
    def bounds(self) -> NDArray[np.float64]:
        """Physical bounds, shape ``(dim, 2)``."""
        return np.array([(p.low, p.high) for p in self.parameters])

    @property
    def unit_bounds(self) -> list[tuple[float, float]]:
        """The search box of the optimizers, ``[(-1, 1)] * dim``."""
        return [(-1.0, 1.0)] * self.dim

    def from_unit(self, Z: ArrayLike) -> NDArray[np.float64]:
        """Physical parameters of unit coordinates, shape ``(..., dim)``."""
        Z = np.asarray(Z, dtype=float)
        if Z.shape[-1:] != (self.dim,):
            raise ValueError(f"Z: last axis must have length dim = {self.dim} (got shape {Z.shape})")
        return np.stack([p.from_unit(Z[..., j]) for j, p in enumerate(self.parameters)], axis=-1)

    def to_unit(self, X: ArrayLike) -> NDArray[np.float64]:
        """Unit coordinates of physical parameters, shape ``(..., dim)``."""
        X = np.asarray(X, dtype=float)
        if X.shape[-1:] != (self.dim,):
            raise ValueError(f"X: last axis must have length dim = {self.dim} (got shape {X.shape})")
        return np.stack([p.to_unit(X[..., j]) for j, p in enumerate(self.parameters)], axis=-1)

    def gains(self, x: ArrayLike) -> dict[str, Any]:
        """Controller gains of a parameter vector ``x`` (fixed gains included)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.dim:
            raise ValueError(f"x: must have dim = {self.dim} values (got {x.size})")
        values = {p.name: float(v) for p, v in zip(self.parameters, x)}
        mapped = dict(self.gains_map(values)) if self.gains_map is not None else values
        return {**self.fixed, **mapped}

    def to_controller(self, x: ArrayLike) -> Controller:
        """The controller of parameter vector ``x``; ``ValueError`` if infeasible."""
        return CONTROLLERS[self.controller].from_gains(self.gains(x))

    def default_controller(self) -> Controller:
        """The controller with its hand-set default gains (plus ``fixed``)."""
        return CONTROLLERS[self.controller].from_gains(dict(self.fixed))

    # ----------------------------------------------------------------- simulation
    @property
    def design_model(self) -> SystemParameters:
        """The nominal model the controllers are designed on."""
        return self.model if self.model is not None else self.plant.params

    def _feasible(self, controller: Controller) -> bool:
        model = self.design_model
        try:
            controller.pack(model, self.ts)
            controller.initial_state(model)
        except _INFEASIBLE_ERRORS:
            return False
        return True

    def _simulate(self, scen: Scenario, pool: "_Pool", estimator, daq, seed: int, stop_above=None):
        """``simulate_batch`` of the pool's valid controllers on one scenario (``None`` if none).

        Designs are checked lazily: the batch is packed by simulate_batch; only if
        that raises (a candidate's design is invalid) is every candidate checked
        on its own and the batch retried without the infeasible ones.
        """
        from ehservo.sim.simulation import simulate_batch

        run = simulate_batch
        if getattr(self.plant, "family", "") == "fmu":  # --plant fmu:PATH: one run after the other
            from ehservo.export.fmu_plant import simulate_fmu_batch

            run = partial(_fmu_batch, simulate_fmu_batch)
        while pool.valid:
            t0 = time.perf_counter()
            try:
                batch = run(
                    self.plant, pool.valid, scen.reference, duration=scen.duration, ts=self.ts,
                    integrator=self.integrator_used, estimator=estimator, daq=daq, model=self.model,
                    rng=int(seed), log=False, u_limit=self.u_limit, workspace=self._workspace,
                    actuator=self.actuator,
                    **({} if stop_above is None else {"stop_above": stop_above[pool.idx], "stop_index": self.index}),
                )
            except _INFEASIBLE_ERRORS:
                if pool.checked:
                    raise  # not a candidate's fault
                pool.check(self._feasible)
                continue
            return batch, time.perf_counter() - t0
        return None, 0.0

    def design_margins(self, controllers: Sequence[Controller | None]) -> dict[str, NDArray[np.float64]]:
        """Relative margins of the design constraints of each controller (NaN where ``None`` or invalid)."""
        model = self.design_model
        out: dict[str, NDArray[np.float64]] = {}
        for con in self.constraints:
            if con.stage != "design":
                continue
            m = np.full(len(controllers), np.nan)
            for i, c in enumerate(controllers):
                if c is None:
                    continue
                try:
                    m[i] = con.margin(con.value(c, model))
                except _INFEASIBLE_ERRORS:
                    pass
            out[con.name] = m
        return out

    def _u_limit(self) -> float:
        return self.u_limit if self.u_limit is not None else self.design_model.u0

    def _term(self, index: NDArray[np.float64], overshoot: NDArray[np.float64],
              tv: NDArray[np.float64]) -> NDArray[np.float64]:
        """A scenario's term ``I + w_os OS + w_tv TV`` (a weight of 0 leaves its term out, NaN or not)."""
        term = index.copy()
        if self.overshoot_weight > 0.0:
            term += self.overshoot_weight * overshoot
        if self.tv_weight > 0.0:
            term += self.tv_weight * tv
        return term

    def evaluate(self, controllers: Sequence[Controller | None], *, all_terms: bool = True,
                 bound: float | ArrayLike | None = None) -> CostBreakdown:
        """Cost of given controller objects (``None`` = infeasible), term by term.

        Design constraints are checked first; candidates that violate one are not
        simulated. Every other feasible controller is simulated on each scenario
        (and noise seed) in one ``simulate_batch`` call. With ``all_terms=False``
        (the optimizers' fast path) the overshoot and total-variation terms are only
        computed when their weight is non-zero (NaN in the breakdown otherwise);
        the total is the same.

        ``bound`` (a number, or one per candidate; the optimizer's pruning, e.g.
        :func:`ehservo.optimize.gwo.minimize` with ``prune=True``): a candidate whose
        cost so far already exceeds its bound is not run any further
        (``CostBreakdown.pruned``; the terms it did not reach NaN): each run stops
        in the compiled loop at the sample where its error index shows the bound
        exceeded (``simulate_batch(stop_above=...)``, with a relative margin of
        1e-9 for the rounding between the loop's running sum and the cost's
        trapezoid), and a candidate above its bound after a scenario skips the
        rest. Its total is then its cost up to there, a lower bound of its cost
        and above the bound. The terms are non-negative, and a violated or failed candidate
        costs at least ``penalty / 2``, so this is exact for an optimizer that only
        needs to know which candidates are below the bound; bounds of
        ``penalty / 2`` or more prune nothing.
        """
        controllers = list(controllers)
        n = len(controllers)
        limit = limits(bound, n, self.penalty)
        pruned = np.zeros(n, dtype=bool)
        frozen = np.full(n, np.nan)  # a pruned candidate's partial cost
        margins = self.design_margins(controllers)
        violation = np.zeros(n)
        for m in margins.values():
            violation += np.where(np.isfinite(m), np.maximum(-m, 0.0), 0.0)
        design_bad = violation > 0.0
        pool = _Pool(controllers, excluded=design_bad)
        total = np.zeros(n)
        failed = np.zeros(n, dtype=bool)
        index: dict[str, NDArray[np.float64]] = {}
        overshoot: dict[str, NDArray[np.float64]] = {}
        tv: dict[str, NDArray[np.float64]] = {}
        run_cons = [c for c in self.constraints if c.stage == "run"]
        for con in run_cons:
            margins[con.name] = np.full(n, np.nan)
        sim_time = 0.0
        n_runs = 0
        want_os = all_terms or self.overshoot_weight > 0.0
        want_tv = all_terms or self.tv_weight > 0.0
        estimator = self.estimator if self.estimator is not None else default_estimator(self.plant)
        daq = self.daq if self.daq is not None else default_daq(self.plant)
        dac_step = 2.0 * daq.dac_range / 2 ** daq.dac_bits if daq.dac_bits else 0.0
        seeds = self.seeds
        for k_scen, scen in enumerate(self.scenarios):
            idx_s, os_s, tv_s = np.zeros(n), np.zeros(n), np.zeros(n)
            for seed in seeds:
                stop = stop_values(limit, total, idx_s, scen.weight, len(seeds))
                batch, elapsed = self._simulate(scen, pool, estimator, daq, seed, stop)
                if batch is None:
                    idx_s[:] = np.nan
                    break
                sim_time += elapsed
                n_runs += len(pool.valid)
                idx = pool.idx
                stopped = complete_stopped(batch)
                i_v, os_v, tv_v, bad = _batch_terms(batch, scen.reference, self.index, want_os, want_tv)
                mask = np.full(n, np.nan)
                mask[idx] = 1.0
                idx_s *= mask
                os_s *= mask
                tv_s *= mask
                idx_s[idx] += i_v / len(seeds)
                os_s[idx] += os_v / len(seeds)
                tv_s[idx] += tv_v / len(seeds)
                failed[idx[bad]] = True
                if run_cons:
                    frac = clamp_fraction(batch.u, self._u_limit(), dac_step)
                    for con in run_cons:
                        m = margins[con.name]
                        m[idx] = np.fmin(m[idx], con.margin(frac))
                if stopped.any():  # stopped in the loop: the partial cost, and no more runs
                    cut = np.zeros(n, dtype=bool)
                    cut[idx[stopped]] = True
                    frozen[cut] = total[cut] + scen.weight * self._term(idx_s, os_s, tv_s)[cut]
                    pruned |= cut
                    pool.drop(cut)
            if not want_os:
                os_s[:] = np.nan
            if not want_tv:
                tv_s[:] = np.nan
            index[scen.name], overshoot[scen.name], tv[scen.name] = idx_s, os_s, tv_s
            with np.errstate(invalid="ignore", over="ignore"):
                total += scen.weight * self._term(idx_s, os_s, tv_s)
            # pruning: a candidate already above its bound skips the remaining scenarios
            cut = pool.feasible & ~pool.excluded & ~failed & (total > limit)
            if k_scen < len(self.scenarios) - 1 and cut.any():
                frozen[cut] = total[cut]
                pruned |= cut
                pool.drop(cut)
        total = np.where(pruned, frozen, total)
        for con in run_cons:
            m = margins[con.name]
            violation += np.where(np.isfinite(m), np.maximum(-m, 0.0), 0.0)
        feasible = pool.feasible
        failed |= feasible & ~design_bad & ~np.isfinite(total)
        violated = feasible & ~failed & (violation > 0.0)
        total = np.where(feasible & ~failed, total, self.penalty)
        graded = self.penalty * (0.5 + 0.5 * violation / (1.0 + violation))
        total = np.where(violated, graded, total)
        return CostBreakdown(total=total, index=index, overshoot=overshoot, tv=tv,
                             feasible=feasible, failed=failed, n_runs=n_runs, sim_time=sim_time,
                             margins=margins, violated=violated, pruned=pruned)

    def constraint_report(self, x: ArrayLike) -> list[dict[str, Any]]:
        """Every constraint at the point ``x``: its limit, margin and whether it is active there.

        Active: the relative margin is below
        :data:`~ehservo.optimize.tuning.constraints.ACTIVE_MARGIN` (the optimum
        sits on the constraint's boundary, so the constraint decided it).
        """
        from ehservo.optimize.tuning.constraints import ACTIVE_MARGIN

        bd = self.breakdown(np.atleast_2d(np.asarray(x, dtype=float)), all_terms=False)
        out = []
        for con in self.constraints:
            m = float(bd.margins[con.name][0])
            out.append({**con.to_dict(), "margin": m, "satisfied": bool(m >= 0.0),
                        "active": bool(math.isfinite(m) and 0.0 <= m < ACTIVE_MARGIN)})
        return out

    def controllers(self, X: ArrayLike) -> list[Controller | None]:
        """Controllers of the rows of ``X`` (physical), ``None`` where infeasible."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        out: list[Controller | None] = []
        for x in X:
            try:
                out.append(self.to_controller(x))
            except _INFEASIBLE_ERRORS:
                out.append(None)
        return out

    def breakdown(self, X: ArrayLike, *, all_terms: bool = True,
                  bound: float | ArrayLike | None = None) -> CostBreakdown:
        """:meth:`evaluate` of the controllers of the rows of ``X`` (physical)."""
        return self.evaluate(self.controllers(X), all_terms=all_terms, bound=bound)

    def cost(self, X: ArrayLike) -> NDArray[np.float64] | float:
        """The cost ``J`` of each row of ``X`` (physical parameters), shape ``(n,)``.

        A single vector of shape ``(dim,)`` gives a float. Always finite:
        infeasible candidates get ``penalty``.
        """
        X = np.asarray(X, dtype=float)
        out = self.breakdown(X, all_terms=False).total
        return float(out[0]) if X.ndim == 1 else out

    def with_scenarios(self, scenarios: Sequence[Scenario]) -> "TuningProblem":
        """The same problem on other scenarios (e.g. for validation)."""
        return replace(self, scenarios=tuple(scenarios))

    def on_bound(self, x: ArrayLike, tol: float = 1e-3) -> dict[str, str]:
        """Tuned parameters of ``x`` that sit on a bound of the search box: name -> "low" / "high".

        On a bound: within ``tol`` of the end of the unit coordinate (0.05 % of
        the box width).
        """
        z = self.to_unit(np.asarray(x, dtype=float).reshape(-1))
        return {p.name: ("low" if zj < 0 else "high") for p, zj in zip(self.parameters, z)
                if abs(zj) >= 1.0 - tol}

    def describe(self) -> str:
        """One line: controller, plant, index, parameters."""
        ranges = ", ".join(f"{p.name} in [{p.low:g}, {p.high:g}]{' (log)' if p.scale == 'log' else ''}"
                           for p in self.parameters)
        return f"{self.controller} on {self.plant.name}, {self.index.upper()}; {ranges}"


class _Pool:
    """The candidates of one evaluation: which are feasible, and the valid ones to simulate."""

    def __init__(self, controllers: list[Controller | None], excluded: NDArray[np.bool_] | None = None) -> None:
        self.controllers = controllers
        self.feasible = np.array([c is not None for c in controllers], dtype=bool)
        # built, but violating a design constraint: not simulated
        self.excluded = np.zeros(len(controllers), dtype=bool) if excluded is None else excluded
        self.checked = False
        self._select()

    def _select(self) -> None:
        run = self.feasible & ~self.excluded
        self.valid = [c for c, ok in zip(self.controllers, run) if ok]
        self.idx = np.flatnonzero(run)

    def drop(self, mask: NDArray[np.bool_]) -> None:
        """Simulate the candidates of ``mask`` no more (pruned)."""
        self.excluded = self.excluded | mask
        self._select()

    def check(self, feasible: Callable[[Controller], bool]) -> None:
        """Check every candidate's design on its own (once) and drop the infeasible ones."""
        self.checked = True
        self.feasible &= np.array([c is not None and feasible(c) for c in self.controllers])
        self._select()


def _fmu_batch(fn, plant, controllers, reference, *, duration, ts, estimator, daq, model, rng, **_):
    """``simulate_fmu_batch`` called as ``simulate_batch`` (substeps, u_limit, workspace do not apply)."""
    return fn(plant, controllers, reference, duration=duration, ts=ts, estimator=estimator, daq=daq, model=model,
              rng=rng)
