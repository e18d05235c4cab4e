"""Linear plant models of the valve-controlled cylinder (docs/equations.md §3).

Two models, both driven by the controller output ``u`` [V] (servo amplifier
input) and both with physical states in SI:

``Linear3Plant`` (third order, servo valve taken as proportional, the paper's
design model)::

    Uf(s)/u(s) = Kv / ( s (s^2/omega_h^2 + 2 xi_h s/omega_h + 1) )        (docs/equations.md §3.2)
    states  x = [x_pos, x_vel, x_acc]           (m, m/s, m/s^2)
    x_pos''' = -a2 x_pos' - a3 x_pos'' + (b / Kf) u

``Linear5Plant`` (fifth order): the same, driven through the second-order servo
valve ``1/(s^2/omega_sv^2 + 2 xi_sv s/omega_sv + 1)``::

    states  x = [x_pos, x_vel, x_acc, i_valve, di_valve]   (m, m/s, m/s^2, A, A/s)
    i_valve'' = omega_sv^2 (Ka u - i_valve) - 2 xi_sv omega_sv i_valve'
    x_pos'''  = -a2 x_pos' - a3 x_pos'' + omega_h^2 Ksv i_valve / Ap

``i_valve`` is the valve's flow-equivalent current (its flow is ``Ksv i_valve``);
in steady state it equals the amplifier current ``Ka u``. The feedback voltage is
``Uf = Kf x_pos``, so ``b / Kf = Ka Ksv omega_h^2 / Ap`` and the volt-scaled
state ``[y, y', y'']`` is ``Kf`` times ``[x_pos, x_vel, x_acc]``.

Inside the compiled simulation loop a linear plant is advanced exactly over one
controller period by its zero-order-hold discretisation ``x+ = Ad x + Bd u``.

Examples
--------
>>> from ehservo.model.parameters import SystemParameters
>>> plant = Linear3Plant(SystemParameters())
>>> sys = plant.to_control()
>>> sys.nstates, sys.ninputs, sys.noutputs
(3, 1, 1)
>>> sorted(round(float(abs(z)), 2) for z in sys.poles())
[0.0, 748.33, 748.33]
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from numba import njit
from scipy.signal import cont2discrete

from ehservo.core.layout import Layout
from ehservo.model.base import Plant
from ehservo.model.parameters import SystemParameters

__all__ = [
    "LinearPlant",
    "Linear3Plant",
    "Linear5Plant",
    "linear3_state",
    "linear3_step",
    "linear5_state",
    "linear5_step",
    "linear_mech",
    "lti_step",
]



@dataclass(frozen=True)
class LinearPlant(Plant):
    """A linear time-invariant plant ``x' = A x + B u``, output ``Uf = Kf x_pos``."""

    layout: ClassVar[Layout] = Layout("n", ("AdBd", None))
    mech_kernel: ClassVar[str] = "linear_mech"

    @property
    def A(self) -> np.ndarray:  # pragma: no cover - abstract
        """State matrix."""
        raise NotImplementedError

    @property
    def B(self) -> np.ndarray:  # pragma: no cover - abstract
        """Input matrix, shape (n, 1)."""
        raise NotImplementedError

    def C(self, output: Literal["feedback", "position"] = "feedback") -> np.ndarray:
        """Output matrix: ``Uf = Kf x_pos`` [V] (``"feedback"``) or ``x_pos`` [m]."""
        c = np.zeros((1, self.n_states))
        if output == "feedback":
            c[0, 0] = self.params.Kf
        elif output == "position":
            c[0, 0] = 1.0
        else:
            raise ValueError(f"output: must be 'feedback' or 'position' (got {output!r})")
        return c

    def to_control(self, output: Literal["feedback", "position"] = "feedback"):
        """The plant as a ``control.StateSpace`` (input u [V]).

        Parameters
        ----------
        output : {"feedback", "position"}
            ``"feedback"`` (default) gives ``Uf(s)/u(s)`` of docs/equations.md §3.2 in V/V;
            ``"position"`` gives ``x_pos`` in metres.
        """
        import control

        return control.ss(
            self.A,
            self.B,
            self.C(output),
            np.zeros((1, 1)),
            inputs=["u"],
            outputs=["Uf" if output == "feedback" else "x_pos"],
            states=list(self.state_names),
        )

    def discretize(self, ts: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation ``(Ad, Bd)`` at period ``ts`` [s].

        Results are cached per (plant, ts): a tuning run simulates the same
        plant thousands of times.
        """
        if not (np.isfinite(ts) and ts > 0):
            raise ValueError(f"ts: must be finite and > 0 (got {ts!r})")
        ad, bd = _zoh(self, float(ts))
        return ad.copy(), bd.copy()

    def packed(self, model: SystemParameters, ts: float) -> dict:
        """``n`` and ``[Ad (row-major), Bd]`` for ``lti_step``."""
        ad, bd = self.discretize(ts)
        return {"n": float(self.n_states), "AdBd": np.concatenate((ad.ravel(), bd))}


@dataclass(frozen=True)
class Linear3Plant(LinearPlant):
    """Third-order model: proportional servo valve (docs/equations.md §3.2)."""

    name: ClassVar[str] = "linear3"
    family: ClassVar[str] = "linear3"
    step_kernel: ClassVar[str] = "linear3_step"
    state_kernel: ClassVar[str] = "linear3_state"
    state_names: ClassVar[tuple[str, ...]] = ("x_pos", "x_vel", "x_acc")
    state_units: ClassVar[tuple[str, ...]] = ("m", "m/s", "m/s^2")

    @property
    def A(self) -> np.ndarray:
        p = self.params
        return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -p.a2, -p.a3]])

    @property
    def B(self) -> np.ndarray:
        p = self.params
        return np.array([[0.0], [0.0], [p.b / p.Kf]])


@dataclass(frozen=True)
class Linear5Plant(LinearPlant):
    """Fifth-order model: third-order cylinder behind the second-order valve."""

    name: ClassVar[str] = "linear5"
    family: ClassVar[str] = "linear5"
    step_kernel: ClassVar[str] = "linear5_step"
    state_kernel: ClassVar[str] = "linear5_state"
    # Only y, y', y'' of the third-order design model are what the SMC- and DSVSC-type laws
    # expect; fed the true, valve-lagged y'' of this model they chatter (docs/reproduce.md,
    # "Defaults on every plant"). As on the bench, the state source is the Kalman observer on
    # the nominal third-order model (it sees the applied command, not the valve's lag).
    default_estimator_name: ClassVar[str] = "observer"
    state_names: ClassVar[tuple[str, ...]] = ("x_pos", "x_vel", "x_acc", "i_valve", "di_valve")
    state_units: ClassVar[tuple[str, ...]] = ("m", "m/s", "m/s^2", "A", "A/s")

    @property
    def A(self) -> np.ndarray:
        p = self.params
        wsv = p.omega_sv
        k = p.omega_h**2 * p.Ksv / p.Ap
        return np.array(
            [
                [0.0, 1.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0, 0.0],
                [0.0, -p.a2, -p.a3, k, 0.0],
                [0.0, 0.0, 0.0, 0.0, 1.0],
                [0.0, 0.0, 0.0, -(wsv**2), -2.0 * p.xi_sv * wsv],
            ]
        )

    @property
    def B(self) -> np.ndarray:
        p = self.params
        return np.array([[0.0], [0.0], [0.0], [0.0], [p.omega_sv**2 * p.Ka]])


@functools.lru_cache(maxsize=256)
def _zoh(plant: LinearPlant, ts: float) -> tuple[np.ndarray, np.ndarray]:
    n = plant.n_states
    ad, bd, *_ = cont2discrete((plant.A, plant.B, np.eye(n), np.zeros((n, 1))), ts, method="zoh")
    return np.ascontiguousarray(ad), np.ascontiguousarray(bd[:, 0])


@njit(cache=True)
def lti_step(pp: np.ndarray, x: np.ndarray, u: float, tmp: np.ndarray) -> None:
    """Advance ``x`` in place by ``x = Ad x + Bd u``, the state size read from ``pp[0]``
    (layout of ``LinearPlant.pack``; the loop's steps below are these rows written out)."""
    n = int(pp[0])
    for i in range(n):
        acc = pp[1 + n * n + i] * u
        row = 1 + i * n
        for j in range(n):
            acc += pp[row + j] * x[j]
        tmp[i] = acc
    for i in range(n):
        x[i] = tmp[i]


# The plant kernels of the loop (docs/architecture.md, "Component contract"). The state is a
# tuple of ``n`` floats, which the compiler keeps in registers (a heap array it must reload
# after every store to an output): ``*_state`` makes it from the initial-state array, ``*_step``
# returns the state one period later (the exact ZOH update; the load ``d`` and the integrator
# ``integ`` are unused), ``linear_mech`` returns (position, velocity, acceleration).
# ``inline="always"``: each is inlined into the loop of its own (plant, controller) pairs only.
@njit(cache=True, inline="always")
def linear3_state(x0):
    """The state tuple of ``Linear3Plant`` from an array."""
    return (x0[0], x0[1], x0[2])


@njit(cache=True, inline="always")
def linear5_state(x0):
    """The state tuple of ``Linear5Plant`` from an array."""
    return (x0[0], x0[1], x0[2], x0[3], x0[4])


@njit(cache=True, inline="always")
def linear3_step(pp, x, u, d, ts, integ):
    """One period of ``Linear3Plant``: the state tuple ``Ad x + Bd u``.

    Written out (the rows of ``lti_step`` with ``n = 3``, the same operations in the same
    order, so bitwise equal to ``lti_step``): a tuple stays in registers.
    """
    x0, x1, x2 = x
    return (pp[10] * u + pp[1] * x0 + pp[2] * x1 + pp[3] * x2,
            pp[11] * u + pp[4] * x0 + pp[5] * x1 + pp[6] * x2,
            pp[12] * u + pp[7] * x0 + pp[8] * x1 + pp[9] * x2)


@njit(cache=True, inline="always")
def linear5_step(pp, x, u, d, ts, integ):
    """One period of ``Linear5Plant``: the state tuple ``Ad x + Bd u``.

    Written out (the rows of ``lti_step`` with ``n = 5``, the same operations in the same
    order, so bitwise equal to ``lti_step``): a tuple stays in registers.
    """
    x0, x1, x2, x3, x4 = x
    return (pp[26] * u + pp[1] * x0 + pp[2] * x1 + pp[3] * x2 + pp[4] * x3 + pp[5] * x4,
            pp[27] * u + pp[6] * x0 + pp[7] * x1 + pp[8] * x2 + pp[9] * x3 + pp[10] * x4,
            pp[28] * u + pp[11] * x0 + pp[12] * x1 + pp[13] * x2 + pp[14] * x3 + pp[15] * x4,
            pp[29] * u + pp[16] * x0 + pp[17] * x1 + pp[18] * x2 + pp[19] * x3 + pp[20] * x4,
            pp[30] * u + pp[21] * x0 + pp[22] * x1 + pp[23] * x2 + pp[24] * x3 + pp[25] * x4)


@njit(cache=True, inline="always")
def linear_mech(pp, x, d):
    """Position, velocity and acceleration: the first three states."""
    return (x[0], x[1], x[2])
