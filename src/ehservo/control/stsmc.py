"""Super-twisting (second-order) sliding mode controller: a chattering remedy for the SMC (``smc.py``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.control.base import Controller, check_nonnegative
from ehservo.control.space import Parameter, SearchSpace
from ehservo.control.sliding import paper_surface, _check_surface, _set, _sig, _sign
from ehservo.core.layout import Layout
from ehservo.model.parameters import SystemParameters

__all__ = ["SuperTwistingSMC", "stsmc_step"]


@dataclass(frozen=True)
class SuperTwistingSMC(Controller):
    """Super-twisting (second-order) sliding mode on the paper's surface.

    Same sliding variable as :class:`SMC`, ``s = c1 e1 + c2 e2 + e3``. The
    reaching law is the generalised super-twisting algorithm (Levant 1993,
    "Sliding order and sliding accuracy in sliding mode control", Int. J.
    Control 58(6); with the linear term of Moreno & Osorio 2012, "Strict
    Lyapunov functions for the super-twisting algorithm", IEEE TAC 57(4))::

        s' = -k1 |s|^(1/2) sgn(s) - k3 s + v,     v' = -k2 sgn(s)

    so that, with the error model of docs/equations.md §4.1::

        u = (c1 e2 + c2 e3 + a2 y' + a3 y'' + r''' + k1 |s|^(1/2) sgn(s) + k3 s - v) / b

    A matched perturbation ``d(t)`` of the ``s`` dynamics (model error,
    discretisation residue) enters as ``s' = ... + v + d``. With ``k3 = 0`` and
    ``|d'| <= L`` this is Levant's algorithm for ``s'' = phi + u'``,
    ``|phi| <= L``, whose sufficient condition for finite-time convergence to
    ``s = s' = 0`` is ``k2 > L`` and ``k1^2 >= 4 L (k2 + L) / (k2 - L)``
    (Levant 1993). Moreno & Osorio (2012) prove the same behaviour with a
    quadratic strict Lyapunov function, which also covers the linear term
    ``k3 s`` (faster convergence far from the surface) and gives convergence
    time estimates. At the defaults (``k1 = 300``, ``k2 = 1e5``) Levant's
    condition holds for ``L`` up to about 1.6e4 V/s^4. The sign acts on the
    *derivative* of ``u``, so ``u`` itself is continuous: less chattering.

    ``v`` is advanced by forward Euler and frozen while the command exceeds
    ``+/-u0`` of the design model in the direction ``v`` would push it
    (conditional integration, against wind-up in a saturated step).

    Parameters
    ----------
    c1, c2 : float
        Surface coefficients as in :class:`SMC` (defaults 900, 60).
    k1 : float
        Gain of ``|s|^(1/2) sgn(s)`` [sqrt(V)/s^2], >= 0. Default 300.
    k2 : float
        Gain of the integrated sign [V/s^4], >= 0. Default 1e5.
    k3 : float
        Linear term [1/s], >= 0 (Moreno & Osorio's generalisation). Default 300.

    Notes
    -----
    Hand-set, pre-GWO defaults (``docs/smc.md``). Controller state ``cs = [v]``.
    Packed gains: ``[c1, c2, k1, k2, k3, a2, a3, b, u0]``.
    """

    c1: float = 900.0
    c2: float = 60.0
    k1: float = 300.0
    k2: float = 1.0e5
    k3: float = 300.0

    name: ClassVar[str] = "stsmc"
    layout: ClassVar[Layout] = Layout('c1', 'c2', 'k1', 'k2', 'k3', 'a2', 'a3', 'b', 'u0')
    signal_names: ClassVar[tuple[str, ...]] = ("s", "v", "u_eq", "u_reach")
    signal_units: ClassVar[tuple[str, ...]] = ("V/s^2", "V/s^3", "V", "V")
    n_state: ClassVar[int] = 1
    search_space: ClassVar[SearchSpace] = SearchSpace((
        Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("k1", 1.0, 1e4),
        Parameter("k2", 10.0, 1e7), Parameter("k3", 1.0, 3e3)))
    kernel: ClassVar[str] = "stsmc_step"

    def __post_init__(self) -> None:
        c1, c2 = _check_surface(self.c1, self.c2)
        _set(self, "c1", c1)
        _set(self, "c2", c2)
        for gain in ("k1", "k2", "k3"):
            _set(self, gain, check_nonnegative(gain, getattr(self, gain)))
        if self.k1 == 0.0 and self.k3 == 0.0:
            raise ValueError("k1, k3: at least one must be > 0 (otherwise s is not driven to 0)")

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """The gains and the design model's ``a2, a3, b``, u0 (the switching law as its code)."""
        return {"c1": self.c1, "c2": self.c2, "k1": self.k1, "k2": self.k2, "k3": self.k3, "a2": model.a2,
                "a3": model.a3, "b": model.b, "u0": model.u0}


_C1, _C2, _K1, _K2, _K3, _A2, _A3, _B, _U0 = SuperTwistingSMC.layout.constants()


@njit(cache=True, inline="always")
def stsmc_step(cp, cs, rd, xh, ts, log):
    """One super-twisting step; ``cs[0] = v``; logs ``s, v, u_eq, u_reach``."""
    c1 = cp[_C1]
    c2 = cp[_C2]
    k1 = cp[_K1]
    k2 = cp[_K2]
    k3 = cp[_K3]
    a2 = cp[_A2]
    a3 = cp[_A3]
    b = cp[_B]
    u0 = cp[_U0]
    s, u_eq = paper_surface(c1, c2, a2, a3, b, rd, xh)  # Eqs. 19, 23
    v = cs[0]
    # s' = -k1 |s|^(1/2) sgn(s) - k3 s + v   (Levant 1993; Moreno & Osorio 2012)
    u_reach = (k1 * _sig(s, 0.5) + k3 * s - v) / b
    u = u_eq + u_reach
    # v' = -k2 sgn(s); a decreasing v raises u: freeze it when u is already
    # beyond +u0 (and symmetrically), i.e. conditional integration
    dv = -k2 * _sign(s) * ts
    if not ((u > u0 and dv < 0.0) or (u < -u0 and dv > 0.0)):
        cs[0] = v + dv
    log[0] = s
    log[1] = v
    log[2] = u_eq
    log[3] = u_reach
    return u
