"""The controller interface shared by every position controller.

A controller is a frozen dataclass of gains (Python side) plus one compiled
step function (numba side), declared on the class:

* ``name``: the CLI and file name; ``layout``: the fields of the packed gain
  array by name (``ehservo.core.layout.Layout``), from which ``pack`` and the
  offsets the step function reads (``cp[C1]``) derive; ``packed(model, ts)``
  gives the values by field name;
* ``n_state``: length of the controller state; ``signal_names`` and
  ``signal_units``: the internal signals logged every sample (CSV columns);
* ``kernel``: the name of the compiled step function in the class's module,
  ``@njit(cache=True, inline="always")`` so that it is written into the loop of
  each of its (plant family, controller) entry points.

``control/registry.py`` lists the controllers and so assigns their integer
codes; ``python -m ehservo.sim.codegen`` generates the loop's dispatch from it
(``docs/architecture.md``, "Adding a controller"). The loop calls, once per
controller period ``ts``::

    u = step(cp, cs, rd, xh, ts, log)

* ``cp`` float64 array: the packed gains (``Controller.pack(model, ts)``), which
  may include model terms such as ``a2, a3, b`` of the nominal design model;
* ``cs`` float64 array: the controller's own state (integrators, the DSVSC
  selection parameter ...), updated in place; ``Controller.initial_state()``;
* ``rd`` = ``Kf (r, r', r'', r''')``: the reference and its derivatives on the
  bench's volt scale (docs/equations.md §1), a tuple of 4 floats;
* ``xh`` = ``(y, y', y'')``: the (measured or estimated) feedback voltage and its
  derivatives, a tuple of 3 floats (the loop passes tuples because they stay in
  registers; the step only reads them, so it may also be called with arrays);
* ``log``: one slot per name in ``signal_names``, written by the step;
* returns the command ``u`` [V] before the actuator limit (the loop clamps).

Errors follow docs/equations.md §1: ``e1 = r - y``, ``e2 = e1'``, ``e3 = e1''``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, Mapping

import numpy as np

from ehservo.core.checks import check_finite, check_nonnegative, check_positive
from ehservo.control.space import SearchSpace
from ehservo.core.layout import Layout, Packed
from ehservo.model.parameters import SystemParameters

__all__ = ["Controller", "check_finite", "check_positive", "check_nonnegative"]


@dataclass(frozen=True)
class Controller(Packed):
    """Base class of all controllers (see the module docstring for the contract)."""

    name: ClassVar[str] = "controller"
    #: fields of the packed gain array ``cp``
    layout: ClassVar[Layout] = Layout()
    #: internal signals logged every sample (CSV columns after ``t,r,y,u,e``) and their units,
    #: on the volt scale the controller computes in ("" where a signal has no single unit)
    signal_names: ClassVar[tuple[str, ...]] = ()
    signal_units: ClassVar[tuple[str, ...]] = ()
    #: length of the controller state array ``cs``
    n_state: ClassVar[int] = 0
    #: tunable gains and their ranges (ehservo.control.space); None: not tuned
    search_space: ClassVar[SearchSpace | None] = None
    #: name of the compiled step function ``step(cp, cs, rd, xh, ts, log)`` in the class's module
    kernel: ClassVar[str] = ""

    def packed(self, model: SystemParameters, ts: float) -> dict[str, Any]:  # pragma: no cover
        """Values of ``layout``'s fields, designed on ``model`` for period ``ts``."""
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
