"""The controllers ehservo knows, in code order.

The position of a class in ``CONTROLLER_CLASSES`` is its integer code in the
compiled loop's dispatch, which ``python -m ehservo.sim.codegen`` generates
from this list (``docs/architecture.md``, "Adding a controller"). A new
controller is one new module in ``ehservo/control/`` and one line here.
"""

from __future__ import annotations

from ehservo.control.base import Controller
from ehservo.control.dsvsc import DSVSC
from ehservo.control.ismc import IntegralSMC
from ehservo.control.openloop import OpenLoop
from ehservo.control.pid import PID
from ehservo.control.smc import SMC
from ehservo.control.stsmc import SuperTwistingSMC
from ehservo.control.tsmc import TerminalSMC

__all__ = ["CONTROLLER_CLASSES", "CONTROLLERS", "controller_code"]

#: every controller the loop can run; the index is the dispatch code (append, never reorder)
CONTROLLER_CLASSES: tuple[type[Controller], ...] = (
    PID,
    SMC,
    SuperTwistingSMC,
    IntegralSMC,
    TerminalSMC,
    DSVSC,
    OpenLoop,
)

#: controller name -> class, for the CLI and configuration files (OpenLoop plays back data
#: and is built from code, not by name)
CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls for cls in CONTROLLER_CLASSES if cls is not OpenLoop
}


def controller_code(cls: type[Controller]) -> int:
    """The dispatch code of a registered controller class."""
    try:
        return CONTROLLER_CLASSES.index(cls)
    except ValueError:
        raise ValueError(f"controller: {cls.__name__} is not in ehservo.control.registry") from None
