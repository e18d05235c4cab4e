"""Levant's robust exact differentiator of second order: a model-free state source."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ehservo.core.checks import check_positive
from ehservo.core.layout import Layout
from ehservo.model.parameters import SystemParameters
from ehservo.sim.estimators.base import Estimator

__all__ = ["Levant", "levant_update"]


@dataclass(frozen=True)
class Levant(Estimator):
    """Levant's robust exact differentiator of second order (recursive form).

    Continuous form (Levant 2003, Int. J. Control 76, 924-941), with ``f`` the
    measured output and ``L`` a bound of ``|f'''|``::

        v0  = z1 - lambda2 L^(1/3) |z0 - f|^(2/3) sgn(z0 - f)
        v1  = z2 - lambda1 L^(1/2) |z1 - v0|^(1/2) sgn(z1 - v0)
        z0' = v0,  z1' = v1,  z2' = -lambda0 L sgn(z2 - v1)

    Discretised per sample with the Taylor term of the homogeneous discrete
    differentiator (Livne and Levant 2014, Automatica 50, 2419-2423)::

        z0 += ts v0 + ts^2/2 z2,   z1 += ts v1,   z2 += -ts lambda0 L sgn(z2 - v1)

    At sample k the controller gets ``z(t_k)`` (built from the samples up to
    k-1), then ``z`` is advanced with the new sample, as in the discrete
    scheme. No model and no input are used: in continuous time and without
    noise the estimate is exact for any signal with ``|f'''| <= L``; with
    noise of amplitude eta the errors of ``z_i`` scale as
    ``L^(i/3) eta^((3-i)/3)``, and with sampling as ``L ts^(3-i)``.
    ``es = [z0, z1, z2, started]``.

    Parameters
    ----------
    lipschitz : float
        ``L`` [V/s^3], the bound of the third derivative of the feedback
        voltage. Default 1e4 V/s^3 (200 m/s^3 at 50 V/m): below the jerk of a
        fast step on the bench (about 2e6 V/s^3), so the differentiator is not
        exact during such transients, but with 12-bit measurements it gave
        the smallest errors on the bench (docs/bench.md).
    lambda0, lambda1, lambda2 : float
        Gains; defaults 1.1, 1.5, 3 (Levant's recursive-form sequence
        1.1, 1.5, 3, 5, 8, ...; his 2003 paper also uses lambda2 = 2).

    Examples
    --------
    >>> Levant(lipschitz=0.0)
    Traceback (most recent call last):
    ...
    ValueError: lipschitz: must be > 0 (got 0.0)
    """

    lipschitz: float = 1.0e4
    lambda0: float = 1.1
    lambda1: float = 1.5
    lambda2: float = 3.0

    name: ClassVar[str] = "levant"
    layout: ClassVar[Layout] = Layout("k2", "k1", "k0")
    n_state: ClassVar[int] = 4
    update_kernel: ClassVar[str] = "levant_update"

    def __post_init__(self) -> None:
        for name in ("lipschitz", "lambda0", "lambda1", "lambda2"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """The differentiator gains ``k2 = lambda2 L^(1/3)``, ``k1 = lambda1 L^(1/2)``, ``k0 = lambda0 L``."""
        lip = self.lipschitz
        return {"k2": self.lambda2 * lip ** (1.0 / 3.0), "k1": self.lambda1 * lip**0.5, "k0": self.lambda0 * lip}


_K2, _K1, _K0 = Levant.layout.constants()


@njit(cache=True)
def levant_update(ep, es, y, ts, xh):
    """Output ``z(t_k)`` to ``xh``, then advance ``z`` to ``t_k + ts`` with the sample ``y``."""
    if es[3] == 0.0:  # first sample: start at rest at the measured output
        es[0] = y
        es[1] = 0.0
        es[2] = 0.0
        es[3] = 1.0
    z0 = es[0]
    z1 = es[1]
    z2 = es[2]
    xh[0] = z0
    xh[1] = z1
    xh[2] = z2
    e0 = z0 - y
    v0 = z1 - ep[_K2] * abs(e0) ** (2.0 / 3.0) * np.sign(e0)
    e1 = z1 - v0
    v1 = z2 - ep[_K1] * math.sqrt(abs(e1)) * np.sign(e1)
    es[0] = z0 + ts * v0 + 0.5 * ts * ts * z2
    es[1] = z1 + ts * v1
    es[2] = z2 - ts * ep[_K0] * np.sign(z2 - v1)


#: estimator name -> class
