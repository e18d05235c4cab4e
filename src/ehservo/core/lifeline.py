"""Child processes that end with their parent: no worker outlives the command that started it.

A command's worker processes (the report workers of ``ehservo reproduce``,
``study/workers.py``) are stopped by the command when it ends, Ctrl-C and
SIGTERM included. When the parent is killed outright (SIGKILL, an OOM kill),
nothing in it runs any more; so each child calls :func:`die_with_parent` when it
starts:

* on Linux it asks the kernel for SIGKILL when its parent dies
  (``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ``ctypes``; the kernel sends it when
  the *thread* that started the child ends, so only for children started from
  the parent's main thread: ``kernel=True``);
* everywhere, a daemon thread checks every ``poll_s`` seconds that the parent
  PID is still the process's parent (a dead parent's children are adopted by
  another process) and ends the process with ``os._exit`` otherwise.

The Dask workers of ``robust/executor.py`` need neither: ``distributed`` already
ends a worker process when the pipe from its nanny (in the parent) closes.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent", "PR_SET_PDEATHSIG"]

#: ``linux/prctl.h``
PR_SET_PDEATHSIG = 1


def _set_pdeathsig(signum: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl
        return False


def die_with_parent(parent_pid: int | None = None, *, kernel: bool = True, poll_s: float = 0.5) -> None:
    """End this process (exit status 1) soon after its parent ends (module docstring).

    Parameters
    ----------
    parent_pid : int, optional
        The parent to outlive no longer (default: the current parent, ``os.getppid()``).
    kernel : bool
        Also ask the Linux kernel for SIGKILL at the parent's death (only for a
        child started from the parent's main thread).
    poll_s : float
        Period of the watching thread [s].
    """
    parent = os.getppid() if parent_pid is None else int(parent_pid)
    if kernel:
        _set_pdeathsig(signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the request above
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="ehservo-lifeline", daemon=True).start()
