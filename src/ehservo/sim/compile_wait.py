"""Waiting for the child of ``ehservo.sim.precompile.background`` before a bench loop's first call.

A module of its own, without imports of ehservo, so that ``ehservo.sim.prepare`` can ask
it without importing ``precompile`` (which runs simulations, hence imports ``prepare``).
"""

from __future__ import annotations

import subprocess
import time
from typing import Callable

__all__ = ["CHILD_CONTROLLERS", "WAIT_LIMIT", "Child", "before_first_call", "register"]

#: the controllers whose bench loops the child compiles (its stage 2)
CHILD_CONTROLLERS = ("dsvsc",)
#: longest wait for the child [s]; then this process compiles on its own
WAIT_LIMIT = 900.0


class Child:
    """The running child: its process and whether it has said ``ready``."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.ready = False

    def wait_ready(self, limit: float) -> None:
        end = time.monotonic() + limit
        while not self.ready and time.monotonic() < end:
            line = self.proc.stdout.readline() if self.proc.stdout is not None else ""
            if not line:  # the child ended (or failed): nothing more to wait for
                self.ready = True
            elif line.strip() == "ready":
                self.ready = True

    def wait_done(self, limit: float) -> None:
        try:
            self.proc.wait(timeout=limit)
        except subprocess.TimeoutExpired:  # pragma: no cover - a stuck child: compile here
            pass
        self.ready = True


#: the child of the running ``background`` block (one per process), if any
_CHILD: list[Child] = []


def register(child: Child) -> Callable[[], None]:
    """Make ``child`` the one :func:`before_first_call` waits for; return its unregistering."""
    _CHILD.append(child)
    return lambda: _CHILD.remove(child)


def before_first_call(entry: str) -> None:
    """Wait, if a child is compiling it, before the first call of loop entry ``entry``
    (``run_one__F__C`` or ``run_batch__F__C``) in this process: for a bench loop of
    ``CHILD_CONTROLLERS``, until the child ends; for another bench loop, until it is ready."""
    if not _CHILD:
        return
    parts = entry.split("__")
    if len(parts) != 3 or not parts[1].startswith("bench"):
        return
    child = _CHILD[-1]
    if parts[1] == "bench_rk4" and parts[2] in CHILD_CONTROLLERS:
        child.wait_done(WAIT_LIMIT)
    else:
        child.wait_ready(WAIT_LIMIT)
