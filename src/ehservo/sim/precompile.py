"""Compile the bench's kernels in a second process while this one compiles and runs the rest (cold cache).

With an empty kernel cache, ``ehservo reproduce`` spends most of its time compiling, one
function after another, in one process, while the second core waits. :func:`background`
starts a child process (``python -m ehservo.sim.precompile``) that compiles into the same
disk cache, in this order:

1. the bench's large leaf kernels (:func:`compile_leaves`): the force balance
   (``bench_equations.bench_mech``) and RK4's period step ``bench.bench_step`` with its
   split sub-step (``bench._rk4_call``), two thirds of a bench loop's compile time, none
   of it depending on the loop; then it prints ``ready``;
2. the DSVSC's bench loops, single run and batch (:func:`compile_entries`; the study's
   second controller kind on the bench).

The kernels are RK4's: the packaged study's bench cases run with ``integrator = "rk4"``
(``ehservo/study/data/paper.toml``, ``[defaults]``), the library's default is ``"dp54"``.

Meanwhile this process compiles RK4's split sub-step (:func:`compile_split_step`, as
``background`` starts; the child waits for it in the cache before its ``bench_step``, which
calls it: this balances the two processes' work) and then compiles and runs the linear
cases. Before its first call of a
bench loop entry (``compile_wait.before_first_call``, from ``ehservo.sim.prepare``) it waits for
``ready`` (for the DSVSC's entries: for the child to finish), and numba then loads what
the child compiled from the cache: the same machine code, linked into this process's
loops as it is (``tests/test_bench_integrator.py`` checks that the loop then compiles no
second specialisation). Nothing depends on the child: if it fails, or a wait runs out,
this process compiles the functions itself (the work is done twice, the results are the
same). It starts only on a machine with two or more usable cores, and only for a command
about to compile a bench loop.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager
from typing import Iterable, Iterator, Sequence

from ehservo.sim.compile_wait import CHILD_CONTROLLERS, Child, register

__all__ = ["background", "compile_entries", "compile_leaves", "compile_split_step", "worth_starting"]

#: longest wait of the child for the parent's split sub-step [s]
SPLIT_WAIT = 120.0


def _wait_for_cache(function: str, limit: float) -> bool:
    """Wait until numba's cache holds ``function`` (``module.qualname``: its index file
    ``<module>.<qualname>-<line>.py311.nbi``, written after the data); return whether it does."""
    import glob

    import numba

    pattern = os.path.join(glob.escape(str(numba.config.CACHE_DIR)), "*", f"{glob.escape(function)}-*.nbi")
    end = time.monotonic() + limit
    while not glob.glob(pattern):
        if time.monotonic() > end:
            return False
        time.sleep(0.2)
    return True


def compile_leaves(split_step_elsewhere: bool = False) -> list[str]:
    """Compile (or load) the bench's leaf kernels with the argument types the loop passes
    them, in the order the loop's compilation needs them; return their names. The values are
    the nominal bench's, at rest. ``split_step_elsewhere``: another process is compiling
    ``bench._rk4_call``; wait (up to ``SPLIT_WAIT``) for it in the cache first."""
    import numpy as np

    from ehservo.model.bench import BenchPlant, bench_step
    from ehservo.model.bench_adaptive import bench_loop_state
    from ehservo.model.bench_equations import bench_mech
    from ehservo.model.parameters import SystemParameters

    plant = BenchPlant()
    pp = np.ascontiguousarray(plant.pack(SystemParameters(), 1e-3), dtype=np.float64)  # a row of the batch
    x0 = np.ascontiguousarray(plant.initial_state(), dtype=np.float64)
    bench_mech(pp, bench_loop_state(x0), 0.0)  # (parameter row, the loop's state tuple, load)
    if split_step_elsewhere:  # the parent compiles bench_step's callee: load it, do not compile it twice
        _wait_for_cache("bench._rk4_call", SPLIT_WAIT)
    bench_step(pp, tuple(float(v) for v in x0), 0.0, 0.0, 1e-3, 10)  # (row, 7 states, u, load, ts, nsub)
    return ["bench_mech", "bench_step"]


def compile_split_step() -> list[str]:
    """Compile (or load) RK4's split sub-step ``bench._rk4_call`` with the loop's argument types
    (the parameter tuple, 7 states, spool command, load, step); return its name."""
    import numpy as np

    from ehservo.model.bench import BenchPlant, _rk4_call
    from ehservo.model.bench_equations import _unpack
    from ehservo.model.parameters import SystemParameters

    plant = BenchPlant()
    pp = np.ascontiguousarray(plant.pack(SystemParameters(), 1e-3), dtype=np.float64)
    _rk4_call(_unpack(pp), *(float(v) for v in plant.initial_state()), 0.0, 0.0, 1e-4)
    return ["_rk4_call"]


def compile_entries() -> list[str]:
    """Compile (or load) the bench loops of ``CHILD_CONTROLLERS``, single run and batch, through
    ``simulate_batch`` (the argument types of every run); return the entry points' names."""
    from ehservo.control import make_controller
    from ehservo.model.bench import BenchPlant
    from ehservo.sim.signals import Step
    from ehservo.sim.simulation import simulate_batch

    names = []
    for name in CHILD_CONTROLLERS:
        for members in (1, 2):
            ctrls = [make_controller(name) for _ in range(members)]
            simulate_batch([BenchPlant()] * members, ctrls, Step(0.001, at=0.0), duration=0.002, log=True,
                           integrator="rk4")
        names += [f"run_one__bench_rk4__{name}", f"run_batch__bench_rk4__{name}"]
    return names


def worth_starting(families: Iterable[str], cores: int | None = None) -> bool:
    """Whether a child is worth its start-up: a bench loop is about to compile (``families``:
    the loop families of the entries whose cache is cold) and a second core is free for it."""
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores >= 2 and any(f.startswith("bench") for f in families)


@contextmanager
def background(start: bool, command: Sequence[str] | None = None) -> Iterator[subprocess.Popen | None]:
    """Run the child (see the module docstring) while the body runs, if ``start``; compile
    this process's share (:func:`compile_split_step`) first.

    ``command`` replaces the child's command line (for tests).

    The child shares this process's cache folder (``NUMBA_CACHE_DIR``, set by
    ``ehservo.core.cache``); its error output is discarded. It is stopped if it is still
    running when the body ends (numba writes cache files atomically).
    """
    proc = None
    if start:
        try:
            proc = subprocess.Popen(list(command or [sys.executable, "-m", "ehservo.sim.precompile"]),
                                    stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                    env=dict(os.environ))
        except OSError:  # pragma: no cover - no process to spare: this process compiles alone
            proc = None
    unregister = register(Child(proc)) if proc is not None else None
    try:
        if proc is not None:
            try:
                compile_split_step()  # this process's share, which the child waits for
            except Exception:  # noqa: BLE001 - a kernel whose arguments changed: the loop compiles it
                pass
        yield proc
    finally:
        if proc is not None:
            unregister()
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:  # pragma: no cover
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()


def main(split_step_elsewhere: bool = True) -> None:
    """The child: stage 1 (the parent compiling the split sub-step), ``ready``, stage 2."""
    compile_leaves(split_step_elsewhere)
    print("ready", flush=True)
    compile_entries()


if __name__ == "__main__":  # pragma: no cover - run by background() in a child
    main()
