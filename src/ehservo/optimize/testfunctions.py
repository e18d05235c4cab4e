"""Unimodal benchmark functions F1-F7 of the Grey Wolf Optimizer paper.

Mirjalili, Mirjalili & Lewis, "Grey Wolf Optimizer", Adv. Eng. Softw. 69 (2014)
46-61, Table 1 (unimodal functions) and Table 2 (GWO results, 30 dimensions,
30 wolves, 500 iterations, 30 runs).

Every function accepts ``x`` of shape ``(dim,)`` (returns a scalar) or ``(n, dim)``
(returns shape ``(n,)``, one value per row), so it can be passed to
:func:`ehservo.optimize.gwo.minimize` with ``vectorized=True`` or ``False``.

========  =================================================  ==============
name      definition                                         range
========  =================================================  ==============
F1        ``sum x_i^2`` (sphere)                             [-100, 100]
F2        ``sum |x_i| + prod |x_i|`` (Schwefel 2.22)         [-10, 10]
F3        ``sum_i (sum_{j<=i} x_j)^2`` (Schwefel 1.2)        [-100, 100]
F4        ``max_i |x_i|`` (Schwefel 2.21)                    [-100, 100]
F5        ``sum 100 (x_{i+1} - x_i^2)^2 + (x_i - 1)^2``      [-30, 30]
F6        ``sum floor(x_i + 0.5)^2`` (step)                  [-100, 100]
F7        ``sum i x_i^4 + U[0, 1)`` (quartic with noise)     [-1.28, 1.28]
========  =================================================  ==============

All have minimum 0 (F7: 0 plus noise) at the origin (F5: at ``x = 1``; F6: on the
whole cube ``[-0.5, 0.5)^dim``).

Note on F6: the authors' MATLAB code (``Get_Functions_details.m``) does not
implement the step function of Table 1 but ``sum |x_i + 0.5|^2`` (no floor), a
shifted sphere with minimum 0 at ``x = -0.5``. :func:`step_reference_code` is that
variant; the paper's reported F6 result (0.8166) is consistent with it and not
with the floor version, whose minimum GWO reaches exactly. ``UNIMODAL["F6"]`` is
the Table 1 (floor) definition.

Examples
--------
>>> import numpy as np
>>> from ehservo.optimize.testfunctions import UNIMODAL, sphere
>>> f, bounds = UNIMODAL["F1"]
>>> float(f(np.array([1.0, 2.0])))
5.0
>>> bounds(2)
array([[-100.,  100.],
       [-100.,  100.]])
>>> sphere(np.array([[1.0, 2.0], [0.0, 0.0]]))
array([5., 0.])
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PAPER_GWO",
    "UNIMODAL",
    "Benchmark",
    "PaperResult",
    "quartic_noise",
    "rosenbrock",
    "schwefel_1_2",
    "schwefel_2_21",
    "schwefel_2_22",
    "sphere",
    "step",
    "step_reference_code",
]


def _as_points(x: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[-1] < 1:
        raise ValueError(
            f"x: must have shape (dim,) or (n, dim) with dim >= 1; got shape {arr.shape}"
        )
    return arr


def _out(values: NDArray[np.float64]) -> np.float64 | NDArray[np.float64]:
    return values[()] if values.ndim == 0 else values


def sphere(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F1, sphere: ``sum x_i^2``; range [-100, 100].

    Examples
    --------
    >>> float(sphere([3.0, 4.0]))
    25.0
    """
    x = _as_points(x)
    return _out(np.sum(x * x, axis=-1))


def schwefel_2_22(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F2, Schwefel 2.22: ``sum |x_i| + prod |x_i|``; range [-10, 10].

    Examples
    --------
    >>> float(schwefel_2_22([-2.0, 3.0]))
    11.0
    """
    x = _as_points(x)
    ax = np.abs(x)
    with np.errstate(over="ignore"):  # prod may overflow to inf for large dim
        return _out(np.sum(ax, axis=-1) + np.prod(ax, axis=-1))


def schwefel_1_2(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F3, Schwefel 1.2: ``sum_i (sum_{j<=i} x_j)^2``; range [-100, 100].

    Examples
    --------
    >>> float(schwefel_1_2([1.0, 2.0, -3.0]))
    10.0
    """
    x = _as_points(x)
    c = np.cumsum(x, axis=-1)
    return _out(np.sum(c * c, axis=-1))


def schwefel_2_21(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F4, Schwefel 2.21: ``max_i |x_i|``; range [-100, 100].

    Examples
    --------
    >>> float(schwefel_2_21([1.0, -7.0, 3.0]))
    7.0
    """
    x = _as_points(x)
    return _out(np.max(np.abs(x), axis=-1))


def rosenbrock(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F5, Rosenbrock: ``sum_{i<dim} 100 (x_{i+1} - x_i^2)^2 + (x_i - 1)^2``; [-30, 30].

    Examples
    --------
    >>> float(rosenbrock([1.0, 1.0, 1.0])), float(rosenbrock([0.0, 0.0]))
    (0.0, 1.0)
    """
    x = _as_points(x)
    head, tail = x[..., :-1], x[..., 1:]
    return _out(np.sum(100.0 * (tail - head * head) ** 2 + (head - 1.0) ** 2, axis=-1))


def step(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F6, step (Table 1 of the paper): ``sum floor(x_i + 0.5)^2``; [-100, 100].

    Examples
    --------
    >>> float(step([0.49, -0.5, 1.6]))
    4.0
    """
    x = _as_points(x)
    s = np.floor(x + 0.5)
    return _out(np.sum(s * s, axis=-1))


def step_reference_code(x: ArrayLike) -> np.float64 | NDArray[np.float64]:
    """F6 as implemented in the authors' MATLAB code: ``sum |x_i + 0.5|^2``.

    Not part of :data:`UNIMODAL`; see the module docstring.

    Examples
    --------
    >>> float(step_reference_code([-0.5, 0.5]))
    1.0
    """
    x = _as_points(x)
    s = np.abs(x + 0.5)
    return _out(np.sum(s * s, axis=-1))


def quartic_noise(x: ArrayLike, rng: np.random.Generator) -> np.float64 | NDArray[np.float64]:
    """F7, quartic with noise: ``sum_i i x_i^4 + U[0, 1)``; range [-1.28, 1.28].

    Parameters
    ----------
    x : array_like, shape (dim,) or (n, dim)
    rng : numpy.random.Generator
        Source of the noise: one ``rng.random()`` per point, i.e.
        ``rng.random(n)`` for an ``(n, dim)`` input (the same stream as ``n`` calls
        with single points).

    Examples
    --------
    >>> import numpy as np
    >>> v = quartic_noise([0.0, 0.0], np.random.default_rng(0))
    >>> bool(0.0 <= v < 1.0)
    True
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng: must be a numpy.random.Generator (explicit noise source); got {type(rng).__name__}"
        )
    x = _as_points(x)
    i = np.arange(1, x.shape[-1] + 1, dtype=float)
    x2 = x * x
    noise = rng.random() if x.ndim == 1 else rng.random(x.shape[0])
    return _out(np.sum(i * (x2 * x2), axis=-1) + noise)


def _box(low: float, high: float) -> Callable[[int], NDArray[np.float64]]:
    def bounds(dim: int) -> NDArray[np.float64]:
        if isinstance(dim, bool) or int(dim) != dim or dim < 1:
            raise ValueError(f"dim: must be a positive integer, got {dim!r}")
        return np.tile(np.array([low, high], dtype=float), (int(dim), 1))

    bounds.__doc__ = f"Bounds [{low}, {high}] in every dimension, shape (dim, 2)."
    return bounds


class Benchmark(NamedTuple):
    """A registry entry: unpacks as ``(function, bounds)``.

    ``bounds(dim)`` returns the search box as an array of shape ``(dim, 2)``.
    """

    function: Callable[..., np.float64 | NDArray[np.float64]]
    bounds: Callable[[int], NDArray[np.float64]]


class PaperResult(NamedTuple):
    """Mean and standard deviation of GWO's best value as printed in Table 2."""

    mean: float
    std: float


UNIMODAL: dict[str, Benchmark] = {
    "F1": Benchmark(sphere, _box(-100.0, 100.0)),
    "F2": Benchmark(schwefel_2_22, _box(-10.0, 10.0)),
    "F3": Benchmark(schwefel_1_2, _box(-100.0, 100.0)),
    "F4": Benchmark(schwefel_2_21, _box(-100.0, 100.0)),
    "F5": Benchmark(rosenbrock, _box(-30.0, 30.0)),
    "F6": Benchmark(step, _box(-100.0, 100.0)),
    "F7": Benchmark(quartic_noise, _box(-1.28, 1.28)),
}
"""F1-F7 of Table 1 of the GWO paper. F7 takes the noise Generator as 2nd argument."""

PAPER_GWO: dict[str, PaperResult] = {
    "F1": PaperResult(6.59e-28, 6.34e-5),
    "F2": PaperResult(7.18e-17, 0.029014),
    "F3": PaperResult(3.29e-6, 79.14958),
    "F4": PaperResult(5.61e-7, 1.315088),
    "F5": PaperResult(26.81258, 69.90499),
    "F6": PaperResult(0.816579, 0.000126),
    "F7": PaperResult(0.002213, 0.100286),
}
"""GWO results of Table 2 of the paper (mean and std over 30 runs), as published.

The std column is inconsistent with the means and is stored as printed. For 30
non-negative values with mean ``m`` the std cannot exceed ``m * sqrt(30)``
(all mass in one run), yet F1 has mean 6.59e-28 and std 6.34e-5; F2, F3, F4 and F7
are impossible in the same way. The column was probably shifted or taken from
another experiment; do not use it as a tolerance.
"""
