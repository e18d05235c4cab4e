"""Nonsingular terminal sliding mode controller (Feng, Yu & Man 2002) on the third-order error model (``smc.py``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.control.base import Controller, check_nonnegative, check_positive
from ehservo.control.space import Parameter, SearchSpace
from ehservo.control.sliding import SWITCHING, _check_switching, _set, _sig, switch_function
from ehservo.core.layout import Layout
from ehservo.model.parameters import SystemParameters

__all__ = ["TerminalSMC", "tsmc_step"]


@dataclass(frozen=True)
class TerminalSMC(Controller):
    """Nonsingular terminal sliding mode (Feng, Yu & Man 2002), adapted to order three.

    Feng, Yu & Man, "Non-singular terminal sliding mode control of rigid
    manipulators", Automatica 38 (2002) 2159-2167, for a double integrator
    ``x1' = x2, x2' = f + g u``: ``s = x1 + x2^(p/q) / beta`` with odd
    ``p > q`` and ``1 < p/q < 2``, and ``u = -g^-1 (f + beta (q/p) x2^(2 - p/q)
    + eta sgn(s))``. No negative power of a state appears (nonsingular), ``s``
    reaches 0 in finite time and on ``s = 0`` ``x1`` reaches 0 in finite time.

    Adaptation to the third-order error model (docs/equations.md §4.1): the
    auxiliary variable ``sigma = lam e1 + e2`` has relative degree two,
    ``sigma' = e3 + lam e2`` and ``sigma'' = -a2 e2 - (a3 - lam) e3 - b u + z``,
    so ``(sigma, sigma')`` is a double integrator driven by ``u``. Feng et al.'s
    surface is applied to it, with ``x^(p/q)`` for odd ``p, q`` written as the
    sign-preserving power ``sig(x)^gamma = |x|^gamma sgn(x)``, ``gamma = p/q``::

        s = sigma + sig(sigma')^gamma / beta,          1 < gamma < 2
        sigma'' = -(beta / gamma) sig(sigma')^(2 - gamma) - eta sw(s)
        u = (a2 y' + a3 y'' + r''' + lam e3 + (beta/gamma) sig(sigma')^(2-gamma)
             + eta sw(s)) / b

    which gives ``s' = -(gamma / beta) |sigma'|^(gamma - 1) eta sw(s)``.
    Once ``s = 0``, ``sigma`` reaches 0 in finite time and then ``e1`` decays as
    ``e1' = -lam e1``. ``sw`` is ``sign`` (Feng et al.), ``sat`` or ``tanh``.

    Parameters
    ----------
    lam : float
        Rate of the final linear error decay [1/s], > 0. Default 20.
    beta : float
        Terminal surface gain, > 0. Default 1000.
    gamma : float
        Exponent ``p/q``, in (1, 2). Default 5/3 (Feng et al.'s p = 5, q = 3).
    eta : float
        Switching gain [V/s^3], >= 0. Default 5e4.
    switching : {"sign", "sat", "tanh"}
        Switching function. Default ``"tanh"``.
    phi : float
        Boundary-layer width [V/s], > 0. Default 1.

    Notes
    -----
    Hand-set, pre-GWO defaults (``docs/smc.md``). Packed gains:
    ``[lam, beta, gamma, eta, a2, a3, b, switching code, phi]``.
    """

    lam: float = 20.0
    beta: float = 1000.0
    gamma: float = 5.0 / 3.0
    eta: float = 5.0e4
    switching: str = "tanh"
    phi: float = 1.0

    name: ClassVar[str] = "tsmc"
    layout: ClassVar[Layout] = Layout('lam', 'beta', 'gamma', 'eta', 'a2', 'a3', 'b', 'switching', 'phi')
    signal_names: ClassVar[tuple[str, ...]] = ("s", "sigma", "u_eq", "u_reach")
    signal_units: ClassVar[tuple[str, ...]] = ("V/s", "V/s", "V", "V")
    n_state: ClassVar[int] = 0
    search_space: ClassVar[SearchSpace] = SearchSpace((
        Parameter("lam", 2.0, 500.0), Parameter("beta", 1.0, 1e5), Parameter("gamma", 1.05, 1.95, "linear"),
        Parameter("eta", 1.0, 1e6), Parameter("phi", 1e-3, 10.0)))
    kernel: ClassVar[str] = "tsmc_step"

    def __post_init__(self) -> None:
        _set(self, "lam", check_positive("lam", self.lam))
        _set(self, "beta", check_positive("beta", self.beta))
        gamma = check_positive("gamma", self.gamma)
        if not 1.0 < gamma < 2.0:
            raise ValueError(f"gamma: must lie in (1, 2) (got {gamma!r})")
        _set(self, "gamma", gamma)
        _set(self, "eta", check_nonnegative("eta", self.eta))
        _set(self, "switching", _check_switching(self.switching))
        _set(self, "phi", check_positive("phi", self.phi))

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """The gains and the design model's ``a2, a3, b`` (the switching law as its code)."""
        return {"lam": self.lam, "beta": self.beta, "gamma": self.gamma, "eta": self.eta, "a2": model.a2,
                "a3": model.a3, "b": model.b, "switching": float(SWITCHING[self.switching]), "phi": self.phi}


_LAM, _BETA, _GAMMA, _ETA, _A2, _A3, _B, _SWITCHING, _PHI = TerminalSMC.layout.constants()


@njit(cache=True, inline="always")
def tsmc_step(cp, cs, rd, xh, ts, log):
    """One nonsingular-terminal-SMC step; logs ``s, sigma, u_eq, u_reach``."""
    lam = cp[_LAM]
    beta = cp[_BETA]
    gamma = cp[_GAMMA]
    eta = cp[_ETA]
    a2 = cp[_A2]
    a3 = cp[_A3]
    b = cp[_B]
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    e3 = rd[2] - xh[2]
    sigma = lam * e1 + e2
    dsigma = e3 + lam * e2
    s = sigma + _sig(dsigma, gamma) / beta  # Feng, Yu & Man (2002) on (sigma, sigma')
    u_eq = (a2 * xh[1] + a3 * xh[2] + rd[3] + lam * e3) / b
    u_reach = ((beta / gamma) * _sig(dsigma, 2.0 - gamma)
               + eta * switch_function(s, int(cp[_SWITCHING]), cp[_PHI])) / b
    log[0] = s
    log[1] = sigma
    log[2] = u_eq
    log[3] = u_reach
    return u_eq + u_reach
