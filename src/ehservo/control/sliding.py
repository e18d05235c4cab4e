"""Pieces shared by the sliding-mode controllers: checks and the switching functions."""

from __future__ import annotations

import math


from ehservo.core.checks import check_finite
from numba import njit

__all__ = ["SWITCHING", "switch_function", "paper_surface"]

#: switching function name -> integer code in the packed gains
SWITCHING: dict[str, int] = {"sign": 0, "sat": 1, "tanh": 2}


# --------------------------------------------------------------------------- validation
def _check_surface(c1: float, c2: float) -> tuple[float, float]:
    """Finite ``c1, c2`` with ``p^2 + c2 p + c1`` Hurwitz (paper Eq. 14 for n = 3)."""
    c1 = check_finite("c1", c1)
    c2 = check_finite("c2", c2)
    # Routh-Hurwitz for a monic quadratic: both roots in the open left half-plane
    # if and only if both coefficients are positive.
    if not (c1 > 0.0 and c2 > 0.0):
        raise ValueError(
            f"c1, c2: p^2 + c2 p + c1 must be Hurwitz, i.e. c1 > 0 and c2 > 0 "
            f"(got c1={c1!r}, c2={c2!r})"
        )
    return c1, c2


def _check_switching(switching: str) -> str:
    if not isinstance(switching, str) or switching not in SWITCHING:
        raise ValueError(
            f"switching: must be one of {', '.join(SWITCHING)} (got {switching!r})"
        )
    return switching


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)


# --------------------------------------------------------------------------- compiled parts
@njit(cache=True)
def switch_function(s, code, phi):
    """``sign(s)`` (code 0), ``sat(s / phi)`` (1) or ``tanh(s / phi)`` (2)."""
    if code == 1:
        x = s / phi
        if x > 1.0:
            return 1.0
        if x < -1.0:
            return -1.0
        return x
    if code == 2:
        return math.tanh(s / phi)
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def _sig(x, power):
    """Sign-preserving power ``|x|^power sgn(x)``."""
    return _sign(x) * abs(x) ** power


@njit(cache=True, inline="always")
def paper_surface(c1, c2, a2, a3, b, rd, xh):
    """The paper's sliding variable and equivalent control, shared by smc, stsmc and ismc.

    Returns ``(s, u_eq)``: ``s = c1 e1 + c2 e2 + e3`` (Eq. 19) and the control that keeps
    ``s' = 0`` on the error model, ``u_eq = (c1 e2 + c2 e3 + a2 y' + a3 y'' + r''') / b``
    (Eq. 23), with ``e = rd - xh`` on the volt scale (docs/equations.md §4).
    """
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    e3 = rd[2] - xh[2]
    s = c1 * e1 + c2 * e2 + e3
    u_eq = (c1 * e2 + c2 * e3 + a2 * xh[1] + a3 * xh[2] + rd[3]) / b
    return s, u_eq
