"""Sliding mode controllers (paper section 3, spec section 4) and chattering remedies.

All four controllers act on the error model of spec section 4 (paper Eq. 18),
on the bench's volt scale (``e1 = r - y``, ``e2 = e1'``, ``e3 = e1''``)::

    e1' = e2,   e2' = e3,   e3' = -a2 e2 - a3 e3 - b u + z,
    z = a2 r' + a3 r'' + r'''                                       (paper Eq. 18)

with ``a2, a3, b`` taken from the *nominal design model* handed to
``pack(model)`` (a :class:`~ehservo.model.parameters.SystemParameters`; the plant
simulated may differ). Every law is "equivalent control plus reaching term":
the part that cancels the known dynamics (the feed-forward of ``r', r'', r'''``
and the plant terms ``a2 y'``, ``a3 y''``) is logged as ``u_eq``, the rest as
``u_reach`` (both in volts, before the actuator limit, which the loop applies).

``SMC`` ("smc", the paper's controller, Eqs. 19-23)
    ``s = c1 e1 + c2 e2 + e3`` (Eq. 19), ``p^2 + c2 p + c1`` Hurwitz, so on
    ``s = 0`` ``[e1', e2'] = [[0, 1], [-c1, -c2]] [e1, e2]`` (Eq. 21);
    exponential reaching law ``s' = -eps sw(s) - k s`` (Eq. 22) gives (Eq. 23)
    ``u = (c1 e2 + c2 e3 + a2 y' + a3 y'' + r''' + eps sw(s) + k s) / b``.
    ``sw`` is ``sign`` (the paper's), ``sat(s/phi)`` (boundary layer of
    half-width ``phi``, Slotine & Sastry 1983) or ``tanh(s/phi)``.
``SuperTwistingSMC`` ("stsmc", second-order sliding mode)
    Same surface; the generalised super-twisting reaching law (Levant 1993;
    Moreno & Osorio 2012)
    ``s' = -k1 |s|^(1/2) sgn(s) - k3 s + v``, ``v' = -k2 sgn(s)``.
    The discontinuity is integrated, so ``u`` is continuous.
``IntegralSMC`` ("ismc", integral sliding mode, Utkin & Shi 1996)
    ``s = s0 + w`` with ``s0 = c1 e1 + c2 e2 + e3``, ``w' = k s0`` and
    ``w(0) = -s0(0)``: the nominal law ``u_n = u_eq + k s0 / b`` (for which
    ``s0' = -k s0``) plus a discontinuous part ``eps sw(s) / b`` that keeps
    ``s = 0`` from the first sample (up to the O(ts) zero-order-hold residue),
    so there is no reaching phase.
``TerminalSMC`` ("tsmc", nonsingular terminal sliding mode, Feng, Yu & Man 2002)
    adapted to the third-order error model through the auxiliary variable
    ``sigma = lam e1 + e2`` (relative degree two): ``s = sigma + sig(sigma')^gamma / beta``.

The state ``xh = [y, y', y'']`` comes from the loop: the true state
(``estimators.FullState``, simulation studies) or an estimator fed the measured
position. Discrete-time notes, the default gains and the measured chattering
are in ``docs/smc.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ehservo.model.parameters import SystemParameters
from ehservo.control.base import Controller, check_finite, check_nonnegative, check_positive
from ehservo.control.space import Parameter, SearchSpace

__all__ = [
    "SMC",
    "SuperTwistingSMC",
    "IntegralSMC",
    "TerminalSMC",
    "SWITCHING",
    "CTRL_SMC",
    "CTRL_STSMC",
    "CTRL_ISMC",
    "CTRL_TSMC",
    "smc_step",
    "stsmc_step",
    "ismc_step",
    "tsmc_step",
    "switch_function",
]

CTRL_SMC = 1
CTRL_STSMC = 2
CTRL_ISMC = 3
CTRL_TSMC = 4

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


# --------------------------------------------------------------------------- SMC
@dataclass(frozen=True)
class SMC(Controller):
    """Sliding mode controller with exponential reaching law (paper Eqs. 19-23).

    Sliding variable (paper Eq. 19, spec section 4)::

        s = c1 e1 + c2 e2 + e3

    with ``p^2 + c2 p + c1`` Hurwitz, so that on ``s = 0`` the error obeys
    ``[e1', e2'] = [[0, 1], [-c1, -c2]] [e1, e2]`` (Eq. 21). The exponential
    reaching law ``s' = -eps sw(s) - k s`` (Eq. 22) and the error model give
    the control law (Eq. 23, spec section 4)::

        u = (c1 e2 + c2 e3 + a2 y' + a3 y'' + r''' + eps sw(s) + k s) / b

    with ``a2, a3, b`` of the design model. ``sw`` is the paper's ``sign``, or
    a boundary layer ``sat(s / phi)`` (Slotine & Sastry 1983), or
    ``tanh(s / phi)``; inside the layer the law is the linear ``(eps/phi + k) s``,
    so the state converges to a band of ``s`` of width about ``phi`` instead
    of switching at the sample rate.

    Parameters
    ----------
    c1 : float
        Surface coefficient of ``e1`` [1/s^2], > 0. Default 900 (double root
        of ``p^2 + c2 p + c1`` at -30 rad/s).
    c2 : float
        Surface coefficient of ``e2`` [1/s], > 0. Default 60.
    eps : float
        Switching gain [V/s^3], >= 0 (the paper requires > 0; 0 leaves the pure
        exponential law). Default 5e4, i.e. a switching amplitude
        ``eps / b`` of 0.077 V.
    k : float
        Exponential reaching rate [1/s], >= 0. Default 300 (``k ts = 0.3``
        at 1 ms).
    switching : {"sign", "sat", "tanh"}
        Switching function; default ``"sign"`` (the paper's).
    phi : float
        Boundary-layer width [V/s^2] of ``sat``/``tanh``, > 0 (unused by
        ``sign``). Default 100, about ``2 eps ts`` at the defaults: the
        in-layer gain ``k + eps/phi = 800`` 1/s keeps ``(k + eps/phi) ts < 1``.

    Notes
    -----
    The defaults are hand-set, pre-GWO values (see ``docs/smc.md``): on the
    third-order model at 1 ms a 20 mm step rises in 0.11 s with 1.3 %
    overshoot and no actuator saturation, and the paper's 20 mm /
    0.4 pi rad/s sine is tracked within 0.2 % / 0.01 degrees. In the discrete
    loop the sign law keeps ``s`` in a band of a few ``eps ts`` plus the
    zero-order-hold residue of the ``a2 y'`` term (``docs/smc.md``).

    Packed gains: ``[c1, c2, eps, k, a2, a3, b, switching code, phi]``.

    Examples
    --------
    >>> SMC(switching="tanh", phi=1.0).switching
    'tanh'
    >>> SMC(c2=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: c1, c2: p^2 + c2 p + c1 must be Hurwitz, i.e. c1 > 0 and c2 > 0 (got c1=900.0, c2=-1.0)
    """

    c1: float = 900.0
    c2: float = 60.0
    eps: float = 5.0e4
    k: float = 300.0
    switching: str = "sign"
    phi: float = 100.0

    name: ClassVar[str] = "smc"
    code: ClassVar[int] = CTRL_SMC
    signal_names: ClassVar[tuple[str, ...]] = ("s", "u_eq", "u_reach")
    n_state: ClassVar[int] = 0
    search_space: ClassVar[SearchSpace] = SearchSpace((  # docs/tuning.md; phi only with a boundary layer
        Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("eps", 1.0, 1e6),
        Parameter("k", 1.0, 3e3), Parameter("phi", 0.1, 1e4)), unless=(("phi", "switching", "sign"),))

    def __post_init__(self) -> None:
        c1, c2 = _check_surface(self.c1, self.c2)
        _set(self, "c1", c1)
        _set(self, "c2", c2)
        _set(self, "eps", check_nonnegative("eps", self.eps))
        _set(self, "k", check_nonnegative("k", self.k))
        _set(self, "switching", _check_switching(self.switching))
        _set(self, "phi", check_positive("phi", self.phi))

    def pack(self, model: SystemParameters) -> np.ndarray:
        """``[c1, c2, eps, k, a2, a3, b, switching code, phi]``."""
        return np.array([self.c1, self.c2, self.eps, self.k, model.a2, model.a3, model.b,
                         float(SWITCHING[self.switching]), self.phi])


@njit(cache=True)
def smc_step(cp, cs, rd, xh, ts, log):
    """One step of the SMC law (paper Eq. 23); logs ``s, u_eq, u_reach``."""
    c1 = cp[0]
    c2 = cp[1]
    eps = cp[2]
    k = cp[3]
    a2 = cp[4]
    a3 = cp[5]
    b = cp[6]
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    e3 = rd[2] - xh[2]
    s = c1 * e1 + c2 * e2 + e3  # Eq. 19
    # Eq. 23: equivalent control (s' = 0) plus the reaching law of Eq. 22
    u_eq = (c1 * e2 + c2 * e3 + a2 * xh[1] + a3 * xh[2] + rd[3]) / b
    u_reach = (eps * switch_function(s, int(cp[7]), cp[8]) + k * s) / b
    log[0] = s
    log[1] = u_eq
    log[2] = u_reach
    return u_eq + u_reach


# --------------------------------------------------------------------------- super-twisting
@dataclass(frozen=True)
class SuperTwistingSMC(Controller):
    """Super-twisting (second-order) sliding mode on the paper's surface.

    Same sliding variable as :class:`SMC`, ``s = c1 e1 + c2 e2 + e3``. The
    reaching law is the generalised super-twisting algorithm (Levant 1993,
    "Sliding order and sliding accuracy in sliding mode control", Int. J.
    Control 58(6); with the linear term of Moreno & Osorio 2012, "Strict
    Lyapunov functions for the super-twisting algorithm", IEEE TAC 57(4))::

        s' = -k1 |s|^(1/2) sgn(s) - k3 s + v,     v' = -k2 sgn(s)

    so that, with the error model of spec section 4::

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
    code: ClassVar[int] = CTRL_STSMC
    signal_names: ClassVar[tuple[str, ...]] = ("s", "v", "u_eq", "u_reach")
    n_state: ClassVar[int] = 1
    search_space: ClassVar[SearchSpace] = SearchSpace((
        Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("k1", 1.0, 1e4),
        Parameter("k2", 10.0, 1e7), Parameter("k3", 1.0, 3e3)))

    def __post_init__(self) -> None:
        c1, c2 = _check_surface(self.c1, self.c2)
        _set(self, "c1", c1)
        _set(self, "c2", c2)
        for gain in ("k1", "k2", "k3"):
            _set(self, gain, check_nonnegative(gain, getattr(self, gain)))
        if self.k1 == 0.0 and self.k3 == 0.0:
            raise ValueError("k1, k3: at least one must be > 0 (otherwise s is not driven to 0)")

    def pack(self, model: SystemParameters) -> np.ndarray:
        """``[c1, c2, k1, k2, k3, a2, a3, b, u0]``."""
        return np.array([self.c1, self.c2, self.k1, self.k2, self.k3, model.a2, model.a3,
                         model.b, model.u0])


@njit(cache=True)
def stsmc_step(cp, cs, rd, xh, ts, log):
    """One super-twisting step; ``cs[0] = v``; logs ``s, v, u_eq, u_reach``."""
    c1 = cp[0]
    c2 = cp[1]
    k1 = cp[2]
    k2 = cp[3]
    k3 = cp[4]
    a2 = cp[5]
    a3 = cp[6]
    b = cp[7]
    u0 = cp[8]
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    e3 = rd[2] - xh[2]
    s = c1 * e1 + c2 * e2 + e3
    v = cs[0]
    u_eq = (c1 * e2 + c2 * e3 + a2 * xh[1] + a3 * xh[2] + rd[3]) / b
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


# --------------------------------------------------------------------------- integral SMC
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
    code: ClassVar[int] = CTRL_ISMC
    signal_names: ClassVar[tuple[str, ...]] = ("s", "s0", "u_eq", "u_reach")
    n_state: ClassVar[int] = 2
    search_space: ClassVar[SearchSpace] = SearchSpace((
        Parameter("c1", 1e2, 1e5), Parameter("c2", 10.0, 1e3), Parameter("k", 1.0, 3e3),
        Parameter("eps", 1.0, 1e6), Parameter("phi", 0.1, 1e4)))

    def __post_init__(self) -> None:
        c1, c2 = _check_surface(self.c1, self.c2)
        _set(self, "c1", c1)
        _set(self, "c2", c2)
        _set(self, "k", check_nonnegative("k", self.k))
        _set(self, "eps", check_nonnegative("eps", self.eps))
        _set(self, "switching", _check_switching(self.switching))
        _set(self, "phi", check_positive("phi", self.phi))

    def pack(self, model: SystemParameters) -> np.ndarray:
        """``[c1, c2, k, eps, a2, a3, b, switching code, phi, u0]``."""
        return np.array([self.c1, self.c2, self.k, self.eps, model.a2, model.a3, model.b,
                         float(SWITCHING[self.switching]), self.phi, model.u0])


@njit(cache=True)
def ismc_step(cp, cs, rd, xh, ts, log):
    """One integral-SMC step; ``cs = [w, started]``; logs ``s, s0, u_eq, u_reach``."""
    c1 = cp[0]
    c2 = cp[1]
    k = cp[2]
    eps = cp[3]
    a2 = cp[4]
    a3 = cp[5]
    b = cp[6]
    u0 = cp[9]
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    e3 = rd[2] - xh[2]
    s0 = c1 * e1 + c2 * e2 + e3
    if cs[1] == 0.0:  # w(0) = -s0(0): start on the integral surface
        cs[0] = -s0
        cs[1] = 1.0
    w = cs[0]
    s = s0 + w
    u_eq = (c1 * e2 + c2 * e3 + a2 * xh[1] + a3 * xh[2] + rd[3]) / b
    u_reach = (k * s0 + eps * switch_function(s, int(cp[7]), cp[8])) / b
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


# --------------------------------------------------------------------------- terminal SMC
@dataclass(frozen=True)
class TerminalSMC(Controller):
    """Nonsingular terminal sliding mode (Feng, Yu & Man 2002), adapted to order three.

    Feng, Yu & Man, "Non-singular terminal sliding mode control of rigid
    manipulators", Automatica 38 (2002) 2159-2167, for a double integrator
    ``x1' = x2, x2' = f + g u``: ``s = x1 + x2^(p/q) / beta`` with odd
    ``p > q`` and ``1 < p/q < 2``, and ``u = -g^-1 (f + beta (q/p) x2^(2 - p/q)
    + eta sgn(s))``. No negative power of a state appears (nonsingular), ``s``
    reaches 0 in finite time and on ``s = 0`` ``x1`` reaches 0 in finite time.

    Adaptation to the third-order error model (spec section 4): the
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
    code: ClassVar[int] = CTRL_TSMC
    signal_names: ClassVar[tuple[str, ...]] = ("s", "sigma", "u_eq", "u_reach")
    n_state: ClassVar[int] = 0
    search_space: ClassVar[SearchSpace] = SearchSpace((
        Parameter("lam", 2.0, 500.0), Parameter("beta", 1.0, 1e5), Parameter("gamma", 1.05, 1.95, "linear"),
        Parameter("eta", 1.0, 1e6), Parameter("phi", 1e-3, 10.0)))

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

    def pack(self, model: SystemParameters) -> np.ndarray:
        """``[lam, beta, gamma, eta, a2, a3, b, switching code, phi]``."""
        return np.array([self.lam, self.beta, self.gamma, self.eta, model.a2, model.a3, model.b,
                         float(SWITCHING[self.switching]), self.phi])


@njit(cache=True)
def tsmc_step(cp, cs, rd, xh, ts, log):
    """One nonsingular-terminal-SMC step; logs ``s, sigma, u_eq, u_reach``."""
    lam = cp[0]
    beta = cp[1]
    gamma = cp[2]
    eta = cp[3]
    a2 = cp[4]
    a3 = cp[5]
    b = cp[6]
    e1 = rd[0] - xh[0]
    e2 = rd[1] - xh[1]
    e3 = rd[2] - xh[2]
    sigma = lam * e1 + e2
    dsigma = e3 + lam * e2
    s = sigma + _sig(dsigma, gamma) / beta  # Feng, Yu & Man (2002) on (sigma, sigma')
    u_eq = (a2 * xh[1] + a3 * xh[2] + rd[3] + lam * e3) / b
    u_reach = ((beta / gamma) * _sig(dsigma, 2.0 - gamma)
               + eta * switch_function(s, int(cp[7]), cp[8])) / b
    log[0] = s
    log[1] = sigma
    log[2] = u_eq
    log[3] = u_reach
    return u_eq + u_reach
