"""Controller tuning by closed-loop simulation (``ehservo tune``, ``docs/tuning.md``).

* :mod:`~ehservo.optimize.tuning.problem`: :class:`TuningProblem` (parameters ->
  controller -> runs -> cost), :class:`Scenario`, :class:`CostBreakdown`, and
  :func:`make_problem`, the standard problem of any controller built from the
  ``search_space`` its class declares (:mod:`ehservo.control.space`), in
  :mod:`~ehservo.optimize.tuning.standard`;
* :mod:`~ehservo.optimize.tuning.driver`: :func:`tune` (GWO, differential
  evolution or random search at one budget), :func:`compare`, :class:`TuningResult`;
* :mod:`~ehservo.optimize.tuning.output`: the params TOML, the convergence CSV
  and plot, the Markdown comparison table.

Examples
--------
>>> from ehservo.optimize.tuning import make_problem, tune
>>> prob = make_problem("pid", duration=2.0)
>>> res = tune(prob, n_agents=4, n_iter=2, rng=1)
>>> res.nfev, res.nit, len(res.history)
(8, 2, 2)
>>> res.controller.name, bool(res.cost == prob.cost(res.x))
('pid', True)
"""

from ehservo.control.space import Parameter
from ehservo.optimize.tuning.driver import METHODS, TuningProgress, TuningResult, compare, tune
from ehservo.optimize.tuning.output import (comparison_table, plot_convergence, write_convergence_csv,
                                            write_tuned_toml)
from ehservo.optimize.tuning.problem import (INDICES, TUNING_TOL, CostBreakdown, Scenario, TuningProblem,
                                             paper_scenarios, validation_scenarios)
from ehservo.optimize.tuning.standard import make_problem, tunable_controllers

__all__ = [
    "INDICES", "TUNING_TOL", "METHODS", "Parameter", "Scenario", "CostBreakdown", "TuningProblem",
    "TuningProgress", "TuningResult", "paper_scenarios", "validation_scenarios", "tunable_controllers", "make_problem",
    "tune", "compare", "comparison_table", "write_tuned_toml", "write_convergence_csv", "plot_convergence",
]
