"""State sources for the controllers: where ``[y, y', y'']`` comes from.

The SMC and the DSVSC need the output and its first two derivatives. In a
simulation study the plant's true state can be used (``FullState``); on the
bench only the position is measured and the derivatives must be estimated
(paper section 3.3, spec section 8).

Every estimator has two compiled calls per controller period::

    update(ep, es, y_meas, ts, xh)   # before the controller: write [y, y', y''] to xh
    predict(ep, es, u, ts)           # after it: account for the applied command u

``FiniteDifference`` is the simple fallback: backward differences of the
measured voltage. It amplifies noise and quantisation by 1/ts per derivative
and lags by ts/2 per order, so it is only for noise-free studies.

``Observer`` is a steady-state Kalman filter on the nominal linear model
(third order by default, or fifth order with the valve), designed with
``control.dlqe``; it uses the applied command. ``Levant`` is Levant's robust
exact differentiator of second order, model-free. On the virtual bench
(``ehservo.model.bench``) the default is ``Observer()``; docs/bench.md compares
them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Mapping

import numpy as np
from numba import njit

from ehservo.core.checks import check_positive
from ehservo.model.parameters import SystemParameters

__all__ = [
    "Estimator",
    "FullState",
    "FiniteDifference",
    "ESTIMATORS",
    "make_estimator",
    "EST_FULL",
    "EST_FD",
    "fd_update",
    "Observer",
    "Levant",
    "EST_OBSERVER",
    "EST_LEVANT",
    "observer_update",
    "observer_predict",
    "levant_update",
]

EST_FULL = 0
EST_FD = 1
EST_OBSERVER = 2
EST_LEVANT = 3


@dataclass(frozen=True)
class Estimator:
    """Base class of state sources."""

    name: ClassVar[str] = "estimator"
    code: ClassVar[int] = -1
    n_state: ClassVar[int] = 0
    #: names of the estimator's logged signals (its estimate, if not the true state)
    logs_estimate: ClassVar[bool] = True

    def pack(self, model: SystemParameters, ts: float) -> np.ndarray:
        """Parameter array for the compiled calls."""
        return np.zeros(1)

    def initial_state(self) -> np.ndarray:
        """Initial estimator state."""
        return np.zeros(max(self.n_state, 1))

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": name, "options": {...}}``."""
        return {"kind": self.name, "options": asdict(self)}


@dataclass(frozen=True)
class FullState(Estimator):
    """The plant's true ``Kf [x_pos, x_vel, x_acc]`` (simulation studies only).

    It bypasses the measurement path: sensor noise and ADC quantisation of a
    non-ideal ``Daq`` then show only in the logged ``y_meas``.
    """

    name: ClassVar[str] = "full"
    code: ClassVar[int] = EST_FULL
    logs_estimate: ClassVar[bool] = False


@dataclass(frozen=True)
class FiniteDifference(Estimator):
    """Backward differences of the measured output (a fallback; see module doc).

    ``es = [y_prev, y'_prev, started]``.
    """

    name: ClassVar[str] = "fd"
    code: ClassVar[int] = EST_FD
    n_state: ClassVar[int] = 3


@njit(cache=True)
def fd_update(ep, es, y, ts, xh):
    """Backward-difference estimate of ``[y, y', y'']``."""
    if es[2] == 0.0:
        es[0] = y
        es[1] = 0.0
        es[2] = 1.0
    v = (y - es[0]) / ts
    a = (v - es[1]) / ts
    xh[0] = y
    xh[1] = v
    xh[2] = a
    es[0] = y
    es[1] = v


@dataclass(frozen=True)
class Observer(Estimator):
    """Steady-state Kalman filter on the nominal linear model (spec section 3).

    The model is the third-order plant (``order=3``, default: the paper's
    design model) or the fifth-order one with the servo valve (``order=5``),
    built from the nominal ``model`` parameters, ZOH-discretised at the
    controller period ``ts`` (``LinearPlant.discretize``, i.e.
    ``scipy.signal.cont2discrete``) and scaled to volts for the mechanical
    states (``y = Kf x_pos`` ...; valve states stay in A, A/s)::

        x[k+1] = Ad x[k] + Bd (u[k] + w[k]),   y_meas[k] = y[k] + v[k],   y = x[0]

    The model error (friction, load, mismatch) is lumped into a white input
    disturbance ``w`` of standard deviation ``input_noise_rms`` [V]; ``v`` is
    the measurement error (sensor noise plus quantisation) of
    ``measurement_noise_rms`` [V]. The gain comes from ``control.dlqe`` (the
    discrete algebraic Riccati equation); the filter runs in "current" form, so
    the estimate handed to the controller already uses the sample just
    measured::

        update:   x_f = x_p + M (y_meas - y_p),   M = P C^T / (C P C^T + R)
        predict:  x_p = Ad x_f + Bd u_applied     (the command after DAC and delay)

    ``P`` is the prior covariance of the Riccati equation, and ``Ad M`` is
    python-control's predictor gain ``L``. The controller gets
    ``[y, y', y''] = x_f[0:3]``.

    Parameters
    ----------
    order : {3, 5}
        Model order. 5 includes the valve dynamics, which the bench has: its
        estimates of y' and y'' are closer to the true ones after fast command
        changes, but the sliding mode controllers, designed on the third-order
        model, chatter with it on the bench as they do with the true state
        (docs/bench.md); 3 (default) works with them.
    input_noise_rms : float
        Standard deviation of the input disturbance [V], > 0; larger values
        give a faster, noisier observer. Default 0.03 V (tuned on the bench
        with 12-bit converters and the sliding mode controllers, docs/bench.md).
    measurement_noise_rms : float
        Standard deviation of the measurement error [V], > 0. Default
        2.5e-3 V: one 12-bit step (2.44 mV) of noise plus quantisation.

    Examples
    --------
    >>> from ehservo.model.parameters import SystemParameters
    >>> m, l, poles = Observer().gains(SystemParameters(), 1e-3)
    >>> m.shape, bool(np.all(np.abs(poles) < 1.0))
    ((3,), True)
    """

    order: int = 3
    input_noise_rms: float = 0.03
    measurement_noise_rms: float = 2.5e-3

    name: ClassVar[str] = "observer"
    code: ClassVar[int] = EST_OBSERVER
    #: ``es = [started, x_p (n), x_f (n)]`` for n <= 5
    n_state: ClassVar[int] = 11

    def __post_init__(self) -> None:
        if isinstance(self.order, bool) or self.order not in (3, 5):
            raise ValueError(f"order: must be 3 or 5 (got {self.order!r})")
        object.__setattr__(self, "order", int(self.order))
        for name in ("input_noise_rms", "measurement_noise_rms"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))

    def _design(self, model: SystemParameters, ts: float):
        if not isinstance(model, SystemParameters):
            raise ValueError(f"model: must be SystemParameters (got {type(model).__name__})")
        return _kalman_design(model, float(ts), self.order, self.input_noise_rms, self.measurement_noise_rms)

    def model_matrices(self, model: SystemParameters, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Ad, Bd, C)`` of the volt-scaled discrete model at period ``ts``."""
        ad, bd, _, _, _ = self._design(model, ts)
        c = np.zeros((1, self.order))
        c[0, 0] = 1.0
        return np.array(ad), np.array(bd), c

    def gains(self, model: SystemParameters, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, L, poles)``: filter gain, predictor gain ``Ad M``, poles of ``Ad - L C``."""
        _, _, m, lp, poles = self._design(model, ts)
        return np.array(m), np.array(lp), np.array(poles)

    def pack(self, model: SystemParameters, ts: float) -> np.ndarray:
        """``[n, Ad (row-major, n*n), Bd (n), M (n)]``."""
        ad, bd, m, _, _ = self._design(model, ts)
        return np.concatenate(([float(self.order)], np.ravel(ad), bd, m))


@functools.lru_cache(maxsize=64)
def _kalman_design(model: SystemParameters, ts: float, order: int, q_rms: float, r_rms: float):
    """ZOH model and steady-state Kalman gains (cached: tuning repeats the same design).

    Returns tuples ``(Ad, Bd, M, L, poles)`` so the cached values cannot be mutated.
    """
    import control

    from ehservo.model.linear import Linear3Plant, Linear5Plant

    plant = Linear3Plant(model) if order == 3 else Linear5Plant(model)
    ad, bd = plant.discretize(ts)  # spec 3, exact ZOH; SI states, input u [V]
    # volt scale for the mechanical states: x_v = T x_SI, T = diag(Kf, Kf, Kf, 1, 1)
    t = np.ones(order)
    t[:3] = model.Kf
    ad = ad * t[:, None] / t[None, :]
    bd = bd * t
    c = np.zeros((1, order))
    c[0, 0] = 1.0
    q = q_rms**2 * np.outer(bd, bd)  # input disturbance w enters like u
    q = 0.5 * (q + q.T)  # exactly symmetric (control.dare checks it)
    r = np.array([[r_rms**2]])
    lp, p, poles = control.dlqe(ad, np.eye(order), c, q, r)  # DARE; predictor gain L
    m = (p @ c.T) / (c @ p @ c.T + r)[0, 0]  # filter ("current") gain from the prior P
    return (tuple(map(tuple, ad)), tuple(bd), tuple(m[:, 0]), tuple(np.asarray(lp)[:, 0]),
            tuple(np.asarray(poles)))


@njit(cache=True)
def observer_update(ep, es, y, ts, xh):
    """Measurement update ``x_f = x_p + M (y - y_p)``; writes ``x_f[0:3]`` to ``xh``."""
    n = int(ep[0])
    m0 = 1 + n * n + n
    if es[0] == 0.0:  # first sample: start at rest at the measured output
        es[0] = 1.0
        es[1] = y
        for i in range(1, n):
            es[1 + i] = 0.0
    innov = y - es[1]
    for i in range(n):
        es[1 + n + i] = es[1 + i] + ep[m0 + i] * innov
    for i in range(3):
        xh[i] = es[1 + n + i]


@njit(cache=True)
def observer_predict(ep, es, u, ts):
    """Time update ``x_p = Ad x_f + Bd u`` with the applied command ``u``."""
    n = int(ep[0])
    b0 = 1 + n * n
    for i in range(n):
        acc = ep[b0 + i] * u
        row = 1 + i * n
        for j in range(n):
            acc += ep[row + j] * es[1 + n + j]
        if abs(acc) < 1e-150:  # no subnormal numbers (10-100x slower) while the error decays
            acc = 0.0
        es[1 + i] = acc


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
    code: ClassVar[int] = EST_LEVANT
    n_state: ClassVar[int] = 4

    def __post_init__(self) -> None:
        for name in ("lipschitz", "lambda0", "lambda1", "lambda2"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))

    def pack(self, model: SystemParameters, ts: float) -> np.ndarray:
        """``[lambda2 L^(1/3), lambda1 L^(1/2), lambda0 L]``."""
        lip = self.lipschitz
        return np.array([self.lambda2 * lip ** (1.0 / 3.0), self.lambda1 * lip**0.5, self.lambda0 * lip])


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
    v0 = z1 - ep[0] * abs(e0) ** (2.0 / 3.0) * np.sign(e0)
    e1 = z1 - v0
    v1 = z2 - ep[1] * math.sqrt(abs(e1)) * np.sign(e1)
    es[0] = z0 + ts * v0 + 0.5 * ts * ts * z2
    es[1] = z1 + ts * v1
    es[2] = z2 - ts * ep[2] * np.sign(z2 - v1)


#: estimator name -> class
ESTIMATORS: dict[str, type[Estimator]] = {
    FullState.name: FullState,
    FiniteDifference.name: FiniteDifference,
    Observer.name: Observer,
    Levant.name: Levant,
}


def make_estimator(name: str, options: Mapping[str, Any] | None = None) -> Estimator:
    """Build an estimator by name (``"full"``, ``"fd"``, ...)."""
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise ValueError(
            f"estimator: unknown estimator {name!r}; known: {', '.join(sorted(ESTIMATORS))}"
        ) from None
    return cls(**dict(options or {}))
