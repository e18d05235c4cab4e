"""Pruning of a tuning evaluation: the bounds an optimizer passes and the runs' early stop.

An optimizer that only needs to know which candidates lie below a bound (GWO: the delta
wolf's cost; random search: the best so far) passes it to ``TuningProblem.evaluate``
(``bound``). Every cost term is non-negative, so a candidate's cost so far is a lower
bound of its cost: its runs stop in the compiled loop once their error index shows the
bound exceeded (``simulate_batch(stop_above=...)``), and a candidate above its bound
after a scenario skips the rest (docs/tuning.md, "Pruning").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["STOP_MARGIN", "complete_stopped", "limits", "stop_values"]

#: relative margin of a run's early stop above the index it needs: the loop's running sum and
#: the cost's trapezoid of the same samples differ by rounding only (1e-12 for 1e5 samples)
STOP_MARGIN = 1e-9


def limits(bound: float | ArrayLike | None, n: int, penalty: float) -> NDArray[np.float64]:
    """Each of ``n`` candidates' bound (``inf``: none).

    A bound of ``penalty / 2`` or more prunes nothing: a violated or failed candidate
    costs between ``penalty / 2`` and ``penalty`` and may still lie below it.
    """
    limit = np.full(n, np.inf) if bound is None else np.broadcast_to(np.asarray(bound, dtype=float), (n,)).copy()
    if np.isnan(limit).any():
        raise ValueError("bound: must not be NaN (inf prunes nothing)")
    limit[~(limit < 0.5 * penalty)] = np.inf
    return limit


def stop_values(limit: NDArray[np.float64], total: NDArray[np.float64], index_so_far: NDArray[np.float64],
                weight: float, n_seeds: int) -> NDArray[np.float64] | None:
    """The error index above which each candidate's next run may stop (``None``: no bound at all).

    The candidate's cost is at least ``total + weight (index_so_far + I / n_seeds)``
    (``total`` the earlier scenarios', ``index_so_far`` the scenario's mean over the
    seeds run so far, ``I`` this run's index), so the run stops once ``I`` exceeds
    ``((limit - total) / weight - index_so_far) n_seeds``, with ``STOP_MARGIN`` on top;
    a candidate whose cost is not finite runs on (``inf``).
    """
    if not np.isfinite(limit).any():
        return None
    with np.errstate(invalid="ignore"):
        stop = ((limit - total) / weight - index_so_far) * n_seeds * (1.0 + STOP_MARGIN)
    stop[np.isnan(stop)] = np.inf
    return stop


def complete_stopped(batch) -> NDArray[np.bool_]:
    """The rows of ``batch`` that stopped early, their tails completed in place: ``y = r`` and
    ``u`` held after the stop, so that every cost term of the row is that of the samples up to
    the stop (a lower bound of the whole run's)."""
    stopped = batch.stopped
    if stopped is None or not stopped.any():
        return np.zeros(len(batch), dtype=bool)
    for i in np.flatnonzero(stopped):
        tail = np.isnan(batch.y[i])
        batch.y[i, tail] = batch.r[tail]
        k = int(np.argmax(tail)) if tail.any() else batch.y.shape[1]
        batch.u[i, k:] = batch.u[i, k - 1]
    return stopped
