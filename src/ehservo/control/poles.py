"""Pole placement on the DSVSC error model, and the DSVSC's pole-parametrised search space.

:func:`place` is the one pole-placement routine of ehservo (``DSVSC.gains_from_poles``
and the tuning of the DSVSC both use it): Ackermann's formula
(``control.acker``), single input. It agrees with ``scipy.signal.place_poles``
to about 3e-12 relative on the search box below (2000 random placements), is
5x cheaper, and is the routine that produced the shipped tuned gains
(``ehservo/study/data/tuned.toml``), so a ``--retune`` reruns exactly that.

The DSVSC is tuned by closed-loop poles rather than raw gains (``docs/tuning.md``):
``k`` places ``-lam`` and the hydraulic pair ``omega_h (-zeta +/- j sqrt(1 - zeta^2))``
(:func:`hydraulic_poles`) on the error model, ``l = k_fast - k`` with ``k_fast``
placing ``lam_fast``, ``zeta_fast`` (so ``p = 1`` is the fast law); ``Q = diag(1, Q2, Q3)``.
Every candidate is Hurwitz by construction. :data:`DSVSC_SPACE` is what the
:class:`~ehservo.control.dsvsc.DSVSC` class declares as its ``search_space``.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehservo.control.dsvsc_design import error_model
from ehservo.control.space import Parameter, SearchSpace
from ehservo.model.parameters import SystemParameters

__all__ = ["place", "hydraulic_poles", "DSVSC_PARAMETERS", "DSVSC_GAIN_NAMES", "dsvsc_gains", "dsvsc_point",
           "DSVSC_SPACE"]


def place(A: ArrayLike, B: ArrayLike, poles: Sequence[complex]) -> NDArray[np.float64]:
    """``k`` with ``eig(A - B k^T) = poles`` (single input, Ackermann's formula).

    Raises ``ValueError`` unless ``poles`` are ``len(B)`` finite values with
    negative real parts.

    Examples
    --------
    >>> A = np.array([[0.0, 1.0], [0.0, 0.0]]); B = np.array([0.0, 1.0])
    >>> k = place(A, B, [-1.0, -2.0])
    >>> np.sort(np.linalg.eigvals(A - np.outer(B, k)).real).round(12).tolist()
    [-2.0, -1.0]
    """
    import control

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1)
    poles = np.asarray(poles, dtype=np.complex128)
    if poles.size != B.size or not np.all(np.isfinite(poles)):
        raise ValueError(f"poles: need {B.size} finite values (got {poles.tolist()})")
    if np.any(poles.real >= 0.0):
        raise ValueError(f"poles: must have negative real parts (got {poles.tolist()})")
    return np.asarray(control.acker(A, B[:, None], poles), dtype=float).reshape(-1)


def hydraulic_poles(lam: float, zeta: float, model: SystemParameters) -> list[complex]:
    """``[-lam, omega_h (-zeta +/- j sqrt(1 - zeta^2))]``: a real pole plus a damped hydraulic pair."""
    w = model.omega_h
    s = math.sqrt(1.0 - zeta * zeta)
    return [complex(-lam), complex(-zeta * w, s * w), complex(-zeta * w, -s * w)]


#: The DSVSC search space (module docstring).
DSVSC_PARAMETERS: tuple[Parameter, ...] = (   # boxes wide enough that no tuned value sits on a bound
    Parameter("lam", 0.01, 2000.0),               # real base pole -lam [1/s]
    Parameter("zeta", 0.001, 0.999, "linear"),    # damping of the base hydraulic pair
    Parameter("lam_fast", 0.01, 5000.0),          # real pole of the p = 1 law [1/s]
    Parameter("zeta_fast", 0.001, 0.999, "linear"),  # damping of its hydraulic pair
    Parameter("Q2", 1e-9, 1e7),                   # Q = diag(1, Q2, Q3)
    Parameter("Q3", 1e-14, 1.0),
    Parameter("q", 1e-6, 1e5),                    # weight of p in V
    Parameter("mu", 0.001, 0.99),                 # anti-windup width of r
    Parameter("mu0", 0.001, 0.999),               # r inside (alpha, beta)
    Parameter("P", 0.01, 1e3),                    # |p| <= P
)

#: DSVSC gains that pass through the pole parametrisation unchanged (and may be fixed)
DSVSC_GAIN_NAMES: tuple[str, ...] = ("Q1", "Q2", "Q3", "q", "mu", "mu0", "P")


def dsvsc_gains(model: SystemParameters, point: Mapping[str, float]) -> dict[str, float]:
    """DSVSC gains of a point of :data:`DSVSC_PARAMETERS` (plus any of :data:`DSVSC_GAIN_NAMES`)."""
    A, B = error_model(model.a2, model.a3, model.b)
    k = place(A, B, hydraulic_poles(point["lam"], point["zeta"], model))
    k_fast = place(A, B, hydraulic_poles(point["lam_fast"], point["zeta_fast"], model))
    l = k_fast - k  # p = 1 gives the fast law, p = 0 the base law
    gains = {f"k{i + 1}": float(k[i]) for i in range(3)}
    gains.update({f"l{i + 1}": float(l[i]) for i in range(3)})
    gains["Q1"] = 1.0
    gains.update({name: float(point[name]) for name in DSVSC_GAIN_NAMES if name in point})
    return gains


def dsvsc_point(controller: Any, model: SystemParameters | None = None) -> dict[str, float]:
    """The point of :data:`DSVSC_PARAMETERS` of a DSVSC (inverse of :func:`dsvsc_gains`).

    The closed-loop poles of ``A - B k^T`` and ``A - B (k + l)^T`` on the error
    model (numpy eigenvalues) give ``lam``, ``zeta``, ``lam_fast``, ``zeta_fast``;
    the other entries are copied. Raises ``ValueError`` if the controller is not
    of that form (poles other than one real pole and a pair of modulus
    ``omega_h``, or ``Q1 != 1``). Used to check that the hand-set default lies in
    the search box, so that "tuned beats default" compares like with like.

    Examples
    --------
    >>> from ehservo.control import DSVSC
    >>> pt = dsvsc_point(DSVSC())
    >>> sorted(pt) == sorted(p.name for p in DSVSC_PARAMETERS)
    True
    """
    model = model if model is not None else SystemParameters()
    if controller.Q1 != 1.0:
        raise ValueError(f"Q1: the DSVSC problem normalises Q1 = 1 (got {controller.Q1!r})")
    A, B = error_model(model.a2, model.a3, model.b)
    out: dict[str, float] = {}
    for suffix, gain in (("", controller.k), ("_fast", controller.k + controller.l)):
        poles = np.linalg.eigvals(A - np.outer(B, gain))
        real = poles[np.abs(poles.imag) <= 1e-9 * np.abs(poles)]
        pair = poles[poles.imag > 1e-9 * np.abs(poles)]
        if real.size != 1 or pair.size != 1 or not math.isclose(abs(pair[0]), model.omega_h, rel_tol=1e-6):
            raise ValueError(f"k{suffix and ' + l'}: poles {np.round(poles, 6).tolist()} are not "
                             f"-lam and omega_h (-zeta +/- j sqrt(1 - zeta^2))")
        out[f"lam{suffix}"] = float(-real[0].real)
        out[f"zeta{suffix}"] = float(-pair[0].real / abs(pair[0]))
    for name in ("Q2", "Q3", "q", "mu", "mu0", "P"):
        out[name] = float(getattr(controller, name))
    return out


#: the search space the DSVSC declares (``DSVSC.search_space``)
DSVSC_SPACE = SearchSpace(DSVSC_PARAMETERS, to_gains=dsvsc_gains, fixable=DSVSC_GAIN_NAMES)
