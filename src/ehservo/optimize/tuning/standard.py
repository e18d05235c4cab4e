"""The standard tuning problem of a controller, built from the search space its class declares.

:func:`make_problem` turns a controller's ``search_space`` (:mod:`ehservo.control.space`)
into a :class:`~ehservo.optimize.tuning.problem.TuningProblem`: the tuned parameters (those
not fixed), the paper's scenarios, the controller's default constraints
(:func:`~ehservo.optimize.tuning.constraints.default_constraints`) and, for a mapped space
such as the DSVSC's poles, the map from the space's parameters to gains.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

from ehservo.control import CONTROLLERS
from ehservo.control.space import class_defaults
from ehservo.model.base import Plant
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.optimize.tuning.constraints import default_constraints
from ehservo.optimize.tuning.problem import TuningProblem
from ehservo.optimize.tuning.scenarios import Scenario, paper_scenarios

__all__ = ["tunable_controllers", "make_problem"]


def tunable_controllers() -> tuple[str, ...]:
    """Names of the registered controllers that declare a ``search_space``, sorted."""
    return tuple(sorted(name for name, cls in CONTROLLERS.items() if cls.search_space is not None))


def _mapped_gains(to_gains: Callable, model: SystemParameters, fixed: Mapping[str, Any],
                  values: Mapping[str, float]) -> dict[str, Any]:
    return to_gains(model, {**fixed, **values})


def make_problem(controller: str, plant: Plant | None = None, *, duration: float = 10.0,
                 scenarios: Sequence[Scenario] | None = None, fixed: Mapping[str, Any] | None = None,
                 **options: Any) -> TuningProblem:
    """The standard tuning problem of a controller, from the class's ``search_space``.

    Parameters
    ----------
    controller : str
        A name in :data:`ehservo.control.CONTROLLERS` whose class declares a
        ``search_space`` (:func:`tunable_controllers`).
    plant : Plant, optional
        Default the third-order linear model.
    duration : float
        Length of each of :func:`paper_scenarios` [s] (ignored with ``scenarios``).
    scenarios : sequence of Scenario, optional
    fixed : mapping, optional
        Gains (or, for a mapped space such as the DSVSC's poles, space
        parameters and ``fixable`` gains) that are not tuned. A fixed
        ``switching`` of the SMC selects whether ``phi`` is tuned.
    **options
        Further :class:`TuningProblem` fields (``index``, ``model``, ``estimator``,
        ``noise_seeds`` ...). ``constraints`` defaults to
        :func:`~ehservo.optimize.tuning.constraints.default_constraints` (pass
        ``()`` for none).
    """
    cls = CONTROLLERS.get(controller)
    if cls is None or cls.search_space is None:
        raise ValueError(
            f"controller: no tuning problem for {controller!r}; known: {', '.join(tunable_controllers())}"
        )
    space = cls.search_space
    plant = plant if plant is not None else Linear3Plant()
    fixed = dict(fixed or {})
    tuned = space.tuned(fixed, class_defaults(cls))
    if not tuned:
        raise ValueError(f"fixed: {', '.join(sorted(fixed))} fix every tuned gain of {controller} "
                         f"({', '.join(space.names)}); nothing is left to tune")
    scen = tuple(scenarios) if scenarios is not None else paper_scenarios(duration)
    if options.get("constraints") is None:
        options["constraints"] = default_constraints(controller, plant, scen)
    if space.to_gains is None:
        return TuningProblem(controller, tuned, plant=plant, scenarios=scen, fixed=fixed, **options)
    unknown = sorted(set(fixed) - set(space.names) - set(space.fixable))
    if unknown:
        raise ValueError(f"fixed: {', '.join(unknown)} cannot be fixed in the {controller} problem; "
                         f"use {', '.join(space.names)} or {', '.join(space.fixable)}")
    model = options.get("model") or plant.params
    ctrl_fixed = {k: v for k, v in fixed.items() if k in space.fixable}
    return TuningProblem(controller, tuned, plant=plant, scenarios=scen, fixed=ctrl_fixed,
                         gains_map=partial(_mapped_gains, space.to_gains, model, fixed), **options)
