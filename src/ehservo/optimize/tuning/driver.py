"""The tuning driver: :func:`tune` minimises a problem's cost, :func:`compare` repeats it over seeds.

:func:`tune` minimises the cost of a :class:`~ehservo.optimize.tuning.problem.TuningProblem`
with the Grey Wolf Optimizer (:mod:`ehservo.optimize.gwo`, the paper's choice),
:func:`scipy.optimize.differential_evolution` or uniform random search, all at
the same budget of candidate evaluations, and returns a :class:`TuningResult`.

Search space
------------
The optimizers search the unit box ``z in [-1, 1]^dim``; each
:class:`~ehservo.control.space.Parameter` maps ``z`` to its physical range,
linearly or logarithmically. The GWO update pulls the pack towards the origin
of the space it searches (``docs/gwo.md``, "origin bias"); in the unit box the
origin is the (geometric) centre of the bounds, not a corner, and the same box
is handed to differential evolution and random search so that the comparison is fair.

Budget
------
``n_agents * n_iter`` candidate evaluations for every method: GWO evaluates
``n_agents`` wolves per iteration; differential evolution gets an initial
population of ``n_agents`` (uniform in the box) plus ``n_iter - 1`` generations
of ``n_agents`` trial vectors (``updating="deferred"``, ``polish=False``, no
early convergence stop); random search draws ``n_iter`` batches of
``n_agents``. The candidates are counted here, not taken from scipy's ``nfev``
(which counts calls when vectorised).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ehservo.control import Controller
from ehservo.optimize.tuning.problem import TuningProblem

__all__ = ["METHODS", "TuningProgress", "TuningResult", "tune", "compare"]

#: selectable optimizers of :func:`tune`
METHODS: tuple[str, ...] = ("gwo", "de", "random")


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
        self.best_feasible = False  # the best candidate met every constraint and was not penalised
        self.best_z = np.full(problem.dim, np.nan)
        self.history: list[float] = []
        self.nfev_history: list[int] = []
        self.sim_time = 0.0
        self.eval_time = 0.0
        self.stop = False

    def __call__(self, Z: NDArray[np.float64], bound: float | None = None) -> NDArray[np.float64]:
        t0 = time.perf_counter()
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        bd = self.problem.breakdown(self.problem.from_unit(Z), all_terms=False, bound=bound)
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
            bad = bd.penalised if bd.violated is None else bd.penalised | bd.violated
            self.best_feasible = not bool(bad[j])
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


def _search(obj: _Objective, problem: TuningProblem, method: str, gen: np.random.Generator, n_agents: int,
            n_iter: int, options: Mapping[str, Any]) -> None:
    """Run one optimizer on the unit box of ``problem`` through the counting objective ``obj``."""
    if method == "gwo":
        from ehservo.optimize.gwo import minimize

        minimize(obj, problem.unit_bounds, n_agents=n_agents, n_iter=n_iter, rng=gen,
                 vectorized=True, callback=lambda _res: obj.stop, **{"prune": True, **options})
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
        extra = [k for k in options if k != "prune"]
        if extra:
            raise ValueError(f"options: random search takes only prune (got {', '.join(extra)})")
        prune = options.get("prune", True)
        if not isinstance(prune, bool):
            raise ValueError(f"prune: must be True or False (got {prune!r})")
        for _ in range(n_iter):  # only a candidate below the best so far matters: the rest is pruned
            obj(-1.0 + 2.0 * gen.random((n_agents, problem.dim)), bound=obj.best if prune else None)
            if obj.stop:
                break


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
        ``"gwo"``: :func:`ehservo.optimize.gwo.minimize` (``vectorized=True``, ``prune=True``;
        ``options`` are passed on, e.g. ``leader_update``, ``prune=False``). ``"de"``:
        :func:`scipy.optimize.differential_evolution` with an initial population
        of ``n_agents`` uniform points and ``n_iter - 1`` generations,
        ``updating="deferred"``, ``vectorized=True``, ``polish=False``,
        ``tol=0`` (``options`` are passed on, e.g. ``strategy``, ``mutation``,
        ``recombination``; scipy's defaults otherwise). ``"random"``: ``n_iter``
        batches of ``n_agents`` points uniform in the search box (``prune=True``: a
        candidate is dropped from the remaining scenarios once it costs more than the
        best so far; ``options`` may only be ``prune=False``).

        Pruning (GWO and random search) skips a candidate's remaining scenarios once
        its partial cost exceeds what it would need to matter (the delta wolf's
        cost, the best so far): the search, its history and its result are bit for
        bit those without it (``TuningProblem.evaluate``, ``bound``); only
        ``n_runs`` and the time are smaller.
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
    _search(obj, problem, method, gen, n_agents, n_iter, options)
    wall = time.perf_counter() - t_start

    found = math.isfinite(obj.best) and obj.best < problem.penalty and obj.best_feasible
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
