"""Where the runs of a study execute: a ``dask.distributed`` cluster, local or remote.

``DaskExecutor`` is a context manager around a ``distributed.Client``:

* default: an in-process ``LocalCluster`` of worker *processes* bound to
  loopback only (127.0.0.1: scheduler, workers and their HTTP endpoints on
  free ports), one per core (``workers=N`` to size it), each worker with one
  Dask thread; the compiled loop of a task gets
  ``cores // workers`` numba threads (``numba.set_num_threads``). Processes,
  not threads: the numba loop holds the GIL, and its "workqueue" thread pool
  must not be entered by two threads of one process at once.
* ``scheduler="tcp://HOST:PORT"``: an existing cluster (``dask scheduler`` +
  ``dask worker`` ..., dask-jobqueue, Kubernetes). A task uses as many numba
  threads as its worker has Dask threads, and the tasks of one worker process
  take turns in the compiled loop (a process-wide lock), so ``--nthreads 1
  --nworkers <cores>`` and ``--nthreads <cores>`` both use every core.

Compiled code: the loop has one numba entry point per plant family and
controller, cached on disk (``cache=True``) under ``EHSERVO_CACHE_DIR``
(``core/cache.py``). A worker process therefore *loads* the kernel on its
first use instead of compiling it (about 2 s instead of a minute or two) --
provided the cache holds it. So the executor warms the cache up before any
work, with the study's (plant, controller) pairs (``warm_with``): for a local
cluster it runs a two-run batch in the calling process *before* the workers
start (a cold kernel is compiled once, not once per worker, and the workers
find it on disk); then it runs the same warm-up on every worker with
``Client.run`` (a remote node loads its cache, or compiles once if it has
none: point the workers' ``EHSERVO_CACHE_DIR`` at a shared path so that one
node's compilation serves all nodes of the same CPU type). The warm-up times
are reported (``ExecutorInfo``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

__all__ = ["DaskExecutor", "ExecutorInfo", "warm_up", "set_numba_threads", "check_address"]

_SCHEMES = ("tcp://", "tls://", "ucx://", "ws://", "wss://")


def check_address(address: str) -> str:
    """A scheduler address ``tcp://HOST:PORT`` (or tls, ucx, ws, wss); ``ValueError`` otherwise.

    ``inproc://`` is refused: it names a scheduler inside another process's memory, which a
    command cannot reach.
    """
    example = "tcp://127.0.0.1:8786"
    if not isinstance(address, str) or not address.startswith(_SCHEMES):
        if isinstance(address, str) and address.startswith("inproc://"):
            raise ValueError(f"scheduler: {address} is a scheduler inside another process; give a network "
                             f"address such as {example}")
        raise ValueError(f"scheduler: must be an address such as {example} (got {address!r})")
    host, sep, port = address.split("://", 1)[1].rpartition(":")
    if not (sep and host and "/" not in host and port.isdigit() and 0 < int(port) < 65536):
        raise ValueError(f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {example} "
                         f"(got {address!r})")
    return address


def set_numba_threads(n: int | None) -> int:
    """Set the numba threads of this process (at most its pool size); return the count used."""
    import numba

    if n is None:
        return numba.get_num_threads()
    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(n)
    return n


def warm_up(numba_threads: int | None = None, pairs: Sequence[tuple[Any, Any]] | None = None) -> float:
    """Run a two-member batch of each (plant, controller) pair, loading or compiling its
    kernel (default: linear3 with PID); a plant with a ``warm_up(controller)`` method (a plant
    factory of ``ehservo.robust.study``, e.g. an FMU) warms itself. Seconds taken."""
    from ehservo.control import PID
    from ehservo.model.linear import Linear3Plant
    from ehservo.sim.signals import Step
    from ehservo.sim.simulation import simulate_batch

    t0 = time.perf_counter()
    set_numba_threads(numba_threads)
    for plant, controller in pairs or [(Linear3Plant(), PID(kp=1.0))]:
        if hasattr(plant, "warm_up"):
            plant.warm_up(controller)
            continue
        simulate_batch([plant, plant], controller, Step(0.001), duration=0.004, ts=1e-3)
    return time.perf_counter() - t0


@dataclass(frozen=True)
class ExecutorInfo:
    """What a study ran on (written to ``summary.json``)."""

    kind: str  # "local" or "remote"
    address: str
    n_workers: int
    nthreads: int
    numba_threads: int | None
    startup_s: float
    warmup_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"kind": self.kind, "address": self.address, "n_workers": self.n_workers,
                "nthreads": self.nthreads, "numba_threads_per_task": self.numba_threads,
                "startup_s": self.startup_s, "warmup_s": self.warmup_s}


def quiet_worker_logs() -> None:
    """In a local cluster's worker: its ``distributed`` loggers report only critical events
    (not the heartbeat tracebacks of a worker outliving its terminated scheduler)."""
    import logging

    logging.getLogger("distributed").setLevel(logging.CRITICAL)


class DaskExecutor:
    """Run tasks on a Dask cluster (module docstring). Use as a context manager.

    Parameters
    ----------
    workers : int, optional
        Size of the local cluster (default: the number of cores).
    scheduler : str, optional
        Address of an existing scheduler; then ``workers`` must be None.
    warm : bool
        Warm the numba cache up before the first task (default True).
    warm_with : sequence of (Plant, Controller), optional
        The pairs whose kernels the warm-up loads (one compiled entry point
        per plant family and controller; default linear3 with PID).
    numba_threads : int, optional
        Numba threads per task of a local cluster (default ``cores // workers``).
    """

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None,
                 warm: bool = True, numba_threads: int | None = None,
                 warm_with: Sequence[tuple[Any, Any]] | None = None) -> None:
        if scheduler is not None and workers is not None:
            raise ValueError("workers: size a local cluster only; a --scheduler has its own workers")
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers: must be an integer >= 1 (got {workers!r})")
        self.scheduler = check_address(scheduler) if scheduler is not None else None
        self.workers = workers
        self.warm = warm
        self.warm_with = list(warm_with) if warm_with is not None else None
        self.client = None
        self.cluster = None
        self.info: ExecutorInfo | None = None
        self.numba_threads: int | None = numba_threads

    # ------------------------------------------------------------------ lifetime
    def __enter__(self) -> "DaskExecutor":
        from distributed import Client, LocalCluster

        t0 = time.perf_counter()
        warmup: dict[str, float] = {}
        if self.scheduler is None:
            cores = os.cpu_count() or 1
            n = self.workers if self.workers is not None else cores
            if self.numba_threads is None:
                self.numba_threads = max(1, cores // n)
            if self.warm:
                warmup["client"] = warm_up(None, self.warm_with)
            env = {"OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1"),
                   "NUMBA_NUM_THREADS": str(self.numba_threads)}
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        host="127.0.0.1", dashboard_address="127.0.0.1:0", env=env)
            self.client = Client(self.cluster)
            # the workers' own logs: when this process ends on a signal, a worker whose scheduler
            # vanished logs a heartbeat traceback on the terminal before it dies; task errors
            # reach this process through their futures, so the workers log only critical events
            self.client.run(quiet_worker_logs)
            kind, address = "local", self.cluster.scheduler_address
        else:
            self.client = Client(self.scheduler, timeout="30s")
            kind, address = "remote", self.scheduler
        try:
            if self.warm:
                threads = self.numba_threads
                warmup.update(self.client.run(warm_up, threads, self.warm_with))
            workers = self.client.scheduler_info(n_workers=-1)["workers"]
            if not workers:
                raise ValueError(f"scheduler: {address} has no workers")
        except BaseException:
            self.close()
            raise
        self.info = ExecutorInfo(
            kind=kind, address=address, n_workers=len(workers),
            nthreads=sum(w["nthreads"] for w in workers.values()),
            numba_threads=self.numba_threads, startup_s=time.perf_counter() - t0, warmup_s=warmup,
        )
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the client and, if this executor started it, the local cluster."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    # ------------------------------------------------------------------ work
    def map_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Run ``fn(job)`` for every job as Dask tasks; yield ``(job index, result)`` as they finish.

        A task that raised (or whose workers died, ``KilledWorker``) yields
        its exception instead of a result, so that the caller can account
        for the task's work (``fn`` is expected to catch the failures of
        single runs itself and report them in its result).
        """
        from distributed import as_completed

        if self.client is None:
            raise RuntimeError("executor: use it as a context manager (with DaskExecutor() as ex: ...)")
        futures = self.client.map(fn, list(jobs), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                try:
                    value = future.result()
                except Exception as exc:  # noqa: BLE001 - reported to the caller per task
                    value = exc
                yield index[future.key], value
        finally:
            for future in futures:
                future.release()
