"""The pruning bookkeeping by hand (optimize/tuning/pruning.py; scripts/mutation.py left these unpinned).

The end-to-end identity of pruned and unpruned searches is tests/test_tuning_prune.py; here the
pure pieces: each candidate's bound, the index its next run may stop above, and the completion
of a stopped row, on hand-made numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from ehservo.optimize.tuning.pruning import STOP_MARGIN, complete_stopped, limits, stop_values


def test_limits_broadcast_and_drop_bounds_a_penalised_candidate_may_lie_below():
    assert np.isinf(limits(None, 3, 10.0)).all() and limits(None, 3, 10.0).shape == (3,)
    got = limits([1.0, 4.999, 5.0, 7.0, np.inf], 5, 10.0)  # penalty / 2 = 5: at or above it, no bound
    assert got[:2].tolist() == [1.0, 4.999] and np.isposinf(got[2:]).all()
    assert limits(2.5, 2, 10.0).tolist() == [2.5, 2.5]
    bound = np.array([1.0, 2.0])
    limits(bound, 2, 1.0)
    assert bound.tolist() == [1.0, 2.0]  # the caller's array is left alone
    with pytest.raises(ValueError) as exc:
        limits([1.0, math.nan], 2, 10.0)
    assert str(exc.value) == "bound: must not be NaN (inf prunes nothing)"


def test_stop_values_by_hand():
    assert STOP_MARGIN == 1e-9
    limit = np.array([10.0, np.inf, 4.0, 3.0])
    total = np.array([2.0, 0.0, np.nan, 1.0])
    so_far = np.array([1.0, 0.0, 0.0, 0.5])
    got = stop_values(limit, total, so_far, 2.0, 3)  # weight 2, three seeds
    # ((10 - 2) / 2 - 1) * 3 = 9; (3 - 1) / 2 - 0.5 = 0.5 -> 1.5; an infinite limit or a NaN cost: no stop
    assert got[0] == 9.0 * (1.0 + 1e-9) and got[3] == 1.5 * (1.0 + 1e-9)
    assert np.isposinf(got[1]) and np.isposinf(got[2])
    assert stop_values(np.full(2, np.inf), np.zeros(2), np.zeros(2), 1.0, 1) is None


@dataclass
class _Batch:
    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    stopped: np.ndarray | None

    def __len__(self) -> int:
        return self.y.shape[0]


def test_a_stopped_row_is_completed_with_zero_error_and_the_held_command():
    r = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    y = np.array([[0.5, 0.6, np.nan, np.nan, np.nan],     # stopped at sample 1
                  [0.1, 0.2, 0.3, 0.4, 0.5],               # ran to the end
                  [0.7, 0.8, 0.9, 1.0, 1.1]])              # stopped at its last sample: nothing to complete
    u = np.array([[1.0, -2.0, np.nan, np.nan, np.nan], [1.0, 2.0, 3.0, 4.0, 5.0], [5.0, 4.0, 3.0, 2.0, 1.0]])
    batch = _Batch(y.copy(), u.copy(), r, np.array([True, False, True]))
    assert complete_stopped(batch).tolist() == [True, False, True]
    assert batch.y[0].tolist() == [0.5, 0.6, 2.0, 3.0, 4.0] and batch.u[0].tolist() == [1.0, -2.0, -2.0, -2.0, -2.0]
    assert np.array_equal(batch.y[1:], y[1:]) and np.array_equal(batch.u[1:], u[1:])
    for stopped in (None, np.zeros(3, dtype=bool)):
        plain = _Batch(y.copy(), u.copy(), r, stopped)
        assert complete_stopped(plain).tolist() == [False, False, False]
        assert np.array_equal(plain.y, y, equal_nan=True)
