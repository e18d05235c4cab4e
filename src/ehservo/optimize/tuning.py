"""Controller tuning by closed-loop simulation: problems, costs and optimizers.

A :class:`TuningProblem` turns a vector of controller parameters into a number:
it builds the controller (:meth:`TuningProblem.to_controller`), simulates it on
every scenario (a reference and a duration) and sums a tracking-error index
over the scenarios (spec section 6: "the paper minimises the tracking error;
which error index it used is not stated"). :func:`tune` minimises that cost with
the Grey Wolf Optimizer (:mod:`ehservo.optimize.gwo`, the paper's choice),
:func:`scipy.optimize.differential_evolution` or uniform random search, all at
the same budget of candidate evaluations, and returns a :class:`TuningResult`.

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

Infeasible candidates get the finite ``penalty`` (default 1e3, far above any
cost a run can reach: the actuator limit bounds the speed of the cylinder to
``Kv u0 / Kf``, about 0.23 m/s on Table 1, so a 10 s IAE stays below 12 m s)
and never NaN: a controller whose constructor or design raises ``ValueError``
(non-Hurwitz ...) is not simulated, a run the loop reports as failed
(non-finite state) and a non-finite cost are penalised. The feasible candidates of a population are
simulated as one batch per scenario (``simulate_batch(..., log=False)``).

Search space
------------
The optimizers search the unit box ``z in [-1, 1]^dim``; each :class:`Parameter`
maps ``z`` to its physical range, linearly or logarithmically (gains that span
decades). The GWO update pulls the pack towards the origin of the space it
searches (``docs/gwo.md``, "origin bias"); in the unit box the origin is the
(geometric) centre of the bounds, not a corner, and the same box is handed to
differential evolution and random search so that the comparison is fair.

Budget
------
``n_agents * n_iter`` candidate evaluations for every method: GWO evaluates
``n_agents`` wolves per iteration; differential evolution gets an initial
population of ``n_agents`` (uniform in the box) plus ``n_iter - 1`` generations
of ``n_agents`` trial vectors (``updating="deferred"``, ``polish=False``, no
early convergence stop); random search draws ``n_iter`` batches of
``n_agents``. The candidates are counted here, not taken from scipy's ``nfev``
(which counts calls when vectorised).

Examples
--------
>>> from ehservo.optimize.tuning import pid_problem, tune
>>> prob = pid_problem(duration=2.0)
>>> res = tune(prob, n_agents=4, n_iter=2, rng=1)
>>> res.nfev, res.nit, len(res.history)
(8, 2, 2)
>>> res.controller.name, bool(res.cost == prob.cost(res.x))
('pid', True)
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehservo.sim.simulation import default_daq, default_estimator
from ehservo.analysis import metrics as _metrics
from ehservo.core.checks import check_finite
from ehservo.control import CONTROLLERS, Controller
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Estimator
from ehservo.model.parameters import SystemParameters
from ehservo.model.base import Plant
from ehservo.model.linear import Linear3Plant
from ehservo.sim.signals import Reference, Sine, Step

__all__ = [
    "INDICES",
    "METHODS",
    "Parameter",
    "Scenario",
    "CostBreakdown",
    "TuningProblem",
    "TuningProgress",
    "TuningResult",
    "paper_scenarios",
    "validation_scenarios",
    "pid_problem",
    "smc_problem",
    "stsmc_problem",
    "ismc_problem",
    "tsmc_problem",
    "dsvsc_problem",
    "DSVSC_PARAMETERS",
    "dsvsc_point",
    "PROBLEMS",
    "make_problem",
    "tune",
    "compare",
    "comparison_table",
    "write_tuned_toml",
    "write_convergence_csv",
    "plot_convergence",
]

#: selectable error indices of the cost
INDICES: tuple[str, ...] = ("iae", "itae")
#: selectable optimizers of :func:`tune`
METHODS: tuple[str, ...] = ("gwo", "de", "random")

_INFEASIBLE_ERRORS = (ValueError, ArithmeticError)


# --------------------------------------------------------------------------- pieces
@dataclass(frozen=True)
class Parameter:
    """One tuned parameter: a name, a physical range and the scale of the search.

    Parameters
    ----------
    name : str
        Name of the parameter (a controller gain unless the problem maps it).
    low, high : float
        Physical bounds, finite, ``low < high``; ``low > 0`` for ``scale="log"``.
    scale : {"log", "linear"}
        How the unit coordinate ``z in [-1, 1]`` maps to the range:
        ``x = low (high/low)^((z+1)/2)`` or ``x = low + (high - low) (z+1)/2``.

    Examples
    --------
    >>> p = Parameter("k", 1.0, 100.0)
    >>> round(float(p.from_unit(0.0)), 12), float(p.to_unit(100.0))
    (10.0, 1.0)
    >>> Parameter("k", 0.0, 1.0)
    Traceback (most recent call last):
    ...
    ValueError: k: a log-scaled parameter needs low > 0 (got low=0.0)
    """

    name: str
    low: float
    high: float
    scale: Literal["log", "linear"] = "log"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string (got {self.name!r})")
        low = check_finite(f"{self.name}: low", self.low)
        high = check_finite(f"{self.name}: high", self.high)
        if not low < high:
            raise ValueError(f"{self.name}: needs low < high (got low={low!r}, high={high!r})")
        if self.scale not in ("log", "linear"):
            raise ValueError(f"{self.name}: scale must be 'log' or 'linear' (got {self.scale!r})")
        if self.scale == "log" and not low > 0:
            raise ValueError(f"{self.name}: a log-scaled parameter needs low > 0 (got low={low!r})")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def from_unit(self, z: ArrayLike) -> NDArray[np.float64]:
        """Physical value(s) of unit coordinate(s) ``z`` (clipped to ``[-1, 1]``)."""
        frac = 0.5 * (np.clip(np.asarray(z, dtype=float), -1.0, 1.0) + 1.0)
        if self.scale == "log":
            lo, hi = math.log(self.low), math.log(self.high)
            x = np.exp(lo + (hi - lo) * frac)
        else:
            x = self.low + (self.high - self.low) * frac
        return np.clip(x, self.low, self.high)  # round-off must not leave the range

    def to_unit(self, x: ArrayLike) -> NDArray[np.float64]:
        """Unit coordinate(s) of physical value(s) ``x`` (inverse of :meth:`from_unit`)."""
        x = np.asarray(x, dtype=float)
        if self.scale == "log":
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = (np.log(x) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            frac = (x - self.low) / (self.high - self.low)
        return 2.0 * frac - 1.0


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run of the cost: a reference, its duration and a weight.

    Parameters
    ----------
    reference : Reference
        Position reference (:mod:`ehservo.sim.signals`), metres.
    duration : float
        Run length [s], > 0 (a multiple of the problem's ``ts``).
    weight : float
        Factor of this scenario's term in the cost, > 0.
    name : str, optional
        Label in tables; default the reference's spec string.

    Examples
    --------
    >>> Scenario(Step(0.02, at=1.0), duration=5.0).name
    'step:final=0.02m,at=1s,initial=0m'
    """

    reference: Reference
    duration: float = 10.0
    weight: float = 1.0
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.reference, Reference):
            raise ValueError(f"reference: must be an ehservo.sim.signals reference (got {self.reference!r})")
        duration = check_finite("duration", self.duration)
        if not duration > 0:
            raise ValueError(f"duration: must be > 0 (got {duration!r})")
        weight = check_finite("weight", self.weight)
        if not weight > 0:
            raise ValueError(f"weight: must be > 0 (got {weight!r})")
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "weight", weight)
        if not self.name:
            object.__setattr__(self, "name", self.reference.spec())


def paper_scenarios(duration: float = 10.0) -> tuple[Scenario, Scenario]:
    """The paper's two test signals: 20 mm step at 1 s and 20 mm / 0.4 pi rad/s sine.

    Parameters
    ----------
    duration : float
        Length of each run [s]; the paper's is 10 s. Shorter runs make tuning
        faster (the step at 1 s needs ``duration > 1``).
    """
    return (
        Scenario(Step(0.02, at=1.0), duration=duration, name="step 20 mm"),
        Scenario(Sine(amplitude=0.02, omega=0.4 * math.pi), duration=duration,
                 name="sine 20 mm 0.4pi rad/s"),
    )


def validation_scenarios(duration: float = 10.0) -> tuple[Scenario, Scenario]:
    """Two scenarios outside the tuning set: 30 mm step at 1 s, 20 mm / 0.2 pi rad/s sine."""
    return (
        Scenario(Step(0.03, at=1.0), duration=duration, name="step 30 mm"),
        Scenario(Sine(amplitude=0.02, omega=0.2 * math.pi), duration=duration,
                 name="sine 20 mm 0.2pi rad/s"),
    )


@dataclass(frozen=True)
class CostBreakdown:
    """The cost of a batch of candidates, term by term.

    Attributes
    ----------
    total : ndarray, shape (n,)
        The cost ``J`` of each candidate (``penalty`` where infeasible).
    index, overshoot, tv : dict of str to ndarray, shape (n,)
        Per scenario name: error index, overshoot [m], control total variation
        [V] (NaN where the candidate was not simulated or the run failed).
    feasible : ndarray of bool, shape (n,)
        Controller built and designed without error.
    failed : ndarray of bool, shape (n,)
        Feasible but a run failed or gave a non-finite cost.
    n_runs : int
        Closed-loop runs executed (feasible candidates times scenarios).
    sim_time : float
        Wall time spent inside ``simulate_batch`` [s].
    """

    total: NDArray[np.float64]
    index: dict[str, NDArray[np.float64]]
    overshoot: dict[str, NDArray[np.float64]]
    tv: dict[str, NDArray[np.float64]]
    feasible: NDArray[np.bool_]
    failed: NDArray[np.bool_]
    n_runs: int
    sim_time: float

    @property
    def penalised(self) -> NDArray[np.bool_]:
        """Candidates that got the penalty."""
        return ~self.feasible | self.failed


def _overshoot(reference: Reference, y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Overshoot [m] of each row of ``y`` beyond a step-like reference's final value."""
    final = reference.final_value
    if final is None:
        return np.zeros(y.shape[0])
    initial = float(getattr(reference, "initial", 0.0))
    direction = 1.0 if final >= initial else -1.0
    with np.errstate(invalid="ignore"):
        return np.maximum(np.max((y - final) * direction, axis=-1), 0.0)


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
        Integrator sub-steps for nonlinear plants (default the plant's).
    noise_seed : int
        Seed of the sensor noise, the same for every candidate and call (common
        random numbers: candidates see the same noise, results are repeatable).
    penalty : float
        Cost of an infeasible candidate, finite and > 0.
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
    noise_seed: int = 0
    penalty: float = 1e3

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"controller: unknown controller {self.controller!r}; known: {', '.join(sorted(CONTROLLERS))}"
            )
        params = tuple(self.parameters)
        if not params or not all(isinstance(p, Parameter) for p in params):
            raise ValueError("parameters: need at least one ehservo.optimize.tuning.Parameter")
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f"parameters: names must be unique (got {names})")
        object.__setattr__(self, "parameters", params)
        if not isinstance(self.plant, Plant):
            raise ValueError(f"plant: must be an ehservo.model.linear.Plant (got {self.plant!r})")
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

    def evaluate(self, controllers: Sequence[Controller | None], *, all_terms: bool = True) -> CostBreakdown:
        """Cost of given controller objects (``None`` = infeasible), term by term.

        Every feasible controller is simulated on each scenario in one
        ``simulate_batch`` call per scenario. With ``all_terms=False`` (the
        optimizers' fast path) the overshoot and total-variation terms are only
        computed when their weight is non-zero (NaN in the breakdown otherwise);
        the total is the same.
        """
        from ehservo.sim.simulation import simulate_batch

        controllers = list(controllers)
        n = len(controllers)
        # Designs are checked lazily: the batch is packed by simulate_batch; only if
        # that raises (a candidate's design is invalid) is every candidate checked
        # on its own and the batch retried without the infeasible ones.
        feasible = np.array([c is not None for c in controllers], dtype=bool)
        checked = False
        valid = [c for c, ok in zip(controllers, feasible) if ok]
        idx = np.flatnonzero(feasible)
        total = np.zeros(n)
        failed = np.zeros(n, dtype=bool)
        index: dict[str, NDArray[np.float64]] = {}
        overshoot: dict[str, NDArray[np.float64]] = {}
        tv: dict[str, NDArray[np.float64]] = {}
        sim_time = 0.0
        n_runs = 0
        index_fn = _metrics.iae if self.index == "iae" else _metrics.itae
        want_os = all_terms or self.overshoot_weight > 0.0
        want_tv = all_terms or self.tv_weight > 0.0
        estimator = self.estimator if self.estimator is not None else default_estimator(self.plant)
        daq = self.daq if self.daq is not None else default_daq(self.plant)
        for scen in self.scenarios:
            idx_s = np.full(n, np.nan)
            os_s = np.full(n, np.nan)
            tv_s = np.full(n, np.nan)
            batch = None
            while valid and batch is None:
                t0 = time.perf_counter()
                try:
                    batch = simulate_batch(
                        self.plant, valid, scen.reference, duration=scen.duration, ts=self.ts,
                        substeps=self.substeps, estimator=estimator, daq=daq, model=self.model,
                        rng=int(self.noise_seed), log=False,
                    )
                except _INFEASIBLE_ERRORS:
                    if checked:
                        raise  # not a candidate's fault
                    checked = True
                    feasible &= np.array([c is not None and self._feasible(c) for c in controllers])
                    valid = [c for c, ok in zip(controllers, feasible) if ok]
                    idx = np.flatnonzero(feasible)
                    continue
                sim_time += time.perf_counter() - t0
                n_runs += len(valid)
            if batch is not None:
                e, u, y = batch.e, batch.u, batch.y
                if batch.failed.any():  # failed rows are NaN from the failure on
                    keep = ~batch.failed[:, None]
                    e, u, y = np.where(keep, e, 0.0), np.where(keep, u, 0.0), np.where(keep, y, 0.0)
                zeros = np.zeros(len(valid))
                i_v = np.asarray(index_fn(batch.t, e), dtype=float)
                os_v = _overshoot(scen.reference, y) if want_os else zeros
                tv_v = np.asarray(_metrics.total_variation(u), dtype=float) if want_tv else zeros
                bad = batch.failed | ~np.isfinite(i_v) | ~np.isfinite(os_v) | ~np.isfinite(tv_v)
                i_v[bad] = np.nan
                idx_s[idx] = i_v
                if want_os:
                    os_v[bad] = np.nan
                    os_s[idx] = os_v
                if want_tv:
                    tv_v[bad] = np.nan
                    tv_s[idx] = tv_v
                failed[idx[bad]] = True
            index[scen.name], overshoot[scen.name], tv[scen.name] = idx_s, os_s, tv_s
            term = idx_s.copy()
            with np.errstate(invalid="ignore", over="ignore"):
                if self.overshoot_weight > 0.0:
                    term += self.overshoot_weight * os_s
                if self.tv_weight > 0.0:
                    term += self.tv_weight * tv_s
                total += scen.weight * term
        failed |= feasible & ~np.isfinite(total)
        total = np.where(feasible & ~failed, total, self.penalty)
        return CostBreakdown(total=total, index=index, overshoot=overshoot, tv=tv,
                             feasible=feasible, failed=failed, n_runs=n_runs, sim_time=sim_time)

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

    def breakdown(self, X: ArrayLike, *, all_terms: bool = True) -> CostBreakdown:
        """:meth:`evaluate` of the controllers of the rows of ``X`` (physical)."""
        return self.evaluate(self.controllers(X), all_terms=all_terms)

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

    def describe(self) -> str:
        """One line: controller, plant, index, parameters."""
        ranges = ", ".join(f"{p.name} in [{p.low:g}, {p.high:g}]{' (log)' if p.scale == 'log' else ''}"
                           for p in self.parameters)
        return f"{self.controller} on {self.plant.name}, {self.index.upper()}; {ranges}"


# --------------------------------------------------------------------------- problems
def _problem(controller: str, params: Sequence[Parameter], plant: Plant | None, duration: float,
             scenarios: Sequence[Scenario] | None, options: dict[str, Any],
             fixed: Mapping[str, Any] | None = None) -> TuningProblem:
    """Build a standard problem; parameters named in ``fixed`` are not tuned."""
    fixed = {**dict(fixed or {}), **dict(options.pop("fixed", None) or {})}
    tuned = tuple(p for p in params if p.name not in fixed)
    return TuningProblem(
        controller, tuned, plant=plant if plant is not None else Linear3Plant(),
        scenarios=tuple(scenarios) if scenarios is not None else paper_scenarios(duration),
        fixed=fixed, **options,
    )


def pid_problem(plant: Plant | None = None, *, duration: float = 10.0,
                scenarios: Sequence[Scenario] | None = None, **options: Any) -> TuningProblem:
    """PID gains ``kp`` [0.5, 19], ``ki`` [1e-3, 10] 1/s, ``kd`` [1e-4, 0.05] s (log).

    The default ``PID()`` has ``ki = kd = 0``, which a log scale cannot hold;
    the lower bounds stand in for "off".

    ``kp`` stays below the P-only stability limit ``2 xi_h omega_h / Kv`` (about
    19.6 on Table 1); ``ki`` and ``kd`` can still destabilise the loop, which the
    cost penalises. ``options`` are further :class:`TuningProblem` fields; gains
    named in ``fixed`` are not tuned (likewise for every factory).
    """
    params = (Parameter("kp", 0.5, 19.0), Parameter("ki", 1e-3, 10.0), Parameter("kd", 1e-4, 0.05))
    return _problem("pid", params, plant, duration, scenarios, options)


def smc_problem(plant: Plant | None = None, *, switching: str = "sign", duration: float = 10.0,
                scenarios: Sequence[Scenario] | None = None, **options: Any) -> TuningProblem:
    """Paper SMC (Eq. 23): ``c1, c2, eps, k`` and the boundary layer ``phi`` if used.

    Bounds (log scale): ``c1`` [1e2, 1e5] 1/s^2 and ``c2`` [10, 1e3] 1/s (any
    positive pair is Hurwitz, so every candidate is valid), ``eps`` [1, 1e6]
    V/s^3 (a switching amplitude ``eps / b`` of 1.5 uV to 1.5 V on Table 1),
    ``k`` [1, 3e3] 1/s (``k ts > 2`` makes the discrete reaching law unstable;
    the cost penalises it) and, for ``switching`` "sat" or "tanh", ``phi``
    [0.1, 1e4] V/s^2. The hand-set defaults (``SMC()``) lie inside.
    """
    params = [Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("eps", 1.0, 1e6),
              Parameter("k", 1.0, 3e3)]
    if switching != "sign":
        params.append(Parameter("phi", 0.1, 1e4))
    return _problem("smc", params, plant, duration, scenarios, options, {"switching": switching})


def stsmc_problem(plant: Plant | None = None, *, duration: float = 10.0,
                  scenarios: Sequence[Scenario] | None = None, **options: Any) -> TuningProblem:
    """Super-twisting SMC: ``c1, c2`` as :func:`smc_problem`, ``k1`` [1, 1e4], ``k2`` [10, 1e7], ``k3`` [1, 3e3]."""
    params = (Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("k1", 1.0, 1e4),
              Parameter("k2", 10.0, 1e7), Parameter("k3", 1.0, 3e3))
    return _problem("stsmc", params, plant, duration, scenarios, options)


def ismc_problem(plant: Plant | None = None, *, duration: float = 10.0,
                 scenarios: Sequence[Scenario] | None = None, **options: Any) -> TuningProblem:
    """Integral SMC: ``c1, c2, k, eps`` and ``phi`` as :func:`smc_problem`."""
    params = (Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("k", 1.0, 3e3),
              Parameter("eps", 1.0, 1e6), Parameter("phi", 0.1, 1e4))
    return _problem("ismc", params, plant, duration, scenarios, options)


def tsmc_problem(plant: Plant | None = None, *, duration: float = 10.0,
                 scenarios: Sequence[Scenario] | None = None, **options: Any) -> TuningProblem:
    """Terminal SMC: ``lam`` [2, 500], ``beta`` [1, 1e5], ``gamma`` [1.05, 1.95] (linear),
    ``eta`` [1, 1e6], ``phi`` [1e-3, 10]."""
    params = (Parameter("lam", 2.0, 500.0), Parameter("beta", 1.0, 1e5),
              Parameter("gamma", 1.05, 1.95, "linear"), Parameter("eta", 1.0, 1e6),
              Parameter("phi", 1e-3, 10.0))
    return _problem("tsmc", params, plant, duration, scenarios, options)


#: The DSVSC search space (see :func:`dsvsc_problem`).
DSVSC_PARAMETERS: tuple[Parameter, ...] = (
    Parameter("lam", 0.5, 200.0),                 # real base pole -lam [1/s]
    Parameter("zeta", 0.05, 0.95, "linear"),      # damping of the base hydraulic pair
    Parameter("lam_fast", 0.5, 500.0),            # real pole of the p = 1 law [1/s]
    Parameter("zeta_fast", 0.05, 0.95, "linear"),  # damping of its hydraulic pair
    Parameter("Q2", 1e-6, 1.0),                   # Q = diag(1, Q2, Q3)
    Parameter("Q3", 1e-10, 1e-2),
    Parameter("q", 1e-3, 1e3),                    # weight of p in V
    Parameter("mu", 0.005, 0.9),                  # anti-windup width of r
    Parameter("mu0", 0.005, 0.99),                # r inside (alpha, beta)
    Parameter("P", 0.05, 20.0),                   # |p| <= P
)

_DSVSC_GAIN_NAMES = ("Q1", "Q2", "Q3", "q", "mu", "mu0", "P")


def _place(model: SystemParameters, poles: Sequence[complex]) -> NDArray[np.float64]:
    """``k`` with ``eig(A - B k^T) = poles`` on the DSVSC error model (Ackermann)."""
    import control

    from ehservo.control.dsvsc_design import error_model

    A, B = error_model(model.a2, model.a3, model.b)
    # single input: Ackermann's formula (python-control), 5x cheaper than
    # scipy.signal.place_poles and equal to it here (tests/test_tuning.py)
    return np.asarray(control.acker(A, B[:, None], poles), dtype=float).reshape(-1)


def _dsvsc_gains(model: SystemParameters, fixed: Mapping[str, float],
                 values: Mapping[str, float]) -> dict[str, float]:
    """DSVSC gains of a point of :data:`DSVSC_PARAMETERS` (``fixed`` fills the rest)."""
    from ehservo.control.dsvsc import DSVSC

    v = {**fixed, **values}
    k = _place(model, DSVSC.hydraulic_poles(v["lam"], v["zeta"], model))
    k_fast = _place(model, DSVSC.hydraulic_poles(v["lam_fast"], v["zeta_fast"], model))
    l = k_fast - k  # p = 1 gives the fast law, p = 0 the base law
    gains = {f"k{i + 1}": float(k[i]) for i in range(3)}
    gains.update({f"l{i + 1}": float(l[i]) for i in range(3)})
    gains["Q1"] = 1.0
    gains.update({name: float(v[name]) for name in _DSVSC_GAIN_NAMES if name in v})
    return gains


def dsvsc_point(controller: Any, model: SystemParameters | None = None) -> dict[str, float]:
    """The point of :data:`DSVSC_PARAMETERS` of a DSVSC (inverse of the problem's mapping).

    The closed-loop poles of ``A - B k^T`` and ``A - B (k + l)^T`` on the error
    model (numpy eigenvalues) give ``lam``, ``zeta``, ``lam_fast``, ``zeta_fast``;
    the other entries are copied. Raises ``ValueError`` if the controller is not
    of that form (poles other than one real pole and a pair of modulus
    ``omega_h``, or ``Q1 != 1``). Used to check that the hand-set default lies in
    the search box, so that "tuned beats default" compares like with like.

    Examples
    --------
    >>> from ehservo.control import DSVSC
    >>> pt = dsvsc_point(DSVSC())
    >>> sorted(pt) == sorted(p.name for p in DSVSC_PARAMETERS)
    True
    """
    from ehservo.control.dsvsc_design import error_model

    model = model if model is not None else SystemParameters()
    if controller.Q1 != 1.0:
        raise ValueError(f"Q1: the DSVSC problem normalises Q1 = 1 (got {controller.Q1!r})")
    A, B = error_model(model.a2, model.a3, model.b)
    out: dict[str, float] = {}
    for suffix, gain in (("", controller.k), ("_fast", controller.k + controller.l)):
        poles = np.linalg.eigvals(A - np.outer(B, gain))
        real = poles[np.abs(poles.imag) <= 1e-9 * np.abs(poles)]
        pair = poles[poles.imag > 1e-9 * np.abs(poles)]
        if real.size != 1 or pair.size != 1 or not math.isclose(abs(pair[0]), model.omega_h, rel_tol=1e-6):
            raise ValueError(f"k{suffix and ' + l'}: poles {np.round(poles, 6).tolist()} are not "
                             f"-lam and omega_h (-zeta +/- j sqrt(1 - zeta^2))")
        out[f"lam{suffix}"] = float(-real[0].real)
        out[f"zeta{suffix}"] = float(-pair[0].real / abs(pair[0]))
    for name in ("Q2", "Q3", "q", "mu", "mu0", "P"):
        out[name] = float(getattr(controller, name))
    return out


def dsvsc_problem(plant: Plant | None = None, *, duration: float = 10.0,
                  scenarios: Sequence[Scenario] | None = None, **options: Any) -> TuningProblem:
    """DSVSC (spec section 5): ``k`` and ``l`` by pole locations, ``Q``, ``q``, ``mu``, ``mu0``, ``P``.

    ``k`` is parametrised by the closed-loop poles of the base law ``v = -k^T x``
    on the error model, ``-lam`` and the hydraulic pair
    ``omega_h (-zeta +/- j sqrt(1 - zeta^2))`` (``DSVSC.hydraulic_poles``), and
    ``l = k_fast - k`` by those of the law at ``p = 1`` (``lam_fast``,
    ``zeta_fast``); the gains come from Ackermann's formula on the design
    model. Every candidate is then Hurwitz by construction (``A0`` has the
    chosen poles), so only a failed Lyapunov design (``R`` not positive
    definite) can make one infeasible. ``Q = diag(1, Q2, Q3)``: the overall
    scale of ``Q`` is fixed at ``Q1 = 1`` (scaling ``Q`` scales ``R``, which
    mostly duplicates ``q``). Bounds in :data:`DSVSC_PARAMETERS`; the hand-set
    default ``DSVSC()`` is of this form (:func:`dsvsc_point`). Names given in
    ``fixed`` (pole parameters or DSVSC gains ``Q1`` ... ``P``) are not tuned.
    """
    from functools import partial

    plant = plant if plant is not None else Linear3Plant()
    fixed = dict(options.pop("fixed", None) or {})
    model = options.get("model") or plant.params
    unknown = sorted(set(fixed) - {p.name for p in DSVSC_PARAMETERS} - set(_DSVSC_GAIN_NAMES))
    if unknown:
        raise ValueError(f"fixed: {', '.join(unknown)} cannot be fixed in the DSVSC problem; "
                         f"use pole parameters or {', '.join(_DSVSC_GAIN_NAMES)}")
    ctrl_fixed = {k: v for k, v in fixed.items() if k in _DSVSC_GAIN_NAMES}
    tuned = tuple(p for p in DSVSC_PARAMETERS if p.name not in fixed)
    gains_map = partial(_dsvsc_gains, model, fixed)
    return TuningProblem(
        "dsvsc", tuned, plant=plant,
        scenarios=tuple(scenarios) if scenarios is not None else paper_scenarios(duration),
        fixed=ctrl_fixed, gains_map=gains_map, **options,
    )


#: controller name -> problem factory ``f(plant=None, *, duration=10.0, scenarios=None, **options)``
PROBLEMS: dict[str, Callable[..., TuningProblem]] = {
    "pid": pid_problem,
    "smc": smc_problem,
    "stsmc": stsmc_problem,
    "ismc": ismc_problem,
    "tsmc": tsmc_problem,
    "dsvsc": dsvsc_problem,
}


def make_problem(controller: str, plant: Plant | None = None, **options: Any) -> TuningProblem:
    """The standard tuning problem of a controller (see :data:`PROBLEMS`).

    ``fixed`` gains given in ``options`` override the factory's; a fixed
    ``switching`` of the SMC selects whether ``phi`` is tuned.
    """
    if controller not in PROBLEMS:
        raise ValueError(
            f"controller: no tuning problem for {controller!r}; known: {', '.join(sorted(PROBLEMS))}"
        )
    factory = PROBLEMS[controller]
    fixed = dict(options.pop("fixed", None) or {})
    if controller == "smc" and "switching" in fixed:
        options["switching"] = fixed.pop("switching")
    if fixed:
        options["fixed"] = fixed
    return factory(plant, **options)


# --------------------------------------------------------------------------- optimizers
@dataclass(frozen=True)
class TuningProgress:
    """State of a tuning run after one batch of candidates (passed to ``callback``).

    Attributes
    ----------
    nit : int
        Batches evaluated so far (GWO iterations, DE generations incl. the
        initial population, random-search batches).
    nfev : int
        Candidates evaluated so far.
    budget : int
        ``n_agents * n_iter``.
    cost : float
        Best cost so far.
    x : ndarray
        Best physical parameter vector so far.
    """

    nit: int
    nfev: int
    budget: int
    cost: float
    x: NDArray[np.float64]


class _Objective:
    """Vectorised objective on the unit box that counts, times and records."""

    def __init__(self, problem: TuningProblem, budget: int, callback: Callable | None) -> None:
        self.problem = problem
        self.budget = budget
        self.callback = callback
        self.nfev = 0
        self.nit = 0
        self.n_runs = 0
        self.n_penalised = 0
        self.best = math.inf
        self.best_z = np.full(problem.dim, np.nan)
        self.history: list[float] = []
        self.nfev_history: list[int] = []
        self.sim_time = 0.0
        self.eval_time = 0.0
        self.stop = False

    def __call__(self, Z: NDArray[np.float64]) -> NDArray[np.float64]:
        t0 = time.perf_counter()
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        bd = self.problem.breakdown(self.problem.from_unit(Z), all_terms=False)
        values = bd.total
        self.sim_time += bd.sim_time
        self.n_runs += bd.n_runs
        self.n_penalised += int(np.count_nonzero(bd.penalised))
        self.nfev += values.size
        self.nit += 1
        j = int(np.argmin(values))  # first of equal minima
        if values[j] < self.best:
            self.best = float(values[j])
            self.best_z = Z[j].copy()
        self.history.append(self.best)
        self.nfev_history.append(self.nfev)
        self.eval_time += time.perf_counter() - t0
        if self.callback is not None:
            progress = TuningProgress(nit=self.nit, nfev=self.nfev, budget=self.budget,
                                      cost=self.best, x=self.problem.from_unit(self.best_z))
            try:
                if self.callback(progress):
                    self.stop = True
            except StopIteration:
                self.stop = True
        return values


@dataclass(frozen=True)
class TuningResult:
    """Result of :func:`tune`.

    Attributes
    ----------
    x : ndarray, shape (dim,)
        Best physical parameter vector.
    z : ndarray, shape (dim,)
        Its unit-box coordinates (what the optimizer saw).
    cost : float
        Its cost ``J``.
    controller : Controller
        The controller built from ``x``.
    method : str
        "gwo", "de" or "random".
    history : ndarray, shape (nit,)
        Best cost so far after each batch (non-increasing).
    nfev_history : ndarray, shape (nit,)
        Candidates evaluated after each batch.
    nfev : int
        Candidates evaluated (cost-function evaluations; each one simulates
        every scenario), ``n_agents * n_iter`` unless stopped early.
    n_runs : int
        Closed-loop runs executed (penalised-before-simulation candidates
        excluded), at most ``nfev * len(problem.scenarios)``.
    n_penalised : int
        Candidates that got the penalty.
    nit : int
        Batches evaluated.
    n_agents, n_iter : int
        The requested population and iteration count.
    seed : int or None
        The ``rng`` argument when it was an int.
    wall_time : float
        Total wall time of the run [s].
    sim_time : float
        Of which inside ``simulate_batch`` [s].
    cost_time : float
        Of which inside the cost function but outside the simulations
        (building controllers, metrics) [s].
    success : bool
        The whole budget was used and a feasible candidate was found.
    message : str
        Why the run stopped.
    problem : TuningProblem
        The problem solved.
    """

    x: NDArray[np.float64]
    z: NDArray[np.float64]
    cost: float
    controller: Controller | None
    method: str
    history: NDArray[np.float64]
    nfev_history: NDArray[np.int64]
    nfev: int
    n_runs: int
    n_penalised: int
    nit: int
    n_agents: int
    n_iter: int
    seed: int | None
    wall_time: float
    sim_time: float
    cost_time: float
    success: bool
    message: str
    problem: TuningProblem = field(repr=False)

    @property
    def optimizer_time(self) -> float:
        """Wall time of the optimizer itself (outside the cost function) [s]."""
        return max(self.wall_time - self.sim_time - self.cost_time, 0.0)

    @property
    def overhead_fraction(self) -> float:
        """Share of the wall time not spent simulating (optimizer + cost bookkeeping)."""
        return (self.wall_time - self.sim_time) / self.wall_time if self.wall_time > 0 else 0.0

    def gains(self) -> dict[str, Any]:
        """The tuned controller gains (fixed gains included)."""
        return self.controller.gains() if self.controller is not None else {}

    def summary(self) -> str:
        """A few lines for humans."""
        gains = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in self.gains().items())
        return (
            f"{self.method}: {self.problem.describe()}\n"
            f"best cost {self.cost:.6g} after {self.nfev} candidates ({self.n_runs} runs, "
            f"{self.n_penalised} penalised); {gains}\n"
            f"wall {self.wall_time:.2f} s: simulation {self.sim_time:.2f} s, cost bookkeeping "
            f"{self.cost_time:.2f} s, optimizer {self.optimizer_time:.3f} s "
            f"(overhead {100 * self.overhead_fraction:.1f} %)"
        )


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: must be an integer >= 1 (got {value!r})")
    return int(value)


def tune(
    problem: TuningProblem,
    method: str = "gwo",
    *,
    n_agents: int = 30,
    n_iter: int = 100,
    rng: None | int | np.random.Generator = None,
    callback: Callable[[TuningProgress], Any] | None = None,
    **options: Any,
) -> TuningResult:
    """Minimise the problem's cost with GWO, differential evolution or random search.

    Parameters
    ----------
    problem : TuningProblem
        What to tune.
    method : {"gwo", "de", "random"}
        ``"gwo"``: :func:`ehservo.optimize.gwo.minimize` (``vectorized=True``; ``options``
        are passed on, e.g. ``leader_update``). ``"de"``:
        :func:`scipy.optimize.differential_evolution` with an initial population
        of ``n_agents`` uniform points and ``n_iter - 1`` generations,
        ``updating="deferred"``, ``vectorized=True``, ``polish=False``,
        ``tol=0`` (``options`` are passed on, e.g. ``strategy``, ``mutation``,
        ``recombination``; scipy's defaults otherwise). ``"random"``: ``n_iter``
        batches of ``n_agents`` points uniform in the search box.
    n_agents, n_iter : int
        Population size and iterations: the budget is ``n_agents * n_iter``
        candidates for every method (DE needs ``n_agents >= 5``).
    rng : None, int or numpy.random.Generator
        Random source of the optimizer (an int gives bit-identical results).
        The sensor noise is seeded separately by ``problem.noise_seed``.
    callback : callable, optional
        ``callback(TuningProgress)`` after every batch; returning True (or
        raising StopIteration) stops the run at the end of that batch (for DE at
        the end of the current generation).

    Returns
    -------
    TuningResult
    """
    if not isinstance(problem, TuningProblem):
        raise ValueError(f"problem: must be a TuningProblem (got {type(problem).__name__})")
    if method not in METHODS:
        raise ValueError(f"method: must be one of {', '.join(METHODS)} (got {method!r})")
    n_agents = _positive_int("n_agents", n_agents)
    n_iter = _positive_int("n_iter", n_iter)
    if method == "de" and n_agents < 5:
        raise ValueError(f"n_agents: differential evolution needs at least 5 (got {n_agents})")
    if callback is not None and not callable(callback):
        raise ValueError("callback: must be callable or None")
    seed = int(rng) if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) else None
    try:
        gen = np.random.default_rng(rng)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"rng: must be None, an int >= 0 or a numpy.random.Generator ({exc})") from None

    budget = n_agents * n_iter
    obj = _Objective(problem, budget, callback)
    t_start = time.perf_counter()
    if method == "gwo":
        from ehservo.optimize.gwo import minimize

        minimize(obj, problem.unit_bounds, n_agents=n_agents, n_iter=n_iter, rng=gen,
                 vectorized=True, callback=lambda _res: obj.stop, **options)
    elif method == "de":
        from scipy.optimize import differential_evolution

        init = -1.0 + 2.0 * gen.random((n_agents, problem.dim))
        if n_iter > 1:
            differential_evolution(
                lambda ZT: obj(np.asarray(ZT).T), problem.unit_bounds, init=init,
                maxiter=n_iter - 1, polish=False, tol=0.0, atol=0.0, updating="deferred",
                vectorized=True, rng=gen, callback=lambda *_a, **_k: obj.stop, **options,
            )
        else:
            obj(init)
    else:
        if options:
            raise ValueError(f"options: random search takes none (got {', '.join(options)})")
        for _ in range(n_iter):
            obj(-1.0 + 2.0 * gen.random((n_agents, problem.dim)))
            if obj.stop:
                break
    wall = time.perf_counter() - t_start

    found = math.isfinite(obj.best) and obj.best < problem.penalty
    x = problem.from_unit(obj.best_z) if np.all(np.isfinite(obj.best_z)) else np.full(problem.dim, np.nan)
    controller = problem.to_controller(x) if found else None
    if obj.stop:
        message, success = "callback requested stop", False
    elif not found:
        message, success = "no feasible candidate was found", False
    elif obj.nfev < budget:
        message, success = f"stopped after {obj.nfev} of {budget} candidates", False
    else:
        message, success = f"budget of {budget} candidates used", True
    return TuningResult(
        x=x, z=obj.best_z.copy(), cost=float(obj.best), controller=controller, method=method,
        history=np.array(obj.history), nfev_history=np.array(obj.nfev_history, dtype=np.int64),
        nfev=obj.nfev, n_runs=obj.n_runs, n_penalised=obj.n_penalised, nit=obj.nit,
        n_agents=n_agents, n_iter=n_iter, seed=seed, wall_time=wall, sim_time=obj.sim_time,
        cost_time=obj.eval_time - obj.sim_time, success=success, message=message, problem=problem,
    )


def compare(
    problem: TuningProblem,
    methods: Sequence[str] = METHODS,
    seeds: Sequence[int] = (1, 2, 3, 4, 5),
    *,
    n_agents: int = 30,
    n_iter: int = 100,
    progress: Callable[[str, int, TuningResult], Any] | None = None,
) -> dict[str, list[TuningResult]]:
    """Run :func:`tune` for every method and seed at the same budget.

    Returns ``{method: [result per seed]}``; ``progress(method, seed, result)``
    is called after each run.
    """
    out: dict[str, list[TuningResult]] = {}
    for method in methods:
        out[method] = []
        for seed in seeds:
            res = tune(problem, method, n_agents=n_agents, n_iter=n_iter, rng=int(seed))
            out[method].append(res)
            if progress is not None:
                progress(method, int(seed), res)
    return out


def comparison_table(results: Mapping[str, Sequence[TuningResult]], *, scale: float = 1.0,
                     unit: str = "") -> str:
    """Markdown table of final best costs per method (mean, std, median, best, worst).

    ``scale`` multiplies the costs for display (e.g. 1e3 for mm s); also shown:
    the cost at a quarter and at half of the budget (median over seeds) and
    the mean wall time.
    """
    label = f" [{unit}]" if unit else ""
    lines = [
        f"| method | runs | candidates | mean{label} | std | median | best | worst | "
        f"median at 25 % | median at 50 % | mean wall [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for method, runs in results.items():
        final = np.array([r.cost for r in runs]) * scale

        def at(frac: float) -> float:
            vals = []
            for r in runs:
                target = frac * r.n_agents * r.n_iter
                k = int(np.searchsorted(r.nfev_history, target))
                vals.append(r.history[min(k, len(r.history) - 1)])
            return float(np.median(vals)) * scale

        std = float(np.std(final, ddof=1)) if final.size > 1 else 0.0
        lines.append(
            f"| {method} | {len(runs)} | {runs[0].nfev} | {np.mean(final):.5g} | {std:.3g} | "
            f"{np.median(final):.5g} | {np.min(final):.5g} | {np.max(final):.5g} | "
            f"{at(0.25):.5g} | {at(0.5):.5g} | {np.mean([r.wall_time for r in runs]):.2f} |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- output files
def _toml_value(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_toml_value(v) for v in np.asarray(value).tolist()] if isinstance(value, np.ndarray) \
            else [_toml_value(v) for v in value]
    return value


def write_tuned_toml(result: TuningResult, path: str | Path, *, command: str = "",
                     date: str | None = None) -> Path:
    """Write a params file ``ehservo simulate --params`` can run.

    Tables: ``[controller]`` (kind, gains), ``[plant]`` when the plant's
    parameters differ from Table 1, ``[estimator]`` / ``[daq]`` when the problem
    set them explicitly, and ``[tuning]`` (ignored by the reader): command,
    method, seed, cost, index, budget, scenarios, date (UTC, ISO 8601).
    """
    import tomli_w

    from ehservo import __version__

    if result.controller is None:
        raise ValueError("result: no feasible controller to write")
    problem = result.problem
    data: dict[str, Any] = {
        "controller": {"kind": result.controller.name,
                       "gains": {k: _toml_value(v) for k, v in result.controller.gains().items()}},
    }
    if problem.plant.params != SystemParameters():
        data["plant"] = problem.plant.params.to_dict()
    if problem.estimator is not None:
        data["estimator"] = {k: _toml_value(v) for k, v in problem.estimator.to_dict().items()}
    if problem.daq is not None:
        data["daq"] = {k: _toml_value(v) for k, v in problem.daq.to_dict().items()}
    tuning: dict[str, Any] = {
        "command": command,
        "method": result.method,
        "plant": problem.plant.name,
        "index": problem.index,
        "cost": float(result.cost),
        "overshoot_weight": problem.overshoot_weight,
        "tv_weight": problem.tv_weight,
        "agents": result.n_agents,
        "iterations": result.n_iter,
        "candidates": result.nfev,
        "scenarios": [s.name for s in problem.scenarios],
        "durations_s": [s.duration for s in problem.scenarios],
        "noise_seed": int(problem.noise_seed),
        "date": date or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "ehservo": __version__,
    }
    if result.seed is not None:
        tuning["seed"] = result.seed
    data["tuning"] = tuning
    path = Path(path)
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def write_convergence_csv(result: TuningResult, path: str | Path) -> Path:
    """``iteration,nfev,best_cost``, one row per batch."""
    path = Path(path)
    it = np.arange(1, result.nit + 1)
    data = np.column_stack([it, result.nfev_history, result.history])
    np.savetxt(path, data, delimiter=",", header="iteration,nfev,best_cost", comments="",
               fmt=["%d", "%d", "%.12g"])
    return path


def plot_convergence(results: Mapping[str, Sequence[TuningResult]] | TuningResult,
                     path: str | Path | None = None, *, title: str | None = None,
                     scale: float = 1.0, unit: str = "", relative_to: float | None = None,
                     floor: float = 1e-7, ax=None):
    """Best cost so far versus candidates evaluated (log scale).

    ``results`` is one result, or ``{label: [results]}``; for several runs per
    label the median is drawn with the min-max band over the runs. With
    ``relative_to = J*`` (e.g. the best cost any run found) the excess
    ``J / J* - 1`` is drawn instead, floored at ``floor``: it separates methods
    whose costs agree to a fraction of a percent.
    """
    from ehservo.sim.plotting import _pyplot

    plt = _pyplot()
    if isinstance(results, TuningResult):
        results = {results.method: [results]}
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
    else:
        fig = ax.figure
    for label, runs in results.items():
        n = min(len(r.history) for r in runs)
        H = np.array([r.history[:n] for r in runs])
        if relative_to is not None:
            H = np.maximum(H / relative_to - 1.0, floor)
        else:
            H = H * scale
        nf = runs[0].nfev_history[:n]
        line, = ax.step(nf, np.median(H, axis=0), where="post", lw=1.4,
                        label=f"{label} (median of {len(runs)})" if len(runs) > 1 else label)
        if len(runs) > 1:
            ax.fill_between(nf, H.min(axis=0), H.max(axis=0), alpha=0.2, step="post",
                            color=line.get_color(), lw=0)
    ax.set_yscale("log")
    ax.set_xlabel("candidates evaluated")
    if relative_to is not None:
        ax.set_ylabel("excess cost J / J* - 1")
    else:
        ax.set_ylabel(f"best cost{f' [{unit}]' if unit else ''}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    if own and path is not None:
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig
