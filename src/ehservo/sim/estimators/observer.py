"""Steady-state Kalman filter on the nominal linear model (the bench's default state source)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ehservo.core.checks import check_positive
from ehservo.core.layout import Layout
from ehservo.model.parameters import SystemParameters
from ehservo.sim.estimators.base import Estimator

__all__ = ["Observer", "observer_update", "observer_predict"]


@dataclass(frozen=True)
class Observer(Estimator):
    """Steady-state Kalman filter on the nominal linear model (docs/equations.md §8.7).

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
    layout: ClassVar[Layout] = Layout("order", ("model", None))
    update_kernel: ClassVar[str] = "observer_update"
    predict_kernel: ClassVar[str] = "observer_predict"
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

    def packed(self, model: SystemParameters, ts: float) -> dict[str, object]:
        """The order ``n`` and the model ``[Ad (row-major, n*n), Bd (n), M (n)]``."""
        ad, bd, m, _, _ = self._design(model, ts)
        return {"order": float(self.order), "model": np.concatenate((np.ravel(ad), bd, m))}


@functools.lru_cache(maxsize=64)
def _kalman_design(model: SystemParameters, ts: float, order: int, q_rms: float, r_rms: float):
    """ZOH model and steady-state Kalman gains (cached: tuning repeats the same design).

    Returns tuples ``(Ad, Bd, M, L, poles)`` so the cached values cannot be mutated.
    """
    from ehservo.model.linear import Linear3Plant, Linear5Plant

    plant = Linear3Plant(model) if order == 3 else Linear5Plant(model)
    ad, bd = plant.discretize(ts)  # docs/equations.md §3.4, exact ZOH; SI states, input u [V]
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
    lp, p, poles = _dlqe(ad, c, q, r)  # DARE; predictor gain L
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


def _dlqe(ad: np.ndarray, c: np.ndarray, q: np.ndarray, r: np.ndarray):
    """``(L, P, poles)`` of the steady-state discrete Kalman predictor (noise input matrix I).

    What ``control.dlqe(ad, I, c, q, r)`` returns without slycot (the DARE of the dual
    problem, solved by ``scipy.linalg.solve_discrete_are``), written with scipy directly:
    importing python-control costs 0.7-1.2 s (it loads matplotlib's pyplot), more than
    the whole simulation of ``ehservo reproduce``. Bitwise equal to ``control.dlqe``
    (tests/test_estimators.py).
    """
    from scipy.linalg import eigvals, solve, solve_discrete_are

    a = np.array(ad.T, ndmin=2, dtype=float)
    b = np.array(c.T, ndmin=2, dtype=float)
    q = np.array(q, ndmin=2, dtype=float)
    r = np.array(r, ndmin=2, dtype=float)
    p = solve_discrete_are(a, b, q, r)
    gain = solve(b.T @ p @ b + r, b.T @ p @ a)
    return gain.T, p, eigvals(a - b @ gain)
