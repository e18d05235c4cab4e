"""Position controllers: PID baseline, sliding mode (paper section 3), DSVSC (section 4).

``CONTROLLERS`` maps the CLI name to the class; ``make_controller`` builds one
from a name and a mapping of gains; ``parse_gains`` reads the CLI's
``--gains c1=...,c2=...`` form.
"""

from __future__ import annotations

from typing import Any, Mapping

from ehservo.control.base import Controller
from ehservo.control.dsvsc import DSVSC
from ehservo.control.ismc import IntegralSMC
from ehservo.control.openloop import OpenLoop
from ehservo.control.pid import PID
from ehservo.control.registry import CONTROLLERS
from ehservo.control.smc import SMC
from ehservo.control.stsmc import SuperTwistingSMC
from ehservo.control.tsmc import TerminalSMC
from ehservo.core import inliner as _inliner

# numba's inline="always" copies a callee's IR in one pass (compile time only; core/inliner.py)
_inliner.install()

__all__ = [
    "Controller", "PID", "SMC", "SuperTwistingSMC", "IntegralSMC", "TerminalSMC", "DSVSC",
    "OpenLoop", "CONTROLLERS", "make_controller", "parse_gains",
]


def make_controller(name: str, gains: Mapping[str, Any] | None = None) -> Controller:
    """Build a controller by name with the given gains (others keep their defaults).

    Examples
    --------
    >>> make_controller("pid", {"kp": 3.0})
    PID(kp=3.0, ki=0.0, kd=0.0)
    """
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(
            f"controller: unknown controller {name!r}; known: {', '.join(sorted(CONTROLLERS))}"
        ) from None
    return cls.from_gains(gains or {})


def parse_gains(text: str) -> dict[str, Any]:
    """Parse ``"c1=2500,c2=100,switching=tanh"`` into a dict.

    Numbers become floats (ints stay ints only when written without a point or
    exponent, e.g. ``order=4``); anything else stays a string.

    Examples
    --------
    >>> parse_gains("kp=2, ki=0.5")
    {'kp': 2, 'ki': 0.5}
    """
    out: dict[str, Any] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise ValueError(f"gains: malformed item {item!r}; write name=value")
        if key in out:
            raise ValueError(f"gains: {key!r} given twice")
        out[key] = _number(value)
    return out


def _number(value: str) -> Any:
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value
