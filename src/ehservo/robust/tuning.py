"""Robust tuning: the cost of a candidate is a statistic of its cost over sampled plants.

``RobustTuningProblem`` is a ``TuningProblem`` whose cost, for each candidate
``x``, is

    J_rob(x) = stat_j J(x; plant_j),   stat in {mean, p95, max}

where ``J(x; plant_j)`` is the ordinary tuning cost (``TuningProblem.evaluate``:
error index summed over the scenarios, plus the optional overshoot and
total-variation terms, ``penalty`` if infeasible or failed) with the plant
replaced by the j-th sampled plant and the controller *designed on the
nominal model* (``model = base.design_model`` for every plant). The sampled
plants (``sample_design`` over an ``UncertaintySpace``, draws with invalid
parameters left out) and the sensor-noise seed are fixed when the problem is
made, so every candidate meets the same plants and the same noise (common
random numbers): ``J_rob`` is a deterministic function of the gains and the
optimizers of ``ehservo.optimize`` (``tune``) use it unchanged.

Each call evaluates the whole population on every sampled plant: one
``evaluate`` per plant, i.e. one ``simulate_batch`` of all candidates per plant
and scenario. With an executor (``DaskExecutor``) the plants are split over
the workers, one task per group of plants.

``p95`` is ``numpy.quantile(..., 0.95)`` (linear interpolation) over the
plants.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ehservo.control import Controller
from ehservo.model.base import Plant
from ehservo.optimize.tuning import CostBreakdown, TuningProblem
from ehservo.robust.design import sample_design
from ehservo.robust.executor import set_numba_threads
from ehservo.robust.uncertainty import UncertaintySpace

__all__ = ["STATISTICS", "RobustTuningProblem", "robust_constraints", "robust_problem", "sampled_plants", "statistic", "valid_plants"]

#: selectable statistics over the sampled plants
STATISTICS: tuple[str, ...] = ("mean", "p95", "max")


def statistic(values: np.ndarray, stat: str) -> np.ndarray:
    """``stat`` over the last axis of ``values`` (shape ``(n, P)`` -> ``(n,)``)."""
    if stat == "mean":
        return np.mean(values, axis=-1)
    if stat == "p95":
        return np.quantile(values, 0.95, axis=-1)
    if stat == "max":
        return np.max(values, axis=-1)
    raise ValueError(f"statistic: must be one of {', '.join(STATISTICS)} (got {stat!r})")


def sampled_plants(base: Plant, space: UncertaintySpace, n: int, *, seed: int,
                   method: str = "sobol", ts: float = 1e-3) -> tuple[Plant, ...]:
    """The valid plants among ``n`` design samples of ``space`` around ``base``."""
    design = sample_design(space, n, seed=seed, method=method)
    plants = tuple(plant for _, plant in valid_plants(base, space, design.values, ts=ts))
    if not plants:
        raise ValueError(f"uncertainty: none of the {n} sampled plants has valid parameters")
    return plants


def valid_plants(base: Plant, space: UncertaintySpace, rows, *, ts: float = 1e-3) -> list[tuple[int, Plant]]:
    """``(row index, plant)`` for each design row whose plant has valid parameters (packs at ``ts``)."""
    out = []
    for i, row in enumerate(rows):
        try:
            plant = space.apply(base, row)
            plant.pack(base.params, ts)
        except (ValueError, ArithmeticError):
            continue
        out.append((i, plant))
    return out


def _nominal_on(problem: TuningProblem, plant: Plant) -> TuningProblem:
    """``problem`` simulated on ``plant``, still designed on the nominal model."""
    return dataclasses.replace(problem, plant=plant, model=problem.design_model)


def _evaluate_plants(job: tuple) -> list[CostBreakdown]:
    """Task: the cost breakdown of ``controllers`` on each of ``plants`` (nominal design)."""
    problem, plants, controllers, numba_threads, all_terms = job
    if numba_threads is not None:
        set_numba_threads(numba_threads)
    return [_nominal_on(problem, p).evaluate(controllers, all_terms=all_terms) for p in plants]


@dataclass(frozen=True)
class RobustTuningProblem(TuningProblem):
    """A tuning problem whose cost is a statistic over sampled plants (module docstring).

    Parameters (beyond ``TuningProblem``'s)
    ---------------------------------------
    sampled : tuple of Plant
        The plants every candidate is simulated on (``plant`` stays the
        nominal one: the design model and the defaults of estimator and DAQ).
    stat : {"mean", "p95", "max"}
        Statistic of the per-plant costs.
    executor : DaskExecutor, optional
        Where to run the plants (default: in this process). Not compared.
    uncertainty, sample_seed, design : optional
        Where ``sampled`` came from (the ``--vary`` items, the design seed and
        method), for the tuning record; :func:`robust_problem` sets them.
    """

    sampled: tuple[Plant, ...] = ()
    stat: str = "mean"
    executor: Any = field(default=None, compare=False, repr=False)
    uncertainty: str = ""
    sample_seed: int | None = None
    design: str = "sobol"

    def __post_init__(self) -> None:
        super().__post_init__()
        sampled = tuple(self.sampled)
        if not sampled or not all(isinstance(p, Plant) and type(p) is type(self.plant) for p in sampled):
            raise ValueError(f"sampled: need at least one plant of the problem's type ({self.plant.name})")
        object.__setattr__(self, "sampled", sampled)
        if self.stat not in STATISTICS:
            raise ValueError(f"stat: must be one of {', '.join(STATISTICS)} (got {self.stat!r})")

    @property
    def nominal_problem(self) -> TuningProblem:
        """The ordinary problem on the nominal plant."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(TuningProblem) if f.init}
        return TuningProblem(**fields)

    def per_plant(self, controllers: Sequence[Controller | None], *,
                  all_terms: bool = False) -> list[CostBreakdown]:
        """The ordinary breakdown of ``controllers`` on each sampled plant, in plant order
        (``all_terms`` as for ``TuningProblem.evaluate``; default the optimizers' fast path)."""
        base = self.nominal_problem
        ex = self.executor
        if ex is None:
            return _evaluate_plants((base, self.sampled, list(controllers), None, all_terms))
        groups = np.array_split(np.arange(len(self.sampled)), max(1, min(ex.info.n_workers, len(self.sampled))))
        jobs = [(base, tuple(self.sampled[i] for i in g), list(controllers), ex.numba_threads, all_terms)
                for g in groups if g.size]
        parts: dict[int, list[CostBreakdown]] = dict(ex.map_unordered(_evaluate_plants, jobs))
        for part in parts.values():
            if isinstance(part, Exception):  # not a candidate's fault: the cost cannot be computed
                raise part
        return [bd for i in range(len(jobs)) for bd in parts[i]]

    def evaluate(self, controllers: Sequence[Controller | None], *, all_terms: bool = True,
                 bound: Any = None) -> CostBreakdown:
        """``stat`` of the per-plant costs; per-scenario terms are their means over the plants.

        A candidate is feasible if it is on every plant (the design is on the
        nominal model, so it is the same everywhere) and failed if it failed
        on any plant (its cost there is ``penalty``, which the statistic
        carries). ``bound`` (the optimizer's pruning) is accepted and not used:
        every candidate runs on every plant and scenario (its exact cost is
        always a valid answer).
        """
        parts = self.per_plant(controllers, all_terms=all_terms)
        totals = np.stack([bd.total for bd in parts], axis=-1)
        with np.errstate(invalid="ignore"):
            terms = {name: {s: np.mean(np.stack([getattr(bd, name)[s] for bd in parts], axis=-1), axis=-1)
                            for s in parts[0].index} for name in ("index", "overshoot", "tv")}
        # constraints: a design margin is the same on every plant (nominal design), a run margin is
        # the smallest over the plants; a candidate violates a constraint if it does on any plant
        names = [k for bd in parts for k in bd.margins]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN: not evaluated anywhere
            margins = {k: np.fmin.reduce([bd.margins[k] for bd in parts if k in bd.margins])
                       for k in dict.fromkeys(names)}
        flags = [bd.violated for bd in parts if bd.violated is not None]
        return CostBreakdown(
            total=statistic(totals, self.stat), index=terms["index"], overshoot=terms["overshoot"],
            tv=terms["tv"], feasible=np.logical_and.reduce([bd.feasible for bd in parts]),
            failed=np.logical_or.reduce([bd.failed for bd in parts]),
            n_runs=sum(bd.n_runs for bd in parts), sim_time=sum(bd.sim_time for bd in parts),
            margins=margins, violated=np.logical_or.reduce(flags) if flags else None,
        )

    def describe(self) -> str:
        """One line: the nominal problem plus the robust statistic."""
        return f"{super().describe()}; robust {self.stat} over {len(self.sampled)} sampled plants"


def robust_constraints(problem: TuningProblem, plants: Sequence[Plant]) -> tuple:
    """The problem's constraints, each as strict as the sampled plants require.

    The DSVSC's guaranteed step (the nominal model, the scenarios' steps) and the clamp
    limit (checked on every plant's runs) are the same; the SMC's switching bound
    (``SwitchingBound``, the matched disturbance of the plant's friction over the
    scenarios' motion) is raised to the largest bound of the sampled plants, so that a
    robust-tuned SMC still dominates the disturbance of every plant it is tuned for
    (with ``coulomb_force=50..250N`` the bound grows from 0.029 V at the nominal 100 N
    to about 0.1 V).
    """
    from ehservo.optimize.tuning.constraints import SwitchingBound, bench_disturbance

    out = []
    for con in problem.constraints:
        if isinstance(con, SwitchingBound):
            bounds = [d.total_v for d in (bench_disturbance(p, problem.scenarios) for p in plants) if d is not None]
            if bounds and max(bounds) > con.min_amplitude:
                con = dataclasses.replace(con, min_amplitude=float(max(bounds)))
        out.append(con)
    return tuple(out)


def robust_problem(problem: TuningProblem, space: UncertaintySpace, n: int, *, seed: int = 1,
                   stat: str = "mean", method: str = "sobol", executor: Any = None) -> RobustTuningProblem:
    """Wrap ``problem`` into its robust version over ``n`` sampled plants (module docstring)."""
    plants = sampled_plants(problem.plant, space, n, seed=seed, method=method, ts=problem.ts)
    fields = {f.name: getattr(problem, f.name) for f in dataclasses.fields(TuningProblem) if f.init}
    fields["constraints"] = robust_constraints(problem, plants)
    return RobustTuningProblem(**fields, sampled=plants, stat=stat, executor=executor, uncertainty=space.spec(),
                               sample_seed=int(seed), design=method)
