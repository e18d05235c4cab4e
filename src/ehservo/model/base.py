"""The plant contract: physical parameters, state names and units, packed arrays.

Every plant (``linear.py``, ``bench.py``) subclasses ``Plant``; ``registry.py``
maps plant names to classes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Mapping

import numpy as np

from ehservo.core.layout import Layout, Packed
from ehservo.model.parameters import SystemParameters

__all__ = ["Plant"]


@dataclass(frozen=True)
class Plant(Packed):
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
    #: fields of the packed parameter array ``pp``
    layout: ClassVar[Layout] = Layout()
    #: the compiled family: plants of one family share ``state``, ``step`` and ``mech`` kernels
    #: (``inline="always"``, or a plain compiled function for a large integrator such as the
    #: bench's), named here, in the class's module. The loop's plant state is a tuple of
    #: ``n_states`` floats (kept in registers): ``state(x0)`` makes it from the initial-state
    #: array, ``step(pp, x, u, d, ts, integ)`` returns it one period ``ts`` later (command ``u``
    #: and load ``d`` held, ``integ`` the integrator array of ``ehservo.model.integrator``),
    #: ``mech(pp, x, d)`` returns (position, velocity, acceleration); state 0 is the position
    #: [m] for every plant, and the tuple may carry more entries than ``n_states`` (integrator
    #: memory, neither logged nor shown)
    family: ClassVar[str] = ""
    #: the module that holds the three kernels ("": the class's own module)
    kernel_module: ClassVar[str] = ""
    state_kernel: ClassVar[str] = ""
    step_kernel: ClassVar[str] = ""
    mech_kernel: ClassVar[str] = ""
    #: one step kernel per integrator method ({method: kernel name}), for a family whose
    #: integrators are large (the bench's RK4 and DP54 take tens of seconds each to compile):
    #: the loop is then generated once per method, as the loop family ``<family>_<method>``,
    #: so a run compiles only the integrator it uses. Empty: the one ``step_kernel`` (the
    #: linear plants', which ignore ``integ``)
    step_kernels: ClassVar[Mapping[str, str]] = {}
    #: what a run on this plant uses unless told otherwise (names resolved by ``ehservo.sim``:
    #: an estimator name, and "ideal" or "bench" for the data-acquisition path)
    default_estimator_name: ClassVar[str] = "full"
    default_daq_name: ClassVar[str] = "ideal"

    @classmethod
    def loop_families(cls) -> dict[str, str]:
        """The compiled loop families of this plant class: ``{loop family: step kernel}``."""
        if not cls.step_kernels:
            return {cls.family: cls.step_kernel}
        return {f"{cls.family}_{method}": kernel for method, kernel in cls.step_kernels.items()}

    @classmethod
    def loop_family(cls, method: str) -> str:
        """The loop family of a run integrated by ``method`` (``Integrator.method``): the key
        of ``ehservo.sim._kernels.KERNELS`` with the controller's name."""
        if not cls.step_kernels:
            return cls.family
        if method not in cls.step_kernels:
            raise ValueError(f"integrator: {cls.name} has no step kernel for {method!r} "
                             f"(one of {', '.join(cls.step_kernels)})")
        return f"{cls.family}_{method}"

    @property
    def n_states(self) -> int:
        """Number of plant states."""
        return len(self.state_names)

    def initial_state(self, position: float = 0.0) -> np.ndarray:
        """State at rest at ``position`` [m]."""
        x = np.zeros(self.n_states)
        x[0] = position
        return x

    def packed(self, model: SystemParameters, ts: float) -> dict:  # pragma: no cover - abstract
        """Values of ``layout``'s fields at period ``ts`` (the plant's own parameters; ``model``,
        the controllers' design model, is not used by a plant)."""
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


