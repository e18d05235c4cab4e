"""The controller interface shared by every position controller.

A controller is a frozen dataclass of gains (Python side) plus one compiled
step function (numba side). The simulation loop calls, once per controller
period ``ts``::

    u = step(cp, cs, rd, xh, ts, log)

* ``cp`` float64 array: the packed gains (``Controller.pack(model)``), which may
  include model terms such as ``a2, a3, b`` of the nominal design model;
* ``cs`` float64 array: the controller's own state (integrators, the DSVSC
  selection parameter ...), updated in place; ``Controller.initial_state()``;
* ``rd`` = ``Kf [r, r', r'', r''']``: the reference and its derivatives on the
  bench's volt scale (spec section 1);
* ``xh`` = ``[y, y', y'']``: the (measured or estimated) feedback voltage and its
  derivatives;
* ``log``: one slot per name in ``signal_names``, written by the step;
* returns the command ``u`` [V] before the actuator limit (the loop clamps).

Errors follow spec section 1: ``e1 = r - y``, ``e2 = e1'``, ``e3 = e1''``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, Mapping

import numpy as np

from ehservo.core.checks import check_finite, check_nonnegative, check_positive
from ehservo.control.space import SearchSpace
from ehservo.model.parameters import SystemParameters

__all__ = ["Controller", "check_finite", "check_positive", "check_nonnegative"]


@dataclass(frozen=True)
class Controller:
    """Base class of all controllers (see the module docstring for the contract)."""

    name: ClassVar[str] = "controller"
    #: integer code of the compiled step function in the simulation loop
    code: ClassVar[int] = -1
    #: internal signals logged every sample (CSV columns after ``t,r,y,u,e``)
    signal_names: ClassVar[tuple[str, ...]] = ()
    #: length of the controller state array ``cs``
    n_state: ClassVar[int] = 0
    #: tunable gains and their ranges (ehservo.control.space); None: not tuned
    search_space: ClassVar[SearchSpace | None] = None

    def pack(self, model: SystemParameters) -> np.ndarray:  # pragma: no cover - abstract
        """Float64 gain array for the compiled step, designed on ``model``."""
        raise NotImplementedError

    def initial_state(self, model: SystemParameters) -> np.ndarray:
        """Initial controller state (zeros unless a controller says otherwise)."""
        return np.zeros(self.n_state)

    def gains(self) -> dict[str, Any]:
        """The gains as a plain dict (JSON/TOML-able)."""
        return asdict(self)

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": name, "gains": {...}}``, the form stored in ``run.json``."""
        return {"kind": self.name, "gains": self.gains()}

    @classmethod
    def from_gains(cls, gains: Mapping[str, Any], *, source: str = "gains") -> "Controller":
        """Build from a mapping of gains; unknown names raise ``ValueError``."""
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(gains) - set(known))
        if unknown:
            raise ValueError(
                f"{source}: unknown gain(s) {', '.join(unknown)} for controller {cls.name!r}; "
                f"known: {', '.join(known)}"
            )
        return cls(**dict(gains))
