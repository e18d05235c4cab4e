"""Figure drawers that fail, for the tests of ``ehservo reproduce``'s figure workers.

They live in a module of their own (not in a test file) so that a worker process,
which receives a function by its module and name, can import them: the tests put
this folder on ``sys.path`` before the workers start.
"""

import multiprocessing
import os


def disk_full(*args, **kwargs):
    """A drawer that fails as a full disk would (an ordinary exception in the worker)."""
    raise ValueError("figure: disk full (simulated)")


def worker_dies(*args, **kwargs):
    """A drawer whose process ends at once, as if killed (the pool breaks), when it is a worker.

    The main process draws the figures no worker has started yet; there it does nothing.
    """
    if multiprocessing.parent_process() is not None:
        os._exit(3)


def sleeps(*args, **kwargs):
    """A drawer that takes an hour (a worker busy when its block fails)."""
    import time

    time.sleep(3600)
