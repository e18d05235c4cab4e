"""Integral sliding mode controller (Utkin & Shi 1996): no reaching phase (``smc.py`` for the conventions)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.control.base import Controller, check_nonnegative, check_positive
from ehservo.control.space import Parameter, SearchSpace
from ehservo.control.sliding import paper_surface, SWITCHING, _check_surface, _check_switching, _set, switch_function
from ehservo.core.layout import Layout
from ehservo.model.parameters import SystemParameters

__all__ = ["IntegralSMC", "ismc_step"]


@dataclass(frozen=True)
class IntegralSMC(Controller):
    """Integral sliding mode (Utkin & Shi 1996) around the exponential-law SMC.

    Utkin & Shi, "Integral sliding mode in systems operating under uncertainty
    conditions", Proc. 35th IEEE CDC, 1996: the control is a nominal law plus a
    discontinuous part, ``u = u_n + u_d``, and the sliding variable is the
    deviation from the nominal closed loop, ``s = s0(x) + w`` with
    ``w' = -(ds0/dt along the nominal dynamics)`` and ``w(0) = -s0(x(0))``, so
    ``s(0) = 0`` and there is no reaching phase: from the first sample the
    loop behaves as the nominal design, and matched disturbances smaller than
    ``eps`` are rejected. Here::

        s0  = c1 e1 + c2 e2 + e3                             (paper Eq. 19)
        u_n = (c1 e2 + c2 e3 + a2 y' + a3 y'' + r''' + k s0) / b   (so s0' = -k s0)
        w'  = k s0,   w(t_start) = -s0(t_start),   s = s0 + w
        u   = u_n + eps sw(s) / b                               (s' = -eps sw(s))

    A jump of the reference (an ideal step) makes ``s0``, and so ``s``, jump
    (the jump is exogenous, not a deviation the integral can anticipate); ``s``
    then returns to 0 at the rate ``eps`` (in at most ``|jump| / eps``) while
    ``s0`` decays as the nominal exponential law. On ``s = 0`` the error
    follows the nominal dynamics, ``s0 = s0(t) e^(-k t)`` and then the sliding
    dynamics of :class:`SMC`.

    ``w`` is frozen while the command exceeds ``+/-u0`` of the design model in
    the direction ``w`` would push it (conditional integration).

    Parameters
    ----------
    c1, c2 : float
        Surface coefficients as in :class:`SMC` (defaults 900, 60).
    k : float
        Nominal exponential rate [1/s], >= 0. Default 300.
    eps : float
        Discontinuous gain [V/s^3], >= 0. Default 5e4.
    switching : {"sign", "sat", "tanh"}
        Switching function of the discontinuous part. Default ``"tanh"``.
    phi : float
        Boundary-layer width [V/s^2], > 0. Default 100.

    Notes
    -----
    Hand-set, pre-GWO defaults (``docs/smc.md``). Controller state
    ``cs = [w, started]``. Packed gains: ``[c1, c2, k, eps, a2, a3, b,
    switching code, phi, u0]``.
    """

    c1: float = 900.0
    c2: float = 60.0
    k: float = 300.0
    eps: float = 5.0e4
    switching: str = "tanh"
    phi: float = 100.0

    name: ClassVar[str] = "ismc"
    layout: ClassVar[Layout] = Layout('c1', 'c2', 'k', 'eps', 'a2', 'a3', 'b', 'switching', 'phi', 'u0')
    signal_names: ClassVar[tuple[str, ...]] = ("s", "s0", "u_eq", "u_reach")
    signal_units: ClassVar[tuple[str, ...]] = ("V/s^2", "V/s^2", "V", "V")
    n_state: ClassVar[int] = 2
    search_space: ClassVar[SearchSpace] = SearchSpace((
        Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("k", 1.0, 3e3),
        Parameter("eps", 1.0, 1e6), Parameter("phi", 0.1, 1e4)))
    kernel: ClassVar[str] = "ismc_step"

    def __post_init__(self) -> None:
        c1, c2 = _check_surface(self.c1, self.c2)
        _set(self, "c1", c1)
        _set(self, "c2", c2)
        _set(self, "k", check_nonnegative("k", self.k))
        _set(self, "eps", check_nonnegative("eps", self.eps))
        _set(self, "switching", _check_switching(self.switching))
        _set(self, "phi", check_positive("phi", self.phi))

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """The gains and the design model's ``a2, a3, b``, u0 (the switching law as its code)."""
        return {"c1": self.c1, "c2": self.c2, "k": self.k, "eps": self.eps, "a2": model.a2, "a3": model.a3,
                "b": model.b, "switching": float(SWITCHING[self.switching]), "phi": self.phi, "u0": model.u0}


_C1, _C2, _K, _EPS, _A2, _A3, _B, _SWITCHING, _PHI, _U0 = IntegralSMC.layout.constants()


@njit(cache=True, inline="always")
def ismc_step(cp, cs, rd, xh, ts, log):
    """One integral-SMC step; ``cs = [w, started]``; logs ``s, s0, u_eq, u_reach``."""
    c1 = cp[_C1]
    c2 = cp[_C2]
    k = cp[_K]
    eps = cp[_EPS]
    a2 = cp[_A2]
    a3 = cp[_A3]
    b = cp[_B]
    u0 = cp[_U0]
    s0, u_eq = paper_surface(c1, c2, a2, a3, b, rd, xh)  # Eqs. 19, 23
    if cs[1] == 0.0:  # w(0) = -s0(0): start on the integral surface
        cs[0] = -s0
        cs[1] = 1.0
    w = cs[0]
    s = s0 + w
    u_reach = (k * s0 + eps * switch_function(s, int(cp[_SWITCHING]), cp[_PHI])) / b
    u = u_eq + u_reach
    # w' = k s0 (forward Euler); a growing w raises s and so u
    dw = k * s0 * ts
    if not ((u > u0 and dw > 0.0) or (u < -u0 and dw < 0.0)):
        cs[0] = w + dw
    log[0] = s
    log[1] = s0
    log[2] = u_eq
    log[3] = u_reach
    return u
