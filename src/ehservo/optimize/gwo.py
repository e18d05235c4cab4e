"""Grey Wolf Optimizer (GWO).

A bound-constrained, derivative-free global minimiser after

    S. Mirjalili, S. M. Mirjalili, A. Lewis, "Grey Wolf Optimizer",
    *Advances in Engineering Software* 69 (2014) 46-61,
    doi:10.1016/j.advengsoft.2013.12.007,

and the authors' reference MATLAB code ("GWO source codes version 1.0"), used in
``ehservo`` to tune the position controllers (docs/equations.md §6). The API follows
:mod:`scipy.optimize`: :func:`minimize` returns a :class:`GWOResult`, a subclass of
:class:`scipy.optimize.OptimizeResult`.

Algorithm (one iteration ``t = 0, ..., n_iter - 1``)
----------------------------------------------------
1. Evaluate every wolf ``X_i`` (a row of the population).
2. Update the leaders alpha, beta, delta (see ``leader_update`` in :func:`minimize`).
3. With ``a = 2 - 2 t / n_iter`` and, for every wolf ``i``, dimension ``j`` and
   leader ``L``, fresh ``r1, r2 ~ U[0, 1)``::

       A   = 2 a r1 - a                        (Eq. 3.3)
       C   = 2 r2                              (Eq. 3.4)
       D_L = |C X_L - X|                       (Eq. 3.5)
       X_L' = X_L - A D_L                      (Eq. 3.6)
       X(t+1) = (X_alpha' + X_beta' + X_delta') / 3, clipped to the bounds   (Eq. 3.7)

Random draws, in this order per iteration: ``r1 = rng.random((3, n_agents, dim))``
then ``r2 = rng.random((3, n_agents, dim))``; index 0, 1, 2 of the first axis belongs
to alpha, beta, delta. The initial population (when ``init`` is not given) is
``low + (high - low) * rng.random((n_agents, dim))``, drawn before anything else.
Results are therefore bit-reproducible for a given seed.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import Bounds, OptimizeResult

__all__ = ["GWOResult", "Leaders", "minimize"]

LeaderUpdate = Literal["best_so_far", "reference_code"]
_LEADER_UPDATES = ("best_so_far", "reference_code")


class Leaders(NamedTuple):
    """The three leading wolves.

    Attributes
    ----------
    x : ndarray, shape (3, dim)
        Positions of alpha, beta and delta (in that order). A slot that holds no
        finite evaluation yet is NaN for ``leader_update="best_so_far"`` and the
        origin (the reference code's initial value) for ``"reference_code"``.
    fun : ndarray, shape (3,)
        Their objective values; ``inf`` for a slot without a finite evaluation.
    """

    x: NDArray[np.float64]
    fun: NDArray[np.float64]


class GWOResult(OptimizeResult):
    """Result of :func:`minimize`.

    Attributes
    ----------
    x : ndarray, shape (dim,)
        Best position found (the alpha wolf); NaN if no finite value was found.
    fun : float
        Objective value at ``x``; ``inf`` if no finite value was found.
    nfev : int
        Number of objective evaluations, ``n_agents * nit``.
    nit : int
        Number of completed iterations.
    success : bool
        True if all ``n_iter`` iterations ran and a finite value was found.
        False after an early stop requested by ``callback`` (as in
        :func:`scipy.optimize.differential_evolution`).
    message : str
        Why the run stopped.
    history : ndarray, shape (nit,)
        Best-so-far objective value after each iteration (non-increasing).
    x_history : ndarray, shape (nit, dim)
        Best-so-far position after each iteration.
    leaders : Leaders
        Alpha, beta and delta positions and scores at the end.
    leaders_history : ndarray, shape (nit, 3, dim)
        Leader positions after the leader update of each iteration (the ones that
        steer the move); only present if ``keep_leaders=True``.
    n_nonfinite : int
        Number of evaluations that returned a non-finite value (treated as +inf).
    """


def _validate_bounds(bounds: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if isinstance(bounds, Bounds):
        lb = np.asarray(bounds.lb, dtype=float)
        ub = np.asarray(bounds.ub, dtype=float)
        if lb.ndim == 0 and ub.ndim == 0:
            raise ValueError(
                "bounds: a scipy.optimize.Bounds with scalar lb and ub does not define "
                "the dimension; give lb and ub as arrays"
            )
        try:
            lb, ub = np.broadcast_arrays(lb, ub)
        except ValueError:
            raise ValueError("bounds: lb and ub must have the same shape") from None
        if lb.ndim != 1:
            raise ValueError("bounds: lb and ub must be one-dimensional")
        lb, ub = lb.astype(float), ub.astype(float)
    else:
        try:
            arr = np.asarray(bounds, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                "bounds: must be a sequence of (low, high) pairs or a scipy.optimize.Bounds"
            ) from None
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(
                "bounds: must be a sequence of (low, high) pairs, i.e. shape (dim, 2); "
                f"got shape {arr.shape}"
            )
        lb, ub = arr[:, 0].copy(), arr[:, 1].copy()
    if lb.size == 0:
        raise ValueError("bounds: at least one dimension is required")
    if not (np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))):
        raise ValueError("bounds: all low and high values must be finite")
    if not np.all(lb < ub):
        bad = int(np.flatnonzero(~(lb < ub))[0])
        raise ValueError(
            f"bounds: low < high is required for every dimension; dimension {bad} has "
            f"low={float(lb[bad])!r}, high={float(ub[bad])!r}"
        )
    return lb, ub


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name}: must be a positive integer, got {value!r}")
    try:
        n = operator.index(value)
    except TypeError:
        raise ValueError(f"{name}: must be a positive integer, got {value!r}") from None
    if n < 1:
        raise ValueError(f"{name}: must be a positive integer (>= 1), got {n}")
    return n


def _evaluate(
    fun: Callable[..., Any],
    positions: NDArray[np.float64],
    args: tuple[Any, ...],
    vectorized: bool,
    bound: float | None = None,
) -> NDArray[np.float64]:
    """Objective values of all wolves, in agent order (non-finite kept as is).

    With ``bound`` (``prune=True``) ``fun`` is called with the keyword ``bound``.
    """
    n = positions.shape[0]
    kw = {} if bound is None else {"bound": bound}
    if vectorized:
        out = np.asarray(fun(positions.copy(), *args, **kw), dtype=float)
        if out.shape != (n,):
            raise ValueError(
                f"fun: with vectorized=True it must return shape (n_agents,) = ({n},); "
                f"got shape {out.shape}"
            )
        return out.copy()
    values = np.empty(n)
    for i in range(n):
        v = np.asarray(fun(positions[i].copy(), *args, **kw), dtype=float)
        if v.size != 1:
            raise ValueError(
                f"fun: with vectorized=False it must return a scalar; got shape {v.shape}"
            )
        values[i] = v.item()
    return values


def _update_best_so_far(
    lead_x: NDArray[np.float64],
    lead_f: NDArray[np.float64],
    positions: NDArray[np.float64],
    values: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Three best distinct evaluations so far; ties go to the earlier evaluation."""
    cand_f = np.concatenate([lead_f, values])  # old leaders are the earlier evaluations
    cand_x = np.concatenate([lead_x, positions])
    order = np.argsort(cand_f, kind="stable")[:3]
    new_f = cand_f[order]
    new_x = cand_x[order]
    new_x[np.isinf(new_f)] = np.nan  # empty slot: no finite evaluation yet
    return new_x, new_f


def _update_reference_code(
    lead_x: NDArray[np.float64],
    lead_f: NDArray[np.float64],
    positions: NDArray[np.float64],
    values: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Leader update exactly as in the published MATLAB ``GWO.m`` (no demotion)."""
    lead_x = lead_x.copy()
    af, bf, df = (float(v) for v in lead_f)
    for i, f in enumerate(values.tolist()):
        if f < af:
            af = f
            lead_x[0] = positions[i]
        if f > af and f < bf:
            bf = f
            lead_x[1] = positions[i]
        if f > af and f > bf and f < df:
            df = f
            lead_x[2] = positions[i]
    return lead_x, np.array([af, bf, df])


def _steering_leaders(
    lead_x: NDArray[np.float64], lead_f: NDArray[np.float64], centre: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Positions that steer the move; empty slots (best_so_far only) are filled.

    An empty slot takes the position of the best filled slot; with no finite
    evaluation at all, every slot is the centre of the bounds.
    """
    filled = np.isfinite(lead_f)
    if filled.all():
        return lead_x
    steer = lead_x.copy()
    fallback = lead_x[int(np.argmax(filled))] if filled.any() else centre
    steer[~filled] = fallback
    return steer


def _make_result(
    lead_x: NDArray[np.float64],
    lead_f: NDArray[np.float64],
    nit: int,
    n_agents: int,
    history: list[float],
    x_history: list[NDArray[np.float64]],
    leaders_history: list[NDArray[np.float64]] | None,
    n_nonfinite: int,
    success: bool,
    message: str,
) -> GWOResult:
    dim = lead_x.shape[1]
    found = bool(np.isfinite(lead_f[0]))
    res = GWOResult(
        x=lead_x[0].copy() if found else np.full(dim, np.nan),
        fun=float(lead_f[0]),
        nfev=n_agents * nit,
        nit=nit,
        success=success,
        message=message,
        history=np.array(history, dtype=float),
        x_history=np.array(x_history, dtype=float).reshape(nit, dim),
        leaders=Leaders(x=lead_x.copy(), fun=lead_f.copy()),
        n_nonfinite=n_nonfinite,
    )
    if leaders_history is not None:
        res.leaders_history = np.array(leaders_history, dtype=float).reshape(nit, 3, dim)
    return res


def _initial_pack(init, low: NDArray[np.float64], high: NDArray[np.float64], n_agents: int,
                  gen: np.random.Generator) -> NDArray[np.float64]:
    """Uniform random positions in the bounds, or the checked ``init``."""
    dim = low.size
    if init is None:
        return low + (high - low) * gen.random((n_agents, dim))
    try:
        positions = np.array(init, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("init: must be a numeric array of shape (n_agents, dim)") from None
    if positions.shape != (n_agents, dim):
        raise ValueError(
            f"init: must have shape (n_agents, dim) = ({n_agents}, {dim}); got {positions.shape}"
        )
    if not np.all(np.isfinite(positions)):
        raise ValueError("init: all values must be finite")
    if np.any(positions < low) or np.any(positions > high):
        raise ValueError("init: all positions must lie inside the bounds")
    return positions


def _move_pack(positions: NDArray[np.float64], steer: NDArray[np.float64], a: float,
               low: NDArray[np.float64], high: NDArray[np.float64],
               gen: np.random.Generator) -> NDArray[np.float64]:
    """One move of the pack towards the three steering leaders (Eqs. 3.3-3.7), vectorised over
    leaders, agents and dimensions; ``a`` decreases linearly from 2 towards 0 (Eq. 3.3)."""
    n_agents, dim = positions.shape
    r1 = gen.random((3, n_agents, dim))  # r1 in Eq. 3.3
    r2 = gen.random((3, n_agents, dim))  # r2 in Eq. 3.4
    A = 2.0 * a * r1 - a  # Eq. 3.3: A = 2 a r1 - a
    C = 2.0 * r2  # Eq. 3.4: C = 2 r2
    D = np.abs(C * steer - positions)  # Eq. 3.5: D_L = |C_L X_L - X|
    X_lead = steer - A * D  # Eq. 3.6: X_L' = X_L - A_L D_L
    new = (X_lead[0] + X_lead[1] + X_lead[2]) / 3.0  # Eq. 3.7: mean of the three
    return np.clip(new, low, high)  # keep the wolves inside the bounds


def minimize(
    fun: Callable[..., Any],
    bounds: Sequence[tuple[float, float]] | Bounds | ArrayLike,
    *,
    n_agents: int = 30,
    n_iter: int = 500,
    rng: None | int | np.random.Generator = None,
    vectorized: bool = False,
    args: tuple[Any, ...] = (),
    callback: Callable[[GWOResult], Any] | None = None,
    init: ArrayLike | None = None,
    leader_update: LeaderUpdate = "best_so_far",
    keep_leaders: bool = False,
    prune: bool = False,
) -> GWOResult:
    """Minimise ``fun`` inside a box with the Grey Wolf Optimizer.

    Parameters
    ----------
    fun : callable
        Objective. With ``vectorized=False`` it is called as ``fun(x, *args)`` once per
        wolf with ``x`` of shape ``(dim,)`` and returns a scalar. With
        ``vectorized=True`` it is called once per iteration as ``fun(X, *args)`` with
        the whole population ``X`` of shape ``(n_agents, dim)`` and returns shape
        ``(n_agents,)`` (e.g. a compiled batch simulator). The arrays passed are
        copies and always lie inside the bounds. Non-finite return values (NaN,
        +-inf) are treated as +inf: such a wolf never becomes a leader; they are
        counted in ``n_nonfinite``.
    bounds : sequence of (low, high) pairs or scipy.optimize.Bounds
        The search box; every ``low`` and ``high`` finite and ``low < high``.
    n_agents : int, default 30
        Number of wolves (population size), >= 1.
    n_iter : int, default 500
        Number of iterations, >= 1. ``nfev = n_agents * n_iter``.
    rng : None, int or numpy.random.Generator, optional
        Random source, passed to :func:`numpy.random.default_rng`. Give an int or a
        Generator for reproducible results.
    vectorized : bool, default False
        See ``fun``. For the same seed both modes give bit-identical results
        provided ``fun`` itself does.
    args : tuple, optional
        Extra positional arguments for ``fun``.
    callback : callable, optional
        ``callback(intermediate_result)`` is called after every iteration with a
        :class:`GWOResult` of the state so far. Returning True (or raising
        :class:`StopIteration`) stops the run; the result then has
        ``success=False``, as in :func:`scipy.optimize.differential_evolution`.
    init : array_like, shape (n_agents, dim), optional
        Initial population (finite, inside the bounds). Default: uniform in the
        bounds.
    leader_update : {"best_so_far", "reference_code"}, default "best_so_far"
        How alpha, beta and delta are kept.

        ``"best_so_far"``
            The three best wolves found so far (paper, docs/equations.md §6): the leaders
            are the three best distinct evaluations of the whole run, ties going to
            the earlier evaluation. When a new alpha is found the old alpha becomes
            beta and the old beta becomes delta (likewise for a new beta).
        ``"reference_code"``
            As the published MATLAB ``GWO.m``: the wolves of an iteration are
            scanned in order and a value strictly below alpha replaces alpha, one
            strictly between alpha and beta replaces beta, one strictly between beta
            and delta replaces delta; the replaced leader is *not* demoted, so beta
            and delta need not be the second and third best so far. Leaders start
            at the origin with score +inf, as in that code. Offered for comparison.

        Before the first finite evaluation a ``"best_so_far"`` slot is empty; for the
        move an empty slot is replaced by the best filled leader, or by the centre
        of the bounds if no finite value has been seen at all.
    keep_leaders : bool, default False
        Also return ``leaders_history``, shape ``(nit, 3, dim)``.
    prune : bool, default False
        Call ``fun`` with the keyword ``bound``: the delta wolf's value before the
        evaluation (``inf`` while fewer than three leaders have finite values).
        For a wolf whose value exceeds ``bound``, ``fun`` may return any value
        above ``bound`` instead (e.g. a partial sum that already exceeds it, the
        rest of its evaluation skipped). Under either leader update a value
        ``>= bound`` changes no leader, and only the leaders steer the pack, so
        the run (positions, leaders, ``history``, the result) is bit for bit the
        one without pruning; only ``fun``'s work is less. An objective that
        ignores ``bound`` must still accept the keyword.

    Returns
    -------
    GWOResult
        See :class:`GWOResult`.

    Notes
    -----
    Per iteration ``t = 0, ..., n_iter - 1`` all wolves are evaluated, the leaders
    are updated and then every wolf moves with ``a = 2 - 2 t / n_iter`` (linear from
    2 towards 0) by Eqs. (3.3)-(3.7) of the paper; the new positions are clipped to
    the bounds. The positions produced by the last move are not evaluated (as in
    the reference code). Random numbers are drawn in a fixed order: the initial
    population ``rng.random((n_agents, dim))`` (only if ``init`` is None), then per
    iteration ``r1 = rng.random((3, n_agents, dim))`` and
    ``r2 = rng.random((3, n_agents, dim))``, leader index first (alpha, beta,
    delta).

    Examples
    --------
    >>> import numpy as np
    >>> from ehservo.optimize.gwo import minimize
    >>> def sphere(X):
    ...     return np.sum(X**2, axis=-1)
    >>> res = minimize(sphere, [(-5.0, 5.0)] * 3, n_agents=10, n_iter=100,
    ...                rng=1, vectorized=True)
    >>> bool(res.fun < 1e-10), res.nfev, res.nit, res.history.shape
    (True, 1000, 100, (100,))
    >>> res2 = minimize(lambda x: float(np.sum(x**2)), [(-5.0, 5.0)] * 3,
    ...                 n_agents=10, n_iter=100, rng=1)
    >>> bool(np.array_equal(res.x, res2.x))
    True
    """
    if not callable(fun):
        raise ValueError("fun: must be callable")
    low, high = _validate_bounds(bounds)
    dim = low.size
    n_agents = _positive_int(n_agents, "n_agents")
    n_iter = _positive_int(n_iter, "n_iter")
    if leader_update not in _LEADER_UPDATES:
        raise ValueError(
            f"leader_update: must be one of {_LEADER_UPDATES}, got {leader_update!r}"
        )
    if callback is not None and not callable(callback):
        raise ValueError("callback: must be callable or None")
    if not isinstance(prune, bool):
        raise ValueError(f"prune: must be True or False (got {prune!r})")
    if not isinstance(args, tuple):
        args = (args,)
    try:
        gen = np.random.default_rng(rng)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"rng: must be None, a non-negative int or a numpy.random.Generator ({exc})"
        ) from None

    positions = _initial_pack(init, low, high, n_agents, gen)

    centre = 0.5 * (low + high)
    lead_f = np.full(3, np.inf)
    if leader_update == "best_so_far":
        lead_x = np.full((3, dim), np.nan)
        update = _update_best_so_far
    else:
        lead_x = np.zeros((3, dim))  # GWO.m: Alpha_pos = zeros(1, dim), score inf
        update = _update_reference_code

    history: list[float] = []
    x_history: list[NDArray[np.float64]] = []
    leaders_history: list[NDArray[np.float64]] | None = [] if keep_leaders else None
    n_nonfinite = 0
    nit = 0
    stopped = False

    for t in range(n_iter):
        values = _evaluate(fun, positions, args, vectorized, float(lead_f[2]) if prune else None)
        bad = ~np.isfinite(values)
        n_nonfinite += int(np.count_nonzero(bad))
        values[bad] = np.inf

        lead_x, lead_f = update(lead_x, lead_f, positions, values)
        nit = t + 1
        history.append(float(lead_f[0]))
        x_history.append(lead_x[0].copy() if np.isfinite(lead_f[0]) else np.full(dim, np.nan))
        if leaders_history is not None:
            leaders_history.append(lead_x.copy())

        if leader_update == "best_so_far":
            steer = _steering_leaders(lead_x, lead_f, centre)[:, None, :]  # (3, 1, dim)
        else:  # GWO.m moves towards the stored leaders, origin for unset ones
            steer = lead_x[:, None, :]
        positions = _move_pack(positions, steer, 2.0 - 2.0 * t / n_iter, low, high, gen)

        if callback is not None:
            found = bool(np.isfinite(lead_f[0]))
            intermediate = _make_result(
                lead_x, lead_f, nit, n_agents, history, x_history, leaders_history,
                n_nonfinite, success=found, message="iteration finished",
            )
            try:
                stop = callback(intermediate)
            except StopIteration:
                stop = True
            if stop:
                stopped = True
                break

    found = bool(np.isfinite(lead_f[0]))
    if stopped:
        message, success = "callback function requested stop early", False
    elif not found:
        message, success = "no finite objective value was found", False
    else:
        message, success = f"maximum number of iterations ({n_iter}) reached", True
    return _make_result(
        lead_x, lead_f, nit, n_agents, history, x_history, leaders_history,
        n_nonfinite, success=success, message=message,
    )
