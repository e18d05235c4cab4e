"""The GWO's refusals, word for word, and its handling of non-finite values (mutation testing, issue 23's pruning).

``scripts/mutation.py optimize/gwo.py`` left the messages' exact text, a non-tuple ``args`` and
the replacement of non-finite values by ``inf`` unpinned.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import Bounds

from ehservo.optimize.gwo import minimize


def _msg(**kw) -> str:
    args = {"fun": lambda x: float(np.sum(x**2)), "bounds": [(-1.0, 1.0)], "n_iter": 1, **kw}
    with pytest.raises(ValueError) as exc:
        minimize(args.pop("fun"), args.pop("bounds"), **args)
    return str(exc.value)


@pytest.mark.parametrize("kw, text", [
    (dict(bounds=Bounds(np.zeros((2, 2)), np.ones((2, 2)))), "bounds: lb and ub must be one-dimensional"),
    (dict(bounds=[(0.0, 1.0, 2.0)]), "bounds: must be a sequence of (low, high) pairs, i.e. shape (dim, 2); "
                                     "got shape (1, 3)"),
    (dict(bounds=[(0.0, np.inf)]), "bounds: all low and high values must be finite"),
    (dict(bounds=[(0.0, 1.0), (2.0, 2.0)]), "bounds: low < high is required for every dimension; dimension 1 has "
                                            "low=2.0, high=2.0"),
    (dict(n_agents=0), "n_agents: must be a positive integer (>= 1), got 0"),
    (dict(fun=3.0), "fun: must be callable"),
    (dict(leader_update="mean"), "leader_update: must be one of ('best_so_far', 'reference_code'), got 'mean'"),
    (dict(init=[["a"]]), "init: must be a numeric array of shape (n_agents, dim)"),
    (dict(fun=lambda x: np.zeros(2)), "fun: with vectorized=False it must return a scalar; got shape (2,)"),
])
def test_refusals_word_for_word(kw, text):
    assert _msg(**kw) == text


def test_a_bad_rng_names_the_rule_and_numpy_reason():
    assert _msg(rng=-1).startswith("rng: must be None, a non-negative int or a numpy.random.Generator (")


def test_a_single_extra_argument_is_passed_as_one_argument():
    seen = []
    minimize(lambda x, c: seen.append(c) or float(np.sum((x - c) ** 2)), [(-1.0, 1.0)], n_agents=2, n_iter=1,
             rng=0, args=0.5)
    assert seen == [0.5, 0.5]


def test_non_finite_values_are_inf_and_leave_the_leader_slots_empty():
    calls = []

    def fun(X):
        calls.append(len(calls))
        return np.full(X.shape[0], np.nan) if len(calls) == 1 else np.sum(X**2, axis=1)

    res = minimize(fun, [(-1.0, 1.0)] * 2, n_agents=4, n_iter=1, rng=0, vectorized=True)
    assert res.n_nonfinite == 4 and res.fun == np.inf and np.isnan(res.x).all()
    assert np.isinf(res.leaders.fun).all() and np.isnan(res.leaders.x).all()
