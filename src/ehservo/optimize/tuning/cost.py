"""The terms of the tuning cost (``problem.py``, "Cost"; docs/equations.md §6) of a batch of runs.

``I_s`` (the error index, :func:`ehservo.analysis.metrics.tracking_index`), ``OS_s`` (the
overshoot beyond a step-like reference's final value) and ``TV_s`` (the command's total
variation) of each row of a ``BatchResult``, and :class:`CostBreakdown`, the cost of a
batch of candidates term by term. Re-exported by :mod:`ehservo.optimize.tuning.problem`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ehservo.analysis import metrics as _metrics
from ehservo.analysis.select import reference_kind
from ehservo.sim.signals import Reference

__all__ = ["CostBreakdown"]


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
    margins : dict of str to ndarray, shape (n,)
        Per constraint name: the relative margin of each candidate (>= 0:
        satisfied; the smallest over the runs for run constraints; NaN where not
        evaluated).
    violated : ndarray of bool, shape (n,)
        Feasible candidates that violate a constraint (cost between
        ``penalty / 2`` and ``penalty``).
    pruned : ndarray of bool, shape (n,)
        Candidates not run on every scenario because their partial cost already
        exceeded the evaluation's ``bound`` (``TuningProblem.evaluate``): their
        ``total`` is that partial sum, a lower bound of their cost.
    """

    total: NDArray[np.float64]
    index: dict[str, NDArray[np.float64]]
    overshoot: dict[str, NDArray[np.float64]]
    tv: dict[str, NDArray[np.float64]]
    feasible: NDArray[np.bool_]
    failed: NDArray[np.bool_]
    n_runs: int
    sim_time: float
    margins: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    violated: NDArray[np.bool_] | None = None
    pruned: NDArray[np.bool_] | None = None

    @property
    def penalised(self) -> NDArray[np.bool_]:
        """Candidates that got the penalty."""
        return ~self.feasible | self.failed


def _overshoot(reference: Reference, y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Overshoot [m] of each row of ``y`` beyond a step-like reference's final value."""
    if reference_kind(reference) != "step":
        return np.zeros(y.shape[0])
    final = reference.final_value
    initial = float(getattr(reference, "initial", 0.0))
    direction = 1.0 if final >= initial else -1.0
    with np.errstate(invalid="ignore"):
        return np.maximum(np.max((y - final) * direction, axis=-1), 0.0)


def _batch_terms(batch, reference: Reference, index: str, want_os: bool, want_tv: bool):
    """Error index, overshoot, total variation of a batch's rows, NaN where a run failed; and the failures."""
    u, y, failed = batch.u, batch.y, batch.failed
    if failed.any():  # failed rows are NaN from the failure on
        keep = ~failed[:, None]
        u, y = np.where(keep, u, 0.0), np.where(keep, y, 0.0)
    zeros = np.zeros(y.shape[0])
    # iae / itae of r - y without forming r - y (a 2.4-MB array for 30 ten-second runs): the
    # values of _metrics.iae(batch.t, batch.e), bit for bit
    i_v = _metrics.tracking_index(index, batch.t, batch.r, y)
    os_v = _overshoot(reference, y) if want_os else zeros
    tv_v = np.asarray(_metrics.total_variation(u), dtype=float) if want_tv else zeros
    bad = batch.failed | ~np.isfinite(i_v) | ~np.isfinite(os_v) | ~np.isfinite(tv_v)
    i_v[bad] = np.nan
    if want_os:
        os_v[bad] = np.nan
    if want_tv:
        tv_v[bad] = np.nan
    return i_v, os_v, tv_v, bad
