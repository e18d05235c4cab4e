"""Worker processes that write the report's heavy files while the study runs: figures and CSVs.

``ehservo reproduce`` spends most of its time simulating (this process, both
cores in the batches), drawing figures and formatting time series as text.
The last two need only numpy and matplotlib (plotly for the interactive
figures, numba's compiled text kernel for a CSV), so they run in ``spawn``-ed
worker processes (:func:`report_workers`) that never load the simulation or
start numba's threads. :mod:`ehservo.study.output` hands them a case's figure as
soon as its runs are simulated, and at the end takes back whatever no worker
has started (:meth:`ReportWorkers.take`), so neither the workers nor this
process sit idle while the other works.

A task is ``(function, arguments)``, pickled in this process (an unpicklable
task fails at :meth:`ReportWorkers.submit`) and run as
``function(*arguments, reuse=dict)``: ``reuse`` is a dict the running process
owns across its tasks (the figures keep their canvases there,
:func:`ehservo.study.figures.draw_case`). A worker that finds the queue empty
says so once (:meth:`ReportWorkers.idle` counts it): the caller then hands it
work it would otherwise do itself (the CSVs), which costs a copy of the data
through a pipe, so only when a worker would wait anyway.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["ReportWorkers", "WorkerDied", "report_workers", "default_jobs", "run_task", "write_csv", "warm_csv",
           "describe"]


def write_csv(data, header_line: str, path: str | Path, *, reuse: dict | None = None) -> Path:
    """Write a ``timeseries.csv`` from :func:`ehservo.sim.timeseries.timeseries_table`; a worker task.

    ``reuse`` is the task protocol's and not used.
    """
    from ehservo.sim.timeseries import write_table_csv

    return write_table_csv(data, header_line, path)


def warm_csv() -> None:
    """Load the compiled CSV text kernel (``ehservo.sim.gtext``: numba and its cached code, about 1 s).

    A worker does it at its start, while the parent imports the simulation and no figure is
    ready yet: otherwise the first CSV an idle worker is handed pays it, and holds up the
    first figure by as much.
    """
    import numpy as np

    from ehservo.sim.gtext import g12_bytes

    g12_bytes(np.zeros((1, 1)))


def _worker_start(reuse: dict) -> None:
    """Start of a worker: leave Ctrl-C to the parent, load matplotlib and its fonts, make the
    usual canvases in ``reuse`` (:func:`ehservo.study.figures.warm_up`), load the CSV kernel
    (:func:`warm_csv`)."""
    import gc
    import multiprocessing
    import signal

    from ehservo.core.lifeline import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers (report_workers)
    parent = multiprocessing.parent_process()  # if it is killed outright, the workers end with it
    die_with_parent(parent.pid if parent is not None else None)  # (core/lifeline.py)
    from ehservo.study.figures import warm_up
    warm_up(reuse)
    warm_csv()
    # matplotlib's objects live as long as the worker: keep the garbage collector's passes
    # (and the interpreter's at exit, which the parent waits for) off them
    gc.freeze()


def describe(exc: BaseException) -> str:
    """One line naming an exception: ``ValueError: message``."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_task(task: bytes, reuse: dict | None = None) -> None:
    """Run one task (``pickle.dumps((function, arguments))``, see :class:`ReportWorkers`)."""
    import pickle

    fn, args = pickle.loads(task)
    fn(*args, reuse=reuse)


#: what a worker puts on the ``done`` queue when it finds no task waiting
IDLE = (None, None)


def _serve(todo, done) -> None:
    """A worker: run the tasks of ``todo`` until ``None``, report each on ``done``.

    The figures of one layout are drawn on one reused canvas (``reuse``, owned
    by this loop). A failing task is reported as ``(key, "Type: message")`` and
    the loop goes on. Finding the queue empty, the worker puts :data:`IDLE` on
    ``done`` (once until its next task); the loop ends by itself if the parent
    process is gone.
    """
    import multiprocessing
    import queue

    reuse: dict = {}
    _worker_start(reuse)
    parent = multiprocessing.parent_process()
    said_idle = False
    while True:
        try:
            item = todo.get(timeout=1.0) if said_idle else todo.get_nowait()
        except queue.Empty:
            if not said_idle:
                done.put(IDLE)
                said_idle = True
            elif parent is not None and not parent.is_alive():
                return
            continue
        said_idle = False
        if item is None:
            return
        key, task = item
        try:
            run_task(task, reuse)
        except Exception as exc:
            done.put((key, describe(exc)))
        else:
            done.put((key, None))


class WorkerDied(RuntimeError):
    """A worker process ended while the report was being written."""


class ReportWorkers:
    """Worker processes that run report tasks from one shared queue (made by :func:`report_workers`).

    ``submit(key, function, arguments)`` queues ``function(*arguments, reuse=...)``;
    :meth:`take` hands a task no worker has taken yet to the caller (to run it
    itself, :func:`run_task`); :meth:`idle` counts the workers that have said
    they found the queue empty since the last call; :meth:`results` yields
    ``(key, error)`` as the workers finish, ``error`` being ``None`` or one line.
    """

    def __init__(self, jobs: int) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # new interpreters: no numba threads, no simulation
        self._todo = ctx.Queue()
        self._done = ctx.Queue()
        self._finished: list[tuple[str, str | None]] = []  # results read by idle(), for results()
        self._procs = [ctx.Process(target=_serve, args=(self._todo, self._done), daemon=True,
                                   name=f"ehservo-report-{i + 1}") for i in range(jobs)]
        for proc in self._procs:
            proc.start()

    def submit(self, key: str, fn, args: tuple) -> None:
        """Queue ``fn(*args, reuse=...)`` under ``key`` (pickled here: an unpicklable task fails here)."""
        import pickle

        self._todo.put((key, pickle.dumps((fn, args), protocol=pickle.HIGHEST_PROTOCOL)))

    def take(self) -> tuple[str, bytes] | None:
        """A queued task no worker has taken (``(key, task)``), or ``None``."""
        import queue

        try:
            item = self._todo.get(timeout=0.05)
        except queue.Empty:
            return None
        if item is None:  # pragma: no cover - the sentinels are only queued by close()
            self._todo.put(None)
            return None
        return item

    def idle(self) -> int:
        """How many times a worker has found the queue empty since the last call (does not wait)."""
        import queue

        count = 0
        while True:
            try:
                item = self._done.get_nowait()
            except queue.Empty:
                return count
            if item == IDLE:
                count += 1
            else:
                self._finished.append(item)

    def results(self, keys) -> Iterator[tuple[str, str | None]]:
        """``(key, error)`` of each of ``keys`` as it is done; :class:`WorkerDied` if a worker ended."""
        import queue

        pending = set(keys)
        for key, error in self._finished:
            if key in pending:
                pending.discard(key)
                yield key, error
        self._finished.clear()
        while pending:
            try:
                key, error = self._done.get(timeout=0.2)
            except queue.Empty:
                dead = [p for p in self._procs if not p.is_alive()]
                if dead:
                    raise WorkerDied(f"a report worker process stopped unexpectedly (exit status "
                                     f"{dead[0].exitcode}; killed, or out of memory?)") from None
                continue
            if (key, error) == IDLE:
                continue
            pending.discard(key)
            yield key, error

    def close(self) -> None:
        """Let the workers finish their queue and end; wait for them."""
        for _ in self._procs:
            self._todo.put(None)
        for proc in self._procs:
            proc.join()
        self._release()

    def terminate(self) -> None:
        """Stop the workers now (their tasks are dropped) and wait for them."""
        for proc in self._procs:
            proc.terminate()
        for proc in self._procs:
            proc.join()
        self._todo.cancel_join_thread()  # queued tasks nobody will read
        self._release()

    def _release(self) -> None:
        for q in (self._todo, self._done):
            q.close()
        self._done.cancel_join_thread()


def default_jobs() -> int:
    """Worker processes to use: one per CPU beyond the first, at most two.

    The writing process itself runs tasks too when it has nothing else to do
    (:mod:`ehservo.study.output`), so one CPU means no worker at all.
    """
    import os

    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(0, min(2, cpus - 1))


@contextmanager
def report_workers(jobs: int) -> Iterator[ReportWorkers | None]:
    """``jobs`` worker processes (:class:`ReportWorkers`; ``None`` for ``jobs`` = 0).

    The workers are started at once (``spawn``: new interpreters that load only
    numpy, matplotlib and the figure and CSV code, never the simulation or
    numba's threads; ``ehservo.sim.gtext`` loads its kernel in a worker that writes a CSV), so their start-up overlaps whatever the caller does
    next. On leaving the block normally they finish their queue and end; on an
    exception (Ctrl-C included) they are terminated and joined before the
    exception goes on, so no worker outlives the block or writes into a folder
    being removed.
    """
    if jobs <= 0:
        yield None
        return
    workers = ReportWorkers(jobs)
    try:
        yield workers
    except BaseException:
        workers.terminate()
        raise
    workers.close()
