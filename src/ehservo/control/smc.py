"""The paper's sliding mode controller, Eqs. 19-23 (paper section 3, docs/equations.md §4).

The sliding-mode family shares this module's conventions; its chattering remedies
live one per file: ``stsmc.py``, ``ismc.py``, ``tsmc.py``; the switching
functions and checks they share are in ``sliding.py``.

All four controllers act on the error model of docs/equations.md §4.1 (paper Eq. 18),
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

from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from ehservo.control.base import Controller, check_nonnegative, check_positive
from ehservo.control.sliding import paper_surface, SWITCHING, _check_surface, _check_switching, _set, switch_function
from ehservo.core.layout import Layout
from ehservo.model.parameters import SystemParameters
from ehservo.control.space import Parameter, SearchSpace

__all__ = ["SMC", "SWITCHING", "smc_step", "switch_function"]


@dataclass(frozen=True)
class SMC(Controller):
    """Sliding mode controller with exponential reaching law (paper Eqs. 19-23).

    Sliding variable (paper Eq. 19, docs/equations.md §4.2)::

        s = c1 e1 + c2 e2 + e3

    with ``p^2 + c2 p + c1`` Hurwitz, so that on ``s = 0`` the error obeys
    ``[e1', e2'] = [[0, 1], [-c1, -c2]] [e1, e2]`` (Eq. 21). The exponential
    reaching law ``s' = -eps sw(s) - k s`` (Eq. 22) and the error model give
    the control law (Eq. 23, docs/equations.md §4.3)::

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
    layout: ClassVar[Layout] = Layout('c1', 'c2', 'eps', 'k', 'a2', 'a3', 'b', 'switching', 'phi')
    signal_names: ClassVar[tuple[str, ...]] = ("s", "u_eq", "u_reach")
    signal_units: ClassVar[tuple[str, ...]] = ("V/s^2", "V", "V")
    n_state: ClassVar[int] = 0
    search_space: ClassVar[SearchSpace] = SearchSpace((  # docs/tuning.md; phi only with a boundary layer
        Parameter("c1", 10.0, 1e7), Parameter("c2", 1.0, 1e4), Parameter("eps", 1.0, 1e8),
        Parameter("k", 0.1, 1e4), Parameter("phi", 0.01, 1e5)), unless=(("phi", "switching", "sign"),))
    kernel: ClassVar[str] = "smc_step"

    def __post_init__(self) -> None:
        c1, c2 = _check_surface(self.c1, self.c2)
        _set(self, "c1", c1)
        _set(self, "c2", c2)
        _set(self, "eps", check_nonnegative("eps", self.eps))
        _set(self, "k", check_nonnegative("k", self.k))
        _set(self, "switching", _check_switching(self.switching))
        _set(self, "phi", check_positive("phi", self.phi))

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """The gains and the design model's ``a2, a3, b`` (the switching law as its code)."""
        return {"c1": self.c1, "c2": self.c2, "eps": self.eps, "k": self.k, "a2": model.a2, "a3": model.a3,
                "b": model.b, "switching": float(SWITCHING[self.switching]), "phi": self.phi}


_C1, _C2, _EPS, _K, _A2, _A3, _B, _SWITCHING, _PHI = SMC.layout.constants()


@njit(cache=True, inline="always")
def smc_step(cp, cs, rd, xh, ts, log):
    """One step of the SMC law (paper Eq. 23); logs ``s, u_eq, u_reach``."""
    c1 = cp[_C1]
    c2 = cp[_C2]
    eps = cp[_EPS]
    k = cp[_K]
    a2 = cp[_A2]
    a3 = cp[_A3]
    b = cp[_B]
    s, u_eq = paper_surface(c1, c2, a2, a3, b, rd, xh)  # Eqs. 19, 23
    # Eq. 23: equivalent control (s' = 0) plus the reaching law of Eq. 22
    u_reach = (eps * switch_function(s, int(cp[_SWITCHING]), cp[_PHI]) + k * s) / b
    log[0] = s
    log[1] = u_eq
    log[2] = u_reach
    return u_eq + u_reach
