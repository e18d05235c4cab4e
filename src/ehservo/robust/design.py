"""The sample of a robustness study: a seeded quasi-random design over the uncertainty.

``sample_design`` draws ``n`` points of the unit cube with
``scipy.stats.qmc`` (scrambled Sobol' by default, or a Latin hypercube), maps
them through each parameter's inverse CDF (``UncertaintySpace.ppf``) and gives
every sample a sensor-noise seed. With ``noise_seeds = K > 1`` the design has
one more dimension that picks one of K seeds (derived from the study seed by
``numpy.random.SeedSequence``), so the noise is a factor like the others;
with K = 1 every sample sees the same noise (common random numbers). The
design depends on ``(space, n, seed, method, K)`` only, never on how the
sample is later split into chunks or spread over workers.

Examples
--------
>>> from ehservo.model.parameters import SystemParameters
>>> from ehservo.robust.uncertainty import parse_vary
>>> d = sample_design(parse_vary("mt=20..60kg", SystemParameters()), 8, seed=1)
>>> d.values.shape, bool(((d.values >= 20) & (d.values <= 60)).all())
((8, 1), True)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from ehservo.robust.uncertainty import UncertaintySpace

__all__ = ["Design", "sample_design", "DESIGNS"]

#: selectable designs
DESIGNS: tuple[str, ...] = ("sobol", "lhs")


@dataclass(frozen=True)
class Design:
    """The samples of a study.

    Attributes
    ----------
    space : UncertaintySpace
        What varies.
    unit : ndarray, shape (n, dim)
        The quasi-random points in [0, 1) of the parameters.
    values : ndarray, shape (n, dim)
        The parameter values (SI), column j for ``space.names[j]``.
    noise_seeds : ndarray of int64, shape (n,)
        Sensor-noise seed of each sample.
    method : {"sobol", "lhs"}
    seed : int
    """

    space: UncertaintySpace
    unit: np.ndarray
    values: np.ndarray
    noise_seeds: np.ndarray
    method: str
    seed: int

    def __len__(self) -> int:
        return self.values.shape[0]


def _points(d: int, n: int, method: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if method == "sobol":
        engine = qmc.Sobol(d, scramble=True, rng=rng)
        with warnings.catch_warnings():  # n need not be a power of 2 (balance warning)
            warnings.simplefilter("ignore", UserWarning)
            return engine.random(n)
    return qmc.LatinHypercube(d, rng=rng).random(n)


def sample_design(space: UncertaintySpace, n: int, *, seed: int, method: str = "sobol",
                  noise_seeds: int = 1) -> Design:
    """Draw ``n`` samples of ``space`` (module docstring).

    Parameters
    ----------
    space : UncertaintySpace
    n : int
        Number of samples, >= 1.
    seed : int
        Seed of the design and of the noise seeds, >= 0.
    method : {"sobol", "lhs"}
        Scrambled Sobol' sequence or Latin hypercube (``scipy.stats.qmc``).
    noise_seeds : int
        Number K of distinct sensor-noise seeds, >= 1.
    """
    for name, value, low in (("n", n, 1), ("seed", seed, 0), ("noise_seeds", noise_seeds, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name}: must be an integer >= {low} (got {value!r})")
    if method not in DESIGNS:
        raise ValueError(f"method: must be one of {', '.join(DESIGNS)} (got {method!r})")
    extra = 1 if noise_seeds > 1 else 0
    if space.dim + extra == 0:
        raise ValueError("uncertainty: nothing varies; give parameters to vary or noise_seeds > 1")
    points = _points(space.dim + extra, int(n), method, int(seed))
    unit = points[:, :space.dim]
    seeds = np.random.SeedSequence([int(seed), 0x5EED]).generate_state(noise_seeds).astype(np.int64)
    pick = (np.minimum((points[:, -1] * noise_seeds).astype(np.int64), noise_seeds - 1) if extra
            else np.zeros(int(n), dtype=np.int64))
    return Design(space=space, unit=unit, values=space.ppf(unit), noise_seeds=seeds[pick],
                  method=method, seed=int(seed))
