"""Dynamic soft variable structure controller (paper section 4, docs/equations.md §5).

Error-state regulation on the bench's volt scale with tracking feedforward::

    x    = [e1, e2, e3] = Kf [r, r', r''] - [y, y', y'']        (docs/equations.md §1)
    u_ff = z / b,  z = a2 r' + a3 r'' + r'''                     (docs/equations.md §4.1, §5.1)
    u    = u_ff + v,   v = -(k + p l)^T x                        (paper Eq. 26)

so that on the nominal third-order model ``x' = A x + B v`` with
``A = [[0, 1, 0], [0, 0, 1], [0, -a2, -a3]]``, ``B = [0, 0, -b]``
(:func:`ehservo.control.dsvsc_design.error_model`). The selection parameter ``p`` (the
controller state ``cs[0]``) obeys the selection strategy (paper Eq. 34)::

    q p' = x^T R B l^T x - p r(p, x)

with ``R`` from ``A0^T R + R A0 = -Q`` (paper Eq. 32), which gives exactly
``V' = -x^T Q x - 2 p^2 r(p, x)`` for ``V = x^T R x + q p^2``.

The function r (the paper's Eq. 40 did not survive extraction; derivation in
``docs/dsvsc.md``). With ``a = l^T x``, ``c = k^T x``, ``g = x^T R B l^T x``,
the tightened limit ``ub = u0 / (1 + mu)`` and

    [lower, upper] = {p : |u_ff - c - p a| <= ub}                (paper Eq. 35)
    alpha = max(-P, lower),  beta = min(P, upper)                (paper Eqs. 36-39)
    lo = min(alpha, 0),  hi = max(beta, 0)

(if ``[lower, upper]`` misses ``[-P, P]``, ``alpha = beta`` is the point of
``[-P, P]`` nearest to it; if ``a = 0`` and no p is admissible, ``alpha = beta
= 0``), ``r = h(p) / p`` (``r = mu0`` on ``[lo, hi]``, which contains 0) where
``h`` is continuous, piecewise linear and increasing::

    h(p) = mu0 p                              lo <= p <= hi      (r = mu0)
    h(p) = mu0 hi + kappa (p - hi)            p > hi
    h(p) = mu0 lo + kappa (p - lo)            p < lo
    kappa = max(mu0, (|g| + mu0 max(|lo|, |hi|)) / delta)
    delta = mu min(P, ub / |a|)               (mu P if a = 0)

r is continuous, ``mu0 <= r <= kappa`` (so ``r > 0``), equals ``mu0`` on the
admissible interval, and outside it the stiff branch pushes ``p`` back: for
frozen ``x`` the equilibrium of the selection strategy lies at most ``delta``
beyond the interval, where ``|u| <= ub (1 + mu) = u0``.

Integration. Over each controller period the selection strategy is integrated
EXACTLY (piecewise exponential, switching pieces at the breakpoints of h) with
``x`` held at the current sample, and the command uses the value at the end of
that interval (an implicit-in-x, exact-in-p step: no stiffness limit on ``ts``,
however large ``kappa / q`` is).

Feedforward switch. ``feedforward = False`` drops ``u_ff`` (``u = v``), the law
exactly as the paper's Eq. 26 prints it; the default (``True``) keeps the
tracking feedforward ``z / b`` that this implementation adds (docs/dsvsc.md §1).

Compiled layout of ``cp`` (``DSVSC.pack``)::

    [a2, a3, b, u0, k1, k2, k3, l1, l2, l3, R (9, row-major), q, mu0, mu, P, RB (3), ff]

Logged signals: ``p``, ``alpha``, ``beta`` (with the tightened limit ``ub``) and
``V = x^T R x + q p^2`` [V^2 in the volt-scale error coordinates].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar, Sequence

import numpy as np
from numba import njit

from ehservo.control.dsvsc_design import DSVSCDesign, design_dsvsc, error_model
from ehservo.model.parameters import SystemParameters
from ehservo.control.base import Controller, check_finite, check_positive
from ehservo.control.poles import DSVSC_SPACE, hydraulic_poles, place
from ehservo.control.space import SearchSpace
from ehservo.core.layout import Layout

__all__ = [
    "DSVSC",
    "dsvsc_step",
    "dsvsc_selection",
    "dsvsc_r",
    "dsvsc_rate",
    "dsvsc_advance",
    "PAPER_GAINS_M",
]

#: fields of the packed gains ``cp`` (``DSVSC.packed``)
LAYOUT = Layout("a2", "a3", "b", "u0", ("k", 3), ("l", 3), ("R", 9), "q", "mu0", "mu", "P", ("RB", 3), "ff")
_A2, _A3, _B, _U0, _K, _L, _R, _Q, _MU0, _MU, _P, _RB, _FF = LAYOUT.constants()

#: The paper's GWO result (Section 4.3): gains on the state pair (e1, e2) in SI
#: units (m, m/s), command in volts. See ``DSVSC.paper_preset`` and docs/dsvsc.md.
PAPER_GAINS_M: dict[str, tuple[float, float]] = {"k": (-51.0, 1.38), "l": (18.7, -51.4)}


# --------------------------------------------------------------------------- compiled
@njit(cache=True)
def dsvsc_selection(cp, x, uff):
    """Quantities of the selection strategy at error state ``x`` and feedforward ``uff``.

    Returns ``(a, c, g, alpha, beta, lo, hi, kappa)``: ``a = l^T x``,
    ``c = k^T x``, ``g = x^T R B l^T x``, the bounds of p (paper Eqs. 35-39,
    tightened limit ``u0 / (1 + mu)``), the hull ``[lo, hi]`` of the bounds and
    0, and the outer slope ``kappa`` of ``h(p) = p r(p, x)``.
    """
    u0 = cp[_U0]
    mu0 = cp[_MU0]
    mu = cp[_MU]
    pmax = cp[_P]
    ub = u0 / (1.0 + mu)
    a = cp[_L] * x[0] + cp[_L + 1] * x[1] + cp[_L + 2] * x[2]
    c = cp[_K] * x[0] + cp[_K + 1] * x[1] + cp[_K + 2] * x[2]
    g = (cp[_RB] * x[0] + cp[_RB + 1] * x[1] + cp[_RB + 2] * x[2]) * a
    w = uff - c  # u = w - p a
    if a > 0.0:
        lower = (w - ub) / a                                   # paper Eq. 35, l^T x > 0
        upper = (w + ub) / a
    elif a < 0.0:
        lower = (w + ub) / a                                   # paper Eq. 35, l^T x < 0
        upper = (w - ub) / a
    elif abs(w) <= ub:
        lower = -np.inf
        upper = np.inf
    else:  # a = 0 and no p helps
        lower = 0.0
        upper = 0.0
    alpha = max(-pmax, lower)                                  # paper Eqs. 36-39
    beta = min(pmax, upper)
    if alpha > beta:  # [lower, upper] misses [-P, P]: its nearest point in [-P, P]
        if lower > pmax:
            alpha = pmax
            beta = pmax
        else:
            alpha = -pmax
            beta = -pmax
    lo = min(alpha, 0.0)
    hi = max(beta, 0.0)
    if a != 0.0:
        delta = mu * min(pmax, ub / abs(a))
    else:
        delta = mu * pmax
    kappa = max(mu0, (abs(g) + mu0 * max(abs(lo), abs(hi))) / delta)
    return a, c, g, alpha, beta, lo, hi, kappa


@njit(cache=True)
def _h(p, lo, hi, mu0, kappa):
    """``h(p) = p r(p, x)``: continuous, piecewise linear, increasing."""
    if p > hi:
        return mu0 * hi + kappa * (p - hi)
    if p < lo:
        return mu0 * lo + kappa * (p - lo)
    return mu0 * p


@njit(cache=True)
def dsvsc_r(cp, p, x, uff):
    """The function ``r(p, x)`` of the selection strategy (replaces paper Eq. 40)."""
    a, c, g, alpha, beta, lo, hi, kappa = dsvsc_selection(cp, x, uff)
    mu0 = cp[_MU0]
    # h(p) / p written so that it cannot underflow: beyond an edge e (same sign as p),
    # r = kappa + (mu0 - kappa) e / p with 0 <= e / p < 1
    if p > hi:
        return kappa + (mu0 - kappa) * (hi / p)
    if p < lo:
        return kappa + (mu0 - kappa) * (lo / p)
    return mu0


@njit(cache=True)
def dsvsc_rate(cp, p, x, uff):
    """``p' = (x^T R B l^T x - p r(p, x)) / q`` (paper Eq. 34)."""
    a, c, g, alpha, beta, lo, hi, kappa = dsvsc_selection(cp, x, uff)
    return (g - _h(p, lo, hi, cp[_MU0], kappa)) / cp[_Q]


@njit(cache=True)
def _advance(p, g, lo, hi, mu0, kappa, q, T):
    """Exact solution after ``T`` of ``q p' = g - h(p)`` (x frozen).

    On each linear piece ``h = s p + c0`` the solution is
    ``p_eq + (p - p_eq) exp(-s t / q)``; since h is increasing, p moves
    monotonically towards the unique root of ``h = g`` and crosses at most two
    breakpoints.
    """
    t = T
    piece = 1
    if p < lo:
        piece = 0
    elif p > hi:
        piece = 2
    for _ in range(4):
        if piece == 0:
            s = kappa
            c0 = (mu0 - kappa) * lo
        elif piece == 2:
            s = kappa
            c0 = (mu0 - kappa) * hi
        else:
            s = mu0
            c0 = 0.0
        peq = (g - c0) / s
        if peq > p:
            if piece == 2:
                return peq + (p - peq) * math.exp(-s * t / q)
            edge = lo if piece == 0 else hi
            if peq <= edge:
                return peq + (p - peq) * math.exp(-s * t / q)
            step = 1
        elif peq < p:
            if piece == 0:
                return peq + (p - peq) * math.exp(-s * t / q)
            edge = hi if piece == 2 else lo
            if peq >= edge:
                return peq + (p - peq) * math.exp(-s * t / q)
            step = -1
        else:
            return p
        tau = (q / s) * math.log((p - peq) / (edge - peq))
        if tau >= t:
            return peq + (p - peq) * math.exp(-s * t / q)
        t -= tau
        p = edge
        piece += step
    return p


@njit(cache=True)
def dsvsc_advance(cp, p, x, uff, T):
    """``p`` after ``T`` seconds of the selection strategy with ``x`` held (exact)."""
    a, c, g, alpha, beta, lo, hi, kappa = dsvsc_selection(cp, x, uff)
    return _advance(p, g, lo, hi, cp[_MU0], kappa, cp[_Q], T)


@njit(cache=True, inline="always")
def dsvsc_step(cp, cs, rd, xh, ts, log):
    """One DSVSC step; ``cs[0]`` is the selection parameter p."""
    x = np.empty(3)
    x[0] = rd[0] - xh[0]
    x[1] = rd[1] - xh[1]
    x[2] = rd[2] - xh[2]
    uff = cp[_FF] * (cp[_A2] * rd[1] + cp[_A3] * rd[2] + rd[3]) / cp[_B]  # u_ff = z / b (ff = 0: Eq. 26)
    a, c, g, alpha, beta, lo, hi, kappa = dsvsc_selection(cp, x, uff)
    p = _advance(cs[0], g, lo, hi, cp[_MU0], kappa, cp[_Q], ts)     # paper Eq. 34, exact
    cs[0] = p
    v = 0.0
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += cp[_R + 3 * i + j] * x[j]
        v += x[i] * acc
    log[0] = p
    log[1] = alpha
    log[2] = beta
    log[3] = v + cp[_Q] * p * p                                      # paper Eq. 30
    return uff - (c + p * a)                                         # paper Eq. 26


# --------------------------------------------------------------------------- Python side
_VECTOR_FIELDS = ("k1", "k2", "k3", "l1", "l2", "l3", "Q1", "Q2", "Q3")


@dataclass(frozen=True)
class DSVSC(Controller):
    """Dynamic soft variable structure controller on the third-order error model.

    Gains act on the volt-scale error state ``x = [e1, e2, e3]`` (V, V/s,
    V/s^2) with the sign convention of docs/equations.md §5.1: ``v = -(k + p l)^T x``
    and ``B = [0, 0, -b]``, so a stabilising ``k`` has negative entries.

    Parameters
    ----------
    k1, k2, k3 : float
        Base gain ``k`` [V/V, V s/V, V s^2/V]; ``A - B k^T`` must be Hurwitz on
        the design model. Default: closed-loop poles ``-3`` and
        ``omega_h (-0.2 +/- j sqrt(1 - 0.2^2))`` on Table 1 (see ``from_poles``).
    l1, l2, l3 : float
        Direction ``l`` scaled by ``p``. Default: the gain of the poles ``-40``,
        ``omega_h (-0.5 +/- j sqrt(0.75))`` minus ``k``, so ``p = 1`` is that
        faster controller.
    Q1, Q2, Q3 : float
        Diagonal of ``Q`` in ``A0^T R + R A0 = -Q`` (> 0).
    q : float
        Weight of p in ``V = x^T R x + q p^2`` (> 0); larger is slower selection.
    mu : float
        Relative width of the anti-windup region of r, in (0, 1).
    mu0 : float
        Value of r inside ``(alpha, beta)``, in (0, 1).
    P : float
        Bound ``|p| <= P`` (> 0).
    feedforward : bool
        Add the tracking feedforward ``u_ff = z / b`` (default ``True``); ``False``
        is the paper's Eq. 26 as printed, ``u = -(k + p l)^T x``.

    Notes
    -----
    The defaults are a hand-tuned, pre-GWO design on the nominal third-order
    model at ``ts = 1 ms`` (``docs/dsvsc.md``): the guaranteed ellipsoid holds
    steps up to 24 mm; a 20 mm step settles (5 %) in 0.22 s against 1.0 s for
    ``k`` alone, with no overshoot, ``max |u| = 7 V`` and no clamping; 30 and
    50 mm steps settle in 0.20 and 0.25 s without clamping; the paper's sine
    (20 mm, 0.4 pi rad/s) is tracked within 0.03 % and 0.01 degrees (mostly
    the feedforward's work). Designed on the third-order model, the defaults
    are NOT stable on the fifth-order plant (``linear5``): the damping of the
    hydraulic pair needs acceleration feedback that the valve lag turns
    unstable (``docs/dsvsc.md``, "Limits").

    Examples
    --------
    >>> ctrl = DSVSC()
    >>> d = ctrl.design(SystemParameters())
    >>> bool(all(d.poles.real < 0))
    True
    >>> DSVSC(mu0=1.5)
    Traceback (most recent call last):
    ...
    ValueError: mu0: must be in (0, 1) (got 1.5)
    """

    k1: float = -2.5906735751295327
    k2: float = -0.0013847732741574896
    k3: float = -0.0004311814102854609
    l1: float = -31.951640759930815
    l2: float = -0.044774335864432024
    l3: float = -0.0007494431384358414
    Q1: float = 1.0
    Q2: float = 3e-3
    Q3: float = 3e-7
    q: float = 0.6
    mu: float = 0.05
    mu0: float = 0.5
    P: float = 1.0
    feedforward: bool = True

    name: ClassVar[str] = "dsvsc"
    layout: ClassVar[Layout] = LAYOUT
    signal_names: ClassVar[tuple[str, ...]] = ("p", "alpha", "beta", "V")
    signal_units: ClassVar[tuple[str, ...]] = ("1", "1", "1", "")
    n_state: ClassVar[int] = 1
    search_space: ClassVar[SearchSpace] = DSVSC_SPACE  # closed-loop poles (ehservo.control.poles)
    kernel: ClassVar[str] = "dsvsc_step"

    def __post_init__(self) -> None:
        ff = self.feedforward
        if not isinstance(ff, (bool, np.bool_)):
            raise ValueError(f"feedforward: must be true or false (got {ff!r})")
        object.__setattr__(self, "feedforward", bool(ff))
        for f in fields(self):
            if f.name != "feedforward":
                object.__setattr__(self, f.name, check_finite(f.name, getattr(self, f.name)))
        for name in ("Q1", "Q2", "Q3", "q", "P"):
            check_positive(name, getattr(self, name))
        for name in ("mu", "mu0"):
            value = check_positive(name, getattr(self, name))
            if not value < 1.0:
                raise ValueError(f"{name}: must be in (0, 1) (got {value!r})")

    # ------------------------------------------------------------ vectors
    @property
    def k(self) -> np.ndarray:
        """Base gain vector ``[k1, k2, k3]``."""
        return np.array([self.k1, self.k2, self.k3])

    @property
    def l(self) -> np.ndarray:
        """Direction vector ``[l1, l2, l3]``."""
        return np.array([self.l1, self.l2, self.l3])

    @property
    def Q(self) -> np.ndarray:
        """``diag(Q1, Q2, Q3)``."""
        return np.diag([self.Q1, self.Q2, self.Q3])

    # ------------------------------------------------------------ design
    def design(self, model: SystemParameters, *, x0: Sequence[float] | None = None) -> DSVSCDesign:
        """The checked design on the error model of ``model`` (``ValueError`` if invalid).

        ``x0`` (volt-scale error state) warns when outside the guaranteed ellipsoid.
        """
        A, B = error_model(model.a2, model.a3, model.b)
        return design_dsvsc(A, B, self.k, self.l, self.Q, self.q, self.P, model.u0, self.mu,
                            self.mu0, x0=x0)

    def packed(self, model: SystemParameters, ts: float) -> dict[str, object]:
        """The checked design on ``model`` (module docstring): ``a2, a3, b, u0, k, l, R, q, mu0, mu, P, RB, ff``."""
        d = self.design(model)
        return {"a2": model.a2, "a3": model.a3, "b": model.b, "u0": model.u0, "k": d.k, "l": d.l,
                "R": d.R.ravel(), "q": d.q, "mu0": d.mu0, "mu": d.mu, "P": d.P, "RB": d.RB,
                "ff": 1.0 if self.feedforward else 0.0}

    def max_step(self, model: SystemParameters) -> float:
        """Largest step from rest [m] inside the guaranteed ellipsoid (a step has no feedforward).

        The ellipsoid's level uses the tightened limit ``ub = u0 / (1 + mu)`` the law
        enforces (docs/dsvsc.md §2), so a step of this height starts with ``p = 0`` admissible.
        """
        return self.design(model).max_scale([model.Kf, 0.0, 0.0])

    # ------------------------------------------------------------ constructors
    @staticmethod
    def gains_from_poles(model: SystemParameters, poles: Sequence[complex]) -> np.ndarray:
        """``k`` with ``eig(A - B k^T) = poles`` on the error model (:func:`ehservo.control.poles.place`)."""
        return place(*error_model(model.a2, model.a3, model.b), poles)

    @classmethod
    def from_poles(
        cls,
        model: SystemParameters,
        poles: Sequence[complex],
        fast_poles: Sequence[complex],
        **gains: float,
    ) -> "DSVSC":
        """``k`` placing ``poles`` and ``l = k_fast - k`` with ``k_fast`` placing ``fast_poles``.

        With this ``l`` the frozen law at ``p = 1`` is the fast controller, at
        ``p = 0`` the base one. Other gains (``Q1``, ``q``, ``mu`` ...) pass through.
        """
        k = cls.gains_from_poles(model, poles)
        l = cls.gains_from_poles(model, fast_poles) - k
        vec = dict(zip(_VECTOR_FIELDS[:6], (*k, *l)))
        return cls(**vec, **gains)

    @staticmethod
    def hydraulic_poles(lam: float, zeta: float, model: SystemParameters) -> list[complex]:
        """``[-lam, omega_h (-zeta +/- j sqrt(1 - zeta^2))]``: a real pole plus a damped hydraulic pair."""
        return hydraulic_poles(lam, zeta, model)

    @classmethod
    def paper_preset(cls, model: SystemParameters | None = None, **gains: float) -> "DSVSC":
        """The paper's ``k = [-51, 1.38]``, ``l = [18.7, -51.4]`` on the pair (e1, e2) in SI.

        The paper's gains act on ``(e1 [m], e2 [m/s])``; on the volt scale
        (``x = Kf e``) they are divided by ``Kf``, and the acceleration error
        gets no gain (``k3 = l3 = 0``). See docs/dsvsc.md for the closed-loop
        poles and why this reading is the consistent one.
        """
        model = SystemParameters() if model is None else model
        (k1, k2), (l1, l2) = PAPER_GAINS_M["k"], PAPER_GAINS_M["l"]
        kf = model.Kf
        base = dict(k1=k1 / kf, k2=k2 / kf, k3=0.0, l1=l1 / kf, l2=l2 / kf, l3=0.0)
        base.update(gains)
        return cls(**base)
