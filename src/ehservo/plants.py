"""Linear plant models of the valve-controlled cylinder (spec section 3).

Two models, both driven by the controller output ``u`` [V] (servo amplifier
input) and both with physical states in SI:

``Linear3Plant`` (third order, servo valve taken as proportional, the paper's
design model)::

    Uf(s)/u(s) = Kv / ( s (s^2/omega_h^2 + 2 xi_h s/omega_h + 1) )        (spec 3)
    states  x = [x_pos, x_vel, x_acc]           (m, m/s, m/s^2)
    x_pos''' = -a2 x_pos' - a3 x_pos'' + (b / Kf) u

``Linear5Plant`` (fifth order): the same, driven through the second-order servo
valve ``1/(s^2/omega_sv^2 + 2 xi_sv s/omega_sv + 1)``::

    states  x = [x_pos, x_vel, x_acc, i_valve, di_valve]   (m, m/s, m/s^2, A, A/s)
    i_valve'' = omega_sv^2 (Ka u - i_valve) - 2 xi_sv omega_sv i_valve'
    x_pos'''  = -a2 x_pos' - a3 x_pos'' + omega_h^2 Ksv i_valve / Ap

``i_valve`` is the valve's flow-equivalent current (its flow is ``Ksv i_valve``);
in steady state it equals the amplifier current ``Ka u``. The feedback voltage is
``Uf = Kf x_pos``, so ``b / Kf = Ka Ksv omega_h^2 / Ap`` and the spec's volt-scaled
state ``[y, y', y'']`` is ``Kf`` times ``[x_pos, x_vel, x_acc]``.

Inside the compiled simulation loop a linear plant is advanced exactly over one
controller period by its zero-order-hold discretisation ``x+ = Ad x + Bd u``.

Examples
--------
>>> from ehservo.parameters import SystemParameters
>>> plant = Linear3Plant(SystemParameters())
>>> sys = plant.to_control()
>>> sys.nstates, sys.ninputs, sys.noutputs
(3, 1, 1)
>>> sorted(round(float(abs(z)), 2) for z in sys.poles())
[0.0, 748.33, 748.33]
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from numba import njit
from scipy.signal import cont2discrete

from .parameters import SystemParameters

__all__ = [
    "Plant",
    "LinearPlant",
    "Linear3Plant",
    "Linear5Plant",
    "PLANT_LINEAR",
    "PLANTS",
    "make_plant",
    "plant_from_dict",
    "lti_step",
]

#: integer code of linear (ZOH-discretised) plants in the compiled loop
PLANT_LINEAR = 0


@dataclass(frozen=True)
class Plant:
    """Base of all plants: holds the physical parameters.

    Subclasses define ``name``, ``state_names``, ``state_units`` and ``code``
    and implement ``pack(ts)``, the float64 parameter array the compiled loop
    reads, and ``initial_state()``.
    """

    params: SystemParameters = field(default_factory=SystemParameters)

    name: ClassVar[str] = "plant"
    code: ClassVar[int] = -1
    state_names: ClassVar[tuple[str, ...]] = ()
    state_units: ClassVar[tuple[str, ...]] = ()
    #: default number of integrator sub-steps per controller period
    default_substeps: ClassVar[int] = 1

    @property
    def n_states(self) -> int:
        """Number of plant states."""
        return len(self.state_names)

    def initial_state(self, position: float = 0.0) -> np.ndarray:
        """State at rest at ``position`` [m]."""
        x = np.zeros(self.n_states)
        x[0] = position
        return x

    def default_estimator(self):
        """The state source a run on this plant uses unless told otherwise."""
        from .estimators import FullState

        return FullState()

    def default_daq(self):
        """The data-acquisition path a run on this plant uses unless told otherwise."""
        from .daq import Daq

        return Daq()

    def pack(self, ts: float) -> np.ndarray:  # pragma: no cover - abstract
        """Parameter array of the plant for the compiled loop at period ``ts``."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        """JSON-able description: the plant kind and its parameters."""
        return {"kind": self.name, "parameters": self.params.to_dict()}

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "plant") -> "Plant":
        """Inverse of ``to_dict`` (the ``kind`` key is checked by ``plant_from_dict``)."""
        unknown = sorted(set(data) - {"kind", "parameters"})
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {', '.join(unknown)}")
        return cls(SystemParameters.from_dict(data.get("parameters", {}), source=f"{source}.parameters"))


@dataclass(frozen=True)
class LinearPlant(Plant):
    """A linear time-invariant plant ``x' = A x + B u``, output ``Uf = Kf x_pos``."""

    code: ClassVar[int] = PLANT_LINEAR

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
            ``"feedback"`` (default) gives the spec's ``Uf(s)/u(s)`` in V/V;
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

    def pack(self, ts: float) -> np.ndarray:
        """``[n, Ad (row-major), Bd]`` for ``lti_step``."""
        ad, bd = self.discretize(ts)
        return np.concatenate(([float(self.n_states)], ad.ravel(), bd))


@dataclass(frozen=True)
class Linear3Plant(LinearPlant):
    """Third-order model: proportional servo valve (spec section 3)."""

    name: ClassVar[str] = "linear3"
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


#: plant name -> class, for the CLI and configuration files
PLANTS: dict[str, type[Plant]] = {
    Linear3Plant.name: Linear3Plant,
    Linear5Plant.name: Linear5Plant,
}


def make_plant(name: str, params: SystemParameters | None = None, **options) -> Plant:
    """Build a plant by name (``"linear3"``, ``"linear5"``, ...)."""
    try:
        cls = PLANTS[name]
    except KeyError:
        raise ValueError(f"plant: unknown plant {name!r}; known: {', '.join(sorted(PLANTS))}") from None
    return cls(params if params is not None else SystemParameters(), **options)


def plant_from_dict(data: dict, *, source: str = "plant") -> Plant:
    """Build a plant from ``{"kind": ..., "parameters": {...}, ...}``."""
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"{source}: needs a 'kind' ({', '.join(sorted(PLANTS))})")
    kind = data["kind"]
    if kind not in PLANTS:
        raise ValueError(f"{source}: unknown plant {kind!r}; known: {', '.join(sorted(PLANTS))}")
    return PLANTS[kind].from_dict(data, source=source)


@njit(cache=True)
def lti_step(pp: np.ndarray, x: np.ndarray, u: float, tmp: np.ndarray) -> None:
    """Advance ``x`` in place by ``x = Ad x + Bd u`` (layout of ``LinearPlant.pack``)."""
    n = int(pp[0])
    for i in range(n):
        acc = pp[1 + n * n + i] * u
        row = 1 + i * n
        for j in range(n):
            acc += pp[row + j] * x[j]
        tmp[i] = acc
    for i in range(n):
        x[i] = tmp[i]


# The nonlinear bench lives in its own module (it imports Plant from here) and
# adds itself to PLANTS; importing it here makes "bench" known wherever PLANTS is.
from . import bench as _bench  # noqa: E402,F401
