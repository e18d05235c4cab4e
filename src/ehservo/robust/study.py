"""Monte Carlo robustness study: one controller, designed on the nominal model, on many plants.

``run_study(spec)`` draws the design (``design.sample_design``), cuts it into
chunks of ``chunk_size`` consecutive samples, runs every chunk as one Dask task
(``run_chunk``: one ``simulate_batch(..., log=False)`` per noise seed in the
chunk) and assembles a table with exactly one row per sample, in sample order:

    sample, noise_seed, <each varied parameter, SI>, failed, reason, fail_time_s,
    <metrics of SimulationResult.metrics()>, clamp_fraction

The controller (and the estimator) are always designed on the *nominal* model
(``spec.model``, default the base plant's parameters): ``simulate_batch`` gets
``model=nominal`` for every member while the plant of each member carries the
sampled parameters -- the situation of a controller tuned on Table 1 meeting a
real cylinder.

A sample fails, and its row says why (``reason``) with its parameters kept, when

* its parameters are invalid (a normal draw below zero, ``static_force`` below
  ``coulomb_force`` ...): ``invalid parameters: <the ValueError>``;
* the closed loop became non-finite (an unstable draw, RK4 beyond its step
  limit on a stiff bench): ``non-finite state at t = ... s``;
* building or simulating it raised: ``error: <exception>``;
* its Dask task failed as a whole (a worker died repeatedly, ``KilledWorker``):
  ``task error: <exception>`` for every sample of that chunk.

A plant that is not one of ehservo's compiled models (an FMU, ``ehservo.robust.fmu``) is a
*plant factory*: it makes its samples itself, ``plant.sample(space, values, spec)``, and runs
them, ``plant.simulate_samples(plants, spec, seed)`` returning a ``BatchResult`` (failed runs
marked), in place of ``space.apply`` and ``simulate_batch``; ``plant.run_config(spec, values,
seed)`` gives a worst case's ``run.json`` and ``plant.warm_up(controller)`` warms a worker
(``executor.warm_up``). A plant has these methods or none.

Failed rows have NaN metrics. Every row is computed independently of the
others (one noise sequence per seed, the batch members do not interact), so
the table is bit-identical whatever the chunk size and the number of workers.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ehservo.control.base import Controller
from ehservo.model.base import Plant
from ehservo.model.integrator import Integrator
from ehservo.model.parameters import SystemParameters
from ehservo.robust.design import Design, sample_design
from ehservo.robust.executor import DaskExecutor, ExecutorInfo, set_numba_threads
from ehservo.robust.uncertainty import UncertaintySpace
from ehservo.sim.actuator import Actuator
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Estimator
from ehservo.sim.simulation import SimulationResult, default_daq, default_estimator, simulate_batch

__all__ = ["StudySpec", "ChunkJob", "ChunkResult", "StudyResult", "run_chunk", "run_study",
           "make_jobs", "sample_plant", "metric_names", "BASE_COLUMNS"]

#: columns before the parameters and the metrics
BASE_COLUMNS = ("sample", "noise_seed")
_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)
# the tasks of one worker process take turns in the compiled loop (its thread
# pool is per process and must not be entered by two threads at once)
_LOOP_LOCK = threading.Lock()


@dataclass(frozen=True)
class StudySpec:
    """What a robustness study runs.

    Parameters
    ----------
    plant : Plant
        The base plant; its parameters are the nominal ones.
    controller : Controller
        The controller under test (designed on ``model``).
    reference : Reference
        Position reference of every run.
    space : UncertaintySpace
        What varies.
    samples, seed : int
        Sample size and seed of the design.
    method : {"sobol", "lhs"}
        Design (``design.sample_design``).
    noise_seeds : int
        Number of distinct sensor-noise seeds.
    duration, ts, substeps, integrator, tol, estimator, daq, load
        As for ``simulate_batch``.
    model : SystemParameters, optional
        Nominal design model (default the base plant's parameters).
    chunk_size : int
        Samples per Dask task.
    actuator : Actuator, optional
        The actuator-path stage of every run (``ehservo.sim.actuator``; default none).
    """

    plant: Plant
    controller: Controller
    reference: Any
    space: UncertaintySpace
    samples: int
    seed: int = 1
    method: str = "sobol"
    noise_seeds: int = 1
    duration: float = 10.0
    ts: float = 1e-3
    substeps: int | None = None
    integrator: str | None = None
    tol: float | None = None
    estimator: Estimator | None = None
    daq: Daq | None = None
    load: Any = None
    model: SystemParameters | None = None
    chunk_size: int = 250
    actuator: Actuator | None = None

    def __post_init__(self) -> None:
        for name in ("samples", "chunk_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1 (got {value!r})")
        Integrator.resolve(self.integrator, self.substeps, self.tol)  # a bad option fails here

    @property
    def nominal(self) -> SystemParameters:
        """The design model."""
        return self.model if self.model is not None else self.plant.params

    @property
    def integrator_used(self) -> Integrator:
        """The integrator of the runs (``Integrator.resolve`` of the options)."""
        return Integrator.resolve(self.integrator, self.substeps, self.tol)

    @property
    def estimator_used(self) -> Estimator:
        """The state source (the plant's default unless given)."""
        return self.estimator if self.estimator is not None else default_estimator(self.plant)

    @property
    def daq_used(self) -> Daq:
        """The data-acquisition path (the plant's default unless given)."""
        return self.daq if self.daq is not None else default_daq(self.plant)


@dataclass(frozen=True)
class ChunkJob:
    """One task: samples ``start .. start + len(values) - 1`` of a study."""

    spec: StudySpec
    start: int
    values: np.ndarray
    noise_seeds: np.ndarray
    numba_threads: int | None = None


@dataclass(frozen=True)
class ChunkResult:
    """What a task returns: per-sample outcomes of its chunk, in order."""

    start: int
    failed: np.ndarray
    reason: list[str]
    fail_time: np.ndarray
    metrics: dict[str, np.ndarray]
    sim_time: float
    task_time: float
    worker: str = ""


def sample_plant(spec: StudySpec, values: Sequence[float]) -> Plant:
    """The plant of one sample (``ValueError`` if its parameters are invalid)."""
    if hasattr(spec.plant, "sample"):  # a plant factory (module docstring)
        return spec.plant.sample(spec.space, values, spec)
    plant = spec.space.apply(spec.plant, values)
    plant.pack(spec.nominal, spec.ts)  # derived quantities (orifice, stiffness) are checked here
    return plant


def _metric_row(spec: StudySpec, t, r, y, u) -> dict[str, float]:
    """Metrics of one successful run: ``SimulationResult.metrics`` plus the clamp fraction."""
    res = SimulationResult(t=t, r=r, y=y, u=u, e=r - y, signals={}, config={}, reference=spec.reference)
    out = {k: (np.nan if v is None else float(v)) for k, v in res.metrics().items()}
    u0 = spec.nominal.u0
    out["clamp_fraction"] = float(np.mean(np.abs(u) >= u0 * (1.0 - 1e-12)))
    return out


def metric_names(spec: StudySpec) -> tuple[str, ...]:
    """The metric columns a study of ``spec`` will have, known before any run (for checking
    ``--rank-metric``): those of a short synthetic record of the same reference."""
    t = np.linspace(0.0, spec.duration, 201)
    r = spec.reference.evaluate(t)[:, 0] if hasattr(spec.reference, "evaluate") else np.zeros_like(t)
    return tuple(_metric_row(spec, t, r, r, np.zeros_like(t)))


def _simulate(spec: StudySpec, plants: list[Plant], seed: int):
    if hasattr(spec.plant, "simulate_samples"):  # a plant factory (module docstring)
        return spec.plant.simulate_samples(plants, spec, seed)
    return simulate_batch(
        plants, spec.controller, spec.reference, duration=spec.duration, ts=spec.ts,
        integrator=spec.integrator_used, estimator=spec.estimator, daq=spec.daq, model=spec.nominal,
        load=spec.load, rng=int(seed), log=False, actuator=spec.actuator,
    )


def run_chunk(job: ChunkJob) -> ChunkResult:
    """Run one chunk (a Dask task; also callable directly). Never raises for a sample's fault."""
    t_task = time.perf_counter()
    spec = job.spec
    m = len(job.values)
    failed = np.zeros(m, dtype=bool)
    reason = [""] * m
    fail_time = np.full(m, np.nan)
    rows: list[dict[str, float] | None] = [None] * m
    plants: dict[int, Plant] = {}
    for i, values in enumerate(job.values):
        try:
            plants[i] = sample_plant(spec, values)
        except _ERRORS as exc:
            failed[i], reason[i] = True, f"invalid parameters: {exc}"
    sim_time = 0.0
    for seed in np.unique(job.noise_seeds):
        members = [i for i in range(m) if job.noise_seeds[i] == seed and i in plants]
        if not members:
            continue
        with _LOOP_LOCK:
            set_numba_threads(job.numba_threads if job.numba_threads is not None else _worker_threads())
            t0 = time.perf_counter()
            groups = _run_members(spec, plants, members, int(seed))
            sim_time += time.perf_counter() - t0
        for group, batch, error in groups:
            for k, i in enumerate(group):
                if error is not None:
                    failed[i], reason[i] = True, f"error: {error}"
                elif batch.failed[k]:
                    failed[i], fail_time[i] = True, float(batch.fail_time[k])
                    reason[i] = f"non-finite state at t = {fail_time[i]:.6g} s"
                else:
                    rows[i] = _metric_row(spec, batch.t, batch.r, batch.y[k], batch.u[k])
    names: list[str] = []
    for row in rows:  # the keys of SimulationResult.metrics, in its order
        names += [k for k in (row or {}) if k not in names]
    metrics = {k: np.array([row.get(k, np.nan) if row is not None else np.nan for row in rows])
               for k in names}
    return ChunkResult(start=job.start, failed=failed, reason=reason, fail_time=fail_time,
                       metrics=metrics, sim_time=sim_time, task_time=time.perf_counter() - t_task,
                       worker=_worker_name())


def _run_members(spec: StudySpec, plants: dict[int, Plant], members: list[int], seed: int):
    """``[(members, batch, error)]``: one batch, or one run each if the batch raised."""
    try:
        return [(members, _simulate(spec, [plants[i] for i in members], seed), None)]
    except _ERRORS as exc:
        if len(members) == 1:
            return [(members, None, f"{type(exc).__name__}: {exc}")]
    out = []
    for i in members:  # isolate the member that makes the batch raise
        out.extend(_run_members(spec, plants, [i], seed))
    return out


def _worker_threads() -> int | None:
    try:
        from distributed import get_worker

        return int(get_worker().state.nthreads)
    except (ImportError, ValueError, AttributeError):
        return None


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError, AttributeError):
        return "local"


# --------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class StudyResult:
    """A finished study.

    Attributes
    ----------
    spec : StudySpec
    design : Design
    columns : dict of str to ndarray
        The table, one entry per column, ``spec.samples`` rows in sample order.
    metric_names : tuple of str
        The metric columns.
    wall_time : float
        Seconds from the first task submitted to the last result.
    executor : ExecutorInfo or None
    task_times, sim_times : ndarray
        Per chunk: wall time of the task and of its simulations inside it [s].
    """

    spec: StudySpec
    design: Design
    columns: dict[str, np.ndarray]
    metric_names: tuple[str, ...]
    wall_time: float
    executor: ExecutorInfo | None = None
    task_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sim_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_failed(self) -> int:
        """Failed samples."""
        return int(np.count_nonzero(self.columns["failed"]))

    @property
    def runs_per_s(self) -> float:
        """Samples per second of wall time."""
        return self.spec.samples / self.wall_time if self.wall_time > 0 else float("nan")

    def to_pandas(self):
        """The table (``samples.parquet``'s columns) as a ``pandas.DataFrame``; needs the ``pandas`` extra."""
        from ehservo.core.frames import require_pandas

        return require_pandas("StudyResult").DataFrame({k: np.asarray(v) for k, v in self.columns.items()})

    def to_arrow(self):
        """The table as a ``pyarrow.Table``."""
        import pyarrow as pa

        return pa.table({k: pa.array(v) for k, v in self.columns.items()})


def _lost_chunk(job: ChunkJob, exc: Exception) -> ChunkResult:
    m = len(job.values)
    return ChunkResult(start=job.start, failed=np.ones(m, dtype=bool),
                       reason=[f"task error: {type(exc).__name__}: {exc}"] * m,
                       fail_time=np.full(m, np.nan), metrics={}, sim_time=0.0, task_time=0.0)


def make_jobs(spec: StudySpec, design: Design, numba_threads: int | None = None) -> list[ChunkJob]:
    """Cut the design into chunks of ``spec.chunk_size`` consecutive samples."""
    return [ChunkJob(spec=spec, start=s, values=design.values[s:s + spec.chunk_size],
                     noise_seeds=design.noise_seeds[s:s + spec.chunk_size], numba_threads=numba_threads)
            for s in range(0, len(design), spec.chunk_size)]


def _assemble(spec: StudySpec, design: Design, results: dict[int, ChunkResult]):
    n = len(design)
    seen = np.zeros(n, dtype=np.int64)
    failed = np.zeros(n, dtype=bool)
    reason = np.empty(n, dtype=object)
    fail_time = np.full(n, np.nan)
    names: list[str] = []
    for res in results.values():
        names += [k for k in res.metrics if k not in names]
    metrics = {k: np.full(n, np.nan) for k in names}
    for res in results.values():
        sl = slice(res.start, res.start + len(res.failed))
        seen[sl] += 1
        failed[sl], reason[sl], fail_time[sl] = res.failed, res.reason, res.fail_time
        for k, v in res.metrics.items():
            metrics[k][sl] = v
    if not np.all(seen == 1):
        bad = np.flatnonzero(seen != 1)
        raise RuntimeError(f"study: samples {bad[:10].tolist()} were computed {seen[bad[:10]].tolist()} times")
    columns: dict[str, np.ndarray] = {"sample": np.arange(n, dtype=np.int64), "noise_seed": design.noise_seeds}
    for j, name in enumerate(spec.space.names):
        columns[name] = design.values[:, j]
    columns.update({"failed": failed, "reason": reason.astype(str), "fail_time_s": fail_time})
    columns.update(metrics)
    return columns, tuple(names)


def run_study(spec: StudySpec, executor: DaskExecutor | None = None, *,
              progress: Callable[[int, int], Any] | None = None) -> StudyResult:
    """Run a robustness study on a Dask executor (module docstring).

    Parameters
    ----------
    spec : StudySpec
    executor : DaskExecutor, optional
        An entered executor; default a local cluster sized to the cores,
        started and closed here.
    progress : callable, optional
        ``progress(done, total)`` after every finished chunk (runs).
    """
    design = sample_design(spec.space, spec.samples, seed=spec.seed, method=spec.method,
                           noise_seeds=spec.noise_seeds)
    if executor is None:
        with DaskExecutor(warm_with=[(spec.plant, spec.controller)]) as ex:
            return run_study(spec, ex, progress=progress)
    jobs = make_jobs(spec, design, executor.numba_threads)
    results: dict[int, ChunkResult] = {}
    done = 0
    t0 = time.perf_counter()
    for i, res in executor.map_unordered(run_chunk, jobs):
        if i in results:
            raise RuntimeError(f"study: chunk {i} returned twice")
        if isinstance(res, Exception):  # the task itself failed: its samples fail, with the reason
            res = _lost_chunk(jobs[i], res)
        results[i] = res
        done += len(res.failed)
        if progress is not None:
            progress(done, spec.samples)
    wall = time.perf_counter() - t0
    columns, names = _assemble(spec, design, results)
    order = sorted(results)
    return StudyResult(spec=spec, design=design, columns=columns, metric_names=names, wall_time=wall,
                       executor=executor.info,
                       task_times=np.array([results[i].task_time for i in order]),
                       sim_times=np.array([results[i].sim_time for i in order]))
