"""Design routine of the dynamic soft variable structure controller (docs/equations.md §5).

The DSVSC regulates the error state ``x`` of ``x' = A x + B v`` with

    v = -(k + p l)^T x                                   (paper Eq. 26)
    x' = (A0 - p B l^T) x,   A0 = A - B k^T              (paper Eq. 27)
    V(x, p) = x^T R x + q p^2,  A0^T R + R A0 = -Q       (paper Eqs. 30, 32)
    q p' = x^T R B l^T x - p r(p, x)                     (paper Eq. 34)

so that ``V' = -x^T Q x - 2 p^2 r(p, x)`` (paper Eq. 32) and ``r > 0`` makes
``V`` a Lyapunov function of the joint ``(x, p)`` system. This module does the
offline part: it checks that ``A0`` is Hurwitz, solves the Lyapunov equation
with :func:`scipy.linalg.solve_continuous_lyapunov`, checks that ``R`` is
positive definite and computes the guaranteed ellipsoid level

    c_max = ub^2 / (k^T R^-1 k),   ub = u0 / (1 + mu)    (docs/dsvsc.md §2)

``max_{x^T R x <= c} |k^T x| = sqrt(c k^T R^-1 k)``, so inside the ellipsoid
``x^T R x <= c_max`` the linear law ``v = -k^T x`` alone respects ``|v| <= ub``,
the tightened limit the selection strategy enforces (``p = 0`` admissible); ``V``
decreases, so a trajectory that starts there stays there. (Before issue 21 the
level used ``u0`` instead of ``ub``: then ``p = 0`` was admissible only on the
part of the ellipsoid inside the slab ``|k^T x| <= ub``.)

:func:`frozen_hurwitz_interval` gives the interval of ``p`` on which the frozen
law ``A - B (k + p l)^T`` is Hurwitz (closed form, Routh-Hurwitz on the
characteristic polynomial, which is affine in ``p``).

The routine is cheap (one 3x3 Lyapunov solve, one eigenvalue and one Cholesky
factorisation, about 0.1 ms) because a tuner calls it for every candidate.

Examples
--------
>>> import numpy as np
>>> A = np.array([[0.0, 1.0], [-2.0, -3.0]]); B = np.array([0.0, 1.0])
>>> d = design_dsvsc(A, B, k=[1.0, 1.0], l=[0.5, 0.0], Q=np.eye(2), q=1.0, P=5.0,
...                  u0=1.0, mu=0.1, mu0=0.5)
>>> bool(d.contains([0.1, 0.0])), bool(d.contains([10.0, 0.0]))
(True, False)
>>> design_dsvsc(A, B, k=[-5.0, 0.0], l=[0.0, 0.0], Q=np.eye(2), q=1.0, P=1.0,
...              u0=1.0, mu=0.1, mu0=0.5)
Traceback (most recent call last):
...
ValueError: k: A - B k^T is not Hurwitz (eigenvalue 0.79129 has real part >= 0)
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve, solve_continuous_lyapunov

from ehservo.core.checks import check_positive

__all__ = ["DSVSCDesign", "design_dsvsc", "error_model", "OutsideEllipsoidWarning", "frozen_hurwitz_interval",
           "frozen_worst_real"]


class OutsideEllipsoidWarning(UserWarning):
    """An initial state lies outside the guaranteed ellipsoid ``x^T R x <= c_max``."""


def error_model(a2: float, a3: float, b: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Regulation model ``(A, B)`` of the third-order error dynamics (docs/equations.md §4.1, §5.1).

    ``e1' = e2, e2' = e3, e3' = -a2 e2 - a3 e3 - b v`` once the feedforward
    ``u_ff = z / b`` has cancelled ``z = a2 r' + a3 r'' + r'''``, so
    ``A = [[0, 1, 0], [0, 0, 1], [0, -a2, -a3]]`` and ``B = [0, 0, -b]``.

    Examples
    --------
    >>> A, B = error_model(4.0, 2.0, 3.0)
    >>> A.tolist(), B.tolist()
    ([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -4.0, -2.0]], [0.0, 0.0, -3.0])
    """
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -float(a2), -float(a3)]])
    B = np.array([0.0, 0.0, -float(b)])
    return A, B


def _vector(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size != n:
        raise ValueError(f"{name}: must have {n} elements (got {arr.size})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite (got {arr.tolist()})")
    return arr


def _unit_interval(name: str, value: float) -> float:
    value = check_positive(name, value)
    if not value < 1.0:
        raise ValueError(f"{name}: must be in (0, 1) (got {value!r})")
    return value


@dataclass(frozen=True)
class DSVSCDesign:
    """A checked DSVSC design (the result of :func:`design_dsvsc`).

    Attributes
    ----------
    A, B : ndarray
        Regulation model, shapes (n, n) and (n,).
    k, l : ndarray
        Gain vectors of ``v = -(k + p l)^T x``, shape (n,).
    Q, R : ndarray
        Symmetric positive definite, ``A0^T R + R A0 = -Q``.
    q, P, u0, mu, mu0 : float
        Selection weight, ``|p|`` bound, actuator limit [V], anti-windup width
        and inner value of ``r`` (see ``docs/dsvsc.md``).
    A0 : ndarray
        ``A - B k^T``.
    poles : ndarray
        Eigenvalues of ``A0`` (all with negative real part).
    c_max : float
        Level of the guaranteed ellipsoid ``x^T R x <= c_max``: the largest level on
        which ``|k^T x| <= ub = u0 / (1 + mu)``, the bound the law enforces.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    k: NDArray[np.float64]
    l: NDArray[np.float64]
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    q: float
    P: float
    u0: float
    mu: float
    mu0: float
    A0: NDArray[np.float64] = field(repr=False)
    poles: NDArray[np.complex128] = field(repr=False)
    c_max: float = 0.0

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def ub(self) -> float:
        """The tightened limit ``u0 / (1 + mu)`` the selection strategy keeps ``|u|`` within."""
        return self.u0 / (1.0 + self.mu)

    def hurwitz_interval(self) -> tuple[float, float]:
        """``(p_lo, p_hi)``: the open interval of ``p`` around 0 with ``A - B (k + p l)^T`` Hurwitz."""
        return frozen_hurwitz_interval(self.A, self.B, self.k, self.l)

    @property
    def RB(self) -> NDArray[np.float64]:
        """``R B``, so that ``x^T R B l^T x = (RB . x)(l . x)``."""
        return self.R @ self.B

    def V(self, x: ArrayLike, p: float = 0.0) -> float:
        """Lyapunov function ``x^T R x + q p^2`` (paper Eq. 30)."""
        x = _vector("x", x, self.n)
        return float(x @ self.R @ x + self.q * float(p) ** 2)

    def level(self, x: ArrayLike, p: float = 0.0) -> float:
        """``V(x, p) / c_max``: at most 1 inside the guaranteed ellipsoid."""
        return self.V(x, p) / self.c_max

    def contains(self, x: ArrayLike, p: float = 0.0) -> bool:
        """Whether ``(x, p)`` lies in the guaranteed region ``V(x, p) <= c_max``."""
        return self.V(x, p) <= self.c_max

    def max_scale(self, direction: ArrayLike) -> float:
        """Largest ``s`` with ``s * direction`` inside the ellipsoid (p = 0).

        For a step of height ``h`` [m] from rest the initial error state is
        ``Kf h [1, 0, 0]``, so ``max_scale([Kf, 0, 0])`` is the largest
        guaranteed step in metres.
        """
        d = _vector("direction", direction, self.n)
        dRd = float(d @ self.R @ d)
        if dRd <= 0.0:
            raise ValueError("direction: must be non-zero")
        return math.sqrt(self.c_max / dRd)

    def check(self, x0: ArrayLike, p0: float = 0.0, *, what: str = "initial state") -> bool:
        """``contains(x0, p0)``; warns with :class:`OutsideEllipsoidWarning` if not."""
        inside = self.contains(x0, p0)
        if not inside:
            warnings.warn(
                f"{what}: V = {self.V(x0, p0):.6g} exceeds c_max = {self.c_max:.6g} "
                f"(level {self.level(x0, p0):.3g}): outside the guaranteed ellipsoid, "
                "the actuator limit may be reached",
                OutsideEllipsoidWarning,
                stacklevel=2,
            )
        return inside


def design_dsvsc(
    A: ArrayLike,
    B: ArrayLike,
    k: ArrayLike,
    l: ArrayLike,
    Q: ArrayLike,
    q: float,
    P: float,
    u0: float,
    mu: float,
    mu0: float,
    *,
    x0: ArrayLike | None = None,
) -> DSVSCDesign:
    """Check and complete a DSVSC design (docs/equations.md §5, paper Eqs. 26-40).

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix of the regulation model ``x' = A x + B v``.
    B : array_like, shape (n,) or (n, 1)
        Input vector.
    k : array_like, shape (n,)
        Base gain; ``A0 = A - B k^T`` must be Hurwitz.
    l : array_like, shape (n,)
        Gain direction scaled by the selection parameter ``p``.
    Q : array_like, shape (n, n) or (n,)
        Symmetric positive definite weight of ``A0^T R + R A0 = -Q``
        (a vector is taken as its diagonal).
    q : float
        Weight of ``p`` in ``V = x^T R x + q p^2``, > 0.
    P : float
        Bound ``|p| <= P`` (paper Eq. 36), > 0.
    u0 : float
        Actuator limit ``|u| <= u0`` [V], > 0.
    mu : float
        Relative width of the anti-windup region of ``r``, in (0, 1).
    mu0 : float
        Value of ``r`` inside ``(alpha, beta)``, in (0, 1).
    x0 : array_like, optional
        An initial error state to check; outside the guaranteed ellipsoid it
        raises an :class:`OutsideEllipsoidWarning` (not an error).

    Returns
    -------
    DSVSCDesign

    Raises
    ------
    ValueError
        Naming the violated condition: shapes, non-finite entries, ``q``,
        ``P``, ``u0`` not > 0, ``mu``/``mu0`` not in (0, 1), ``Q`` not symmetric
        positive definite, ``A - B k^T`` not Hurwitz, ``R`` not positive definite.
    """
    A = np.asarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ValueError(f"A: must be a square matrix (got shape {A.shape})")
    if not np.all(np.isfinite(A)):
        raise ValueError("A: must be finite")
    n = A.shape[0]
    B = _vector("B", B, n)
    k = _vector("k", k, n)
    l = _vector("l", l, n)
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim == 1:
        Q = np.diag(_vector("Q", Q, n))
    if Q.shape != (n, n):
        raise ValueError(f"Q: must be {n}x{n} or a vector of {n} diagonal entries (got shape {Q.shape})")
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q: must be finite")
    if not np.allclose(Q, Q.T, rtol=1e-12, atol=0.0):
        raise ValueError("Q: not symmetric")
    try:
        cho_factor(Q)
    except LinAlgError:
        raise ValueError("Q: not positive definite") from None
    q = check_positive("q", q)
    P = check_positive("P", P)
    u0 = check_positive("u0", u0)
    mu = _unit_interval("mu", mu)
    mu0 = _unit_interval("mu0", mu0)

    A0 = A - np.outer(B, k)                                           # paper Eq. 27
    poles = np.linalg.eigvals(A0)
    worst = poles[np.argmax(poles.real)]
    if not worst.real < 0.0:
        raise ValueError(
            f"k: A - B k^T is not Hurwitz (eigenvalue {_fmt(worst)} has real part >= 0)"
        )
    R = solve_continuous_lyapunov(A0.T, -Q)                           # A0^T R + R A0 = -Q
    R = 0.5 * (R + R.T)
    if not np.all(np.isfinite(R)):
        raise ValueError("R: the Lyapunov equation has no finite solution (k: A0 ill-conditioned)")
    try:
        cR = cho_factor(R)
    except LinAlgError:
        raise ValueError(
            f"R: not positive definite (smallest eigenvalue {np.linalg.eigvalsh(R)[0]:.3g}); "
            "k: A0 = A - B k^T is too ill-conditioned"
        ) from None
    kRk = float(k @ cho_solve(cR, k))
    ub = u0 / (1.0 + mu)                                              # the law's tightened limit
    c_max = math.inf if kRk <= 0.0 else ub * ub / kRk                 # docs/dsvsc.md §2
    design = DSVSCDesign(
        A=A, B=B, k=k, l=l, Q=Q, R=R, q=q, P=P, u0=u0, mu=mu, mu0=mu0, A0=A0, poles=poles,
        c_max=c_max,
    )
    if x0 is not None:
        design.check(x0)
    return design


def _fmt(z: complex) -> str:
    if abs(z.imag) <= 1e-12 * max(1.0, abs(z.real)):
        return f"{z.real:.5g}"
    return f"{z.real:.5g}{z.imag:+.5g}j"


def frozen_hurwitz_interval(A: ArrayLike, B: ArrayLike, k: ArrayLike, l: ArrayLike) -> tuple[float, float]:
    """The interval ``(p_lo, p_hi)`` around ``p = 0`` on which ``A - B (k + p l)^T`` is Hurwitz (3 states).

    The characteristic polynomial of the frozen law is ``s^3 + a(p) s^2 + b(p) s + c(p)``
    with coefficients affine in ``p`` (``B`` has rank one); Routh-Hurwitz asks
    ``a > 0``, ``c > 0`` and ``a b - c > 0`` (a quadratic in ``p``). The interval is the
    connected set of ``p`` containing 0 where all three hold (``-inf`` / ``inf`` when
    unbounded); ``A - B k^T`` must be Hurwitz (``p = 0`` inside).

    Examples
    --------
    >>> A, B = error_model(1.0, 1.0, 1.0)
    >>> lo, hi = frozen_hurwitz_interval(A, B, [-1.0, -1.0, -1.0], [-1.0, 0.0, 0.0])
    >>> round(lo, 6), round(hi, 6)
    (-1.0, 3.0)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1)
    k = np.asarray(k, dtype=float).reshape(-1)
    l = np.asarray(l, dtype=float).reshape(-1)
    if A.shape != (3, 3):
        raise ValueError(f"A: frozen_hurwitz_interval needs a 3x3 model (got shape {A.shape})")
    # det(sI - A + B g^T) = det(sI - A) + g^T adj(sI - A) B with (Faddeev-LeVerrier, 3x3)
    # det(sI - A) = s^3 - t s^2 + m s - d and adj(sI - A) = s^2 I + s (A - t I) + (A^2 - t A + m I):
    # the coefficients are affine in g = k + p l, written out so that an entry of l that moves no
    # coefficient gives an exact 0 (np.poly's eigenvalue round-off made a spurious far root of
    # a b - c, a finite p_hi of ~1e14 where the interval is unbounded)
    t = A[0, 0] + A[1, 1] + A[2, 2]
    m = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0] + A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
         + A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
    d = float(np.linalg.det(A))
    v = (B, A @ B - t * B, A @ (A @ B) - t * (A @ B) + m * B)
    a = (-t + float(k @ v[0]), float(l @ v[0]))   # s^2
    b = (m + float(k @ v[1]), float(l @ v[1]))    # s^1
    c = (-d + float(k @ v[2]), float(l @ v[2]))   # s^0
    # a b - c = q0 + q1 p + q2 p^2
    q = (a[0] * b[0] - c[0], a[0] * b[1] + a[1] * b[0] - c[1], a[1] * b[1])
    lo, hi = -math.inf, math.inf
    for v0, v1 in (a, c):
        if v0 <= 0.0:
            raise ValueError("k: A - B k^T is not Hurwitz")
        if v1 > 0.0:
            lo = max(lo, -v0 / v1)
        elif v1 < 0.0:
            hi = min(hi, -v0 / v1)
    if q[0] <= 0.0:
        raise ValueError("k: A - B k^T is not Hurwitz")
    roots = np.roots([q[2], q[1], q[0]]) if abs(q[2]) > 0.0 else (np.array([-q[0] / q[1]]) if q[1] else [])
    for root in np.atleast_1d(roots):
        if abs(root.imag) > 1e-12 * max(1.0, abs(root.real)):
            continue
        r = float(root.real)
        if r > 0.0:
            hi = min(hi, r)
        elif r < 0.0:
            lo = max(lo, r)
    return float(lo), float(hi)


def frozen_worst_real(A: ArrayLike, B: ArrayLike, k: ArrayLike, l: ArrayLike, p_min: float, p_max: float,
                      n: int = 201) -> tuple[float, float]:
    """``(max real part, p at which)`` of the eigenvalues of ``A - B (k + p l)^T`` over ``[p_min, p_max]``.

    A grid of ``n`` points plus both ends; the report's "worst frozen-law eigenvalue".
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1)
    k = np.asarray(k, dtype=float).reshape(-1)
    l = np.asarray(l, dtype=float).reshape(-1)
    worst, where = -math.inf, float(p_min)
    for p in np.unique(np.concatenate([np.linspace(p_min, p_max, n), [p_min, p_max, 0.0 if p_min <= 0.0 <= p_max
                                                                        else p_min]])):
        re = float(np.max(np.linalg.eigvals(A - np.outer(B, k + p * l)).real))
        if re > worst:
            worst, where = re, float(p)
    return worst, where
