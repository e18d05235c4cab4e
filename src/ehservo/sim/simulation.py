"""Closed-loop simulation: the Python front end of the compiled loop.

``simulate`` runs one closed loop and records every signal; ``simulate_batch``
runs B parameter sets of the same plant family and controller type in one
compiled call, spread over the cores with ``prange``. The loop itself is
``ehservo.sim.loop``; the entry point of each (plant family, controller) pair is
generated in ``ehservo.sim._kernels`` and compiles on its first use (cached on
disk, in a folder keyed by the hash of the kernel sources: ``ehservo.core.cache``).
"""

from __future__ import annotations

import functools
import json
import math
import os
import platform
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numba
import numpy as np

from ehservo.control.base import Controller
from ehservo.core.budget import COUNT_LIMITS, check_count, check_run_size
from ehservo.model.base import Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim._kernels import KERNELS
from ehservo.sim.blocks import OUTPUTS
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import ESTIMATOR_CLASSES, Estimator, make_estimator
from ehservo.sim.loop import LOOP_LAYOUT, OK as _OK

__all__ = [
    "simulate",
    "simulate_batch",
    "SimulationResult",
    "BatchResult",
    "SimulationError",
    "time_grid",
    "versions",
    "default_estimator",
    "default_daq",
]

# Threading layer of the batch loop. numba's default (OpenMP) pool makes later
# OpenBLAS calls in the same process (scipy's expm, Lyapunov solvers ...) up to
# 200x slower on a 2-core machine; the "workqueue" layer is as fast for this
# loop and leaves BLAS alone. NUMBA_THREADING_LAYER in the environment wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"


class SimulationError(RuntimeError):
    """The integration produced a non-finite value."""


def default_estimator(plant: Plant) -> Estimator:
    """The state source a run on ``plant`` uses unless told otherwise (``plant.default_estimator_name``)."""
    return make_estimator(plant.default_estimator_name)


def default_daq(plant: Plant) -> Daq:
    """The data-acquisition path of a run on ``plant`` unless told otherwise (``plant.default_daq_name``)."""
    return _named_daq(plant.default_daq_name)


@functools.lru_cache(maxsize=8)
def _named_daq(name: str) -> Daq:  # a frozen Daq: one object per name serves every run
    return Daq.bench() if name == "bench" else Daq()


# --------------------------------------------------------------------------- helpers
def time_grid(duration: float, ts: float) -> np.ndarray:
    """Sample instants ``0, ts, ..., duration``; ``ts`` must divide ``duration``.

    Examples
    --------
    >>> time_grid(0.003, 0.001)
    array([0.   , 0.001, 0.002, 0.003])
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: must be finite and > 0 (got {duration!r})")
    if not (math.isfinite(ts) and ts > 0):
        raise ValueError(f"ts: must be finite and > 0 (got {ts!r})")
    steps = duration / ts
    n = round(steps)
    if n < 1 or abs(steps - n) > 1e-9 * max(1.0, steps):
        raise ValueError(f"ts: {ts!r} s does not divide duration {duration!r} s into whole periods")
    return np.arange(n + 1) * ts


@functools.lru_cache(maxsize=1)
def _versions() -> tuple[tuple[str, str], ...]:
    import importlib.metadata as md

    out = [("python", platform.python_version())]
    for dist in ("ehservo", "numpy", "scipy", "numba", "control", "matplotlib"):
        try:
            out.append((dist, md.version(dist)))
        except md.PackageNotFoundError:  # pragma: no cover
            out.append((dist, "not installed"))
    return tuple(out)


def versions() -> dict[str, str]:
    """Versions of ehservo, Python and the numerical dependencies (for ``run.json``)."""
    return dict(_versions())


def _as_rng(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


@dataclass(frozen=True)
class _Prepared:
    """Everything the compiled loop needs for one batch (internal)."""

    t: np.ndarray
    ts: float
    ref: np.ndarray
    r: np.ndarray  # ref[:, 0], contiguous (read-only when cached)
    dist: np.ndarray
    noise: np.ndarray
    nsub: int
    kernels: tuple[Any, Any]
    pp: np.ndarray
    x0: np.ndarray
    cp: np.ndarray
    cs0: np.ndarray
    est_code: int
    ep: np.ndarray
    es0: np.ndarray
    cfg: np.ndarray


# ------------------------------------------------------------------ what repeated calls share
# A tuning run simulates one plant, reference and period thousands of times: the time grid,
# the evaluated reference and the packed arrays are computed once per distinct input (the
# components are frozen dataclasses, hence hashable keys). The compiled loop only reads them;
# a result's t and r are the cached arrays themselves, read-only (the others stay internal).
# A single run's whole preparation is shared the same way (_prepared_one).
@functools.lru_cache(maxsize=64)
def _grid(duration: float, ts: float) -> np.ndarray:
    t = time_grid(duration, ts)
    t.flags.writeable = False  # results share it (never passed to the compiled loop)
    return t


@functools.lru_cache(maxsize=64)
def _zeros(n: int) -> np.ndarray:
    return np.zeros(n)


@functools.lru_cache(maxsize=128)
def _reference_table(reference, duration: float, ts: float) -> np.ndarray:
    t = _grid(duration, ts)
    ref = np.ascontiguousarray(reference.evaluate(t), dtype=np.float64)
    if ref.shape != (t.size, 4) or not np.all(np.isfinite(ref)):
        raise ValueError("reference: evaluate(t) must give finite values of shape (N, 4)")
    return ref


@functools.lru_cache(maxsize=128)
def _reference_column(reference, duration: float, ts: float) -> np.ndarray:
    """The reference position r(t), contiguous and read-only: results share it."""
    r = np.ascontiguousarray(_reference_table(reference, duration, ts)[:, 0])
    r.flags.writeable = False
    return r


@functools.lru_cache(maxsize=4096)
def _pack(component, model: SystemParameters, ts: float) -> np.ndarray:
    return np.ascontiguousarray(component.pack(model, ts), dtype=np.float64)


@functools.lru_cache(maxsize=256)
def _loop_config(kf: float, u_limit: float, daq: Daq) -> np.ndarray:
    return LOOP_LAYOUT.pack({"Kf": kf, "u_limit": u_limit, **daq.packed()})


@functools.lru_cache(maxsize=256)
def _rest(plant: Plant) -> np.ndarray:
    return np.ascontiguousarray(plant.initial_state(), dtype=np.float64)


@functools.lru_cache(maxsize=4096)
def _controller_state(controller: Controller, model: SystemParameters) -> np.ndarray:
    return np.atleast_1d(controller.initial_state(model)) if controller.n_state else np.zeros(1)


def _memo(fn, *key):
    """``fn(*key)`` through its cache, or directly when a key is not hashable."""
    try:
        return fn(*key)
    except TypeError:  # unhashable argument (e.g. a user's reference with array fields)
        return fn.__wrapped__(*key)


def _stack(rows: Sequence[np.ndarray], what: str) -> np.ndarray:
    if len(rows) == 1:  # one member: a (1, n) view, no copy (the loop only reads it)
        return np.asarray(rows[0], dtype=np.float64).reshape(1, -1)
    first = rows[0]
    if all(r is first for r in rows):  # one object broadcast over the batch
        return np.ascontiguousarray(np.broadcast_to(np.asarray(first, dtype=np.float64), (len(rows), len(first))))
    lengths = {len(r) for r in rows}
    if len(lengths) != 1:
        raise ValueError(f"{what}: batch members pack to different lengths {sorted(lengths)}")
    return np.array(rows, dtype=np.float64)


def _each(fn, keys: Sequence[tuple]) -> list[np.ndarray]:
    """``fn(*key)`` of every member's key, once per distinct objects (the same row object for them).

    A batch often repeats one plant or model object; its row is looked up once
    (by the objects' identity: they are alive for the call) instead of hashed per member.
    """
    seen: dict[tuple[int, ...], np.ndarray] = {}
    rows = []
    for key in keys:
        ident = tuple(map(id, key))
        row = seen.get(ident)
        if row is None:
            row = seen[ident] = _memo(fn, *key)
        rows.append(row)
    return rows


@functools.lru_cache(maxsize=128)
def _prepared_one(plant, controller, reference, duration, ts, substeps, estimator, daq, model, u_limit, rng):
    return _prepare([plant], [controller], reference, duration=duration, ts=ts, substeps=substeps,
                    estimator=estimator, daq=daq, models=[model], load=None, x0=None, rng=rng,
                    u_limit=u_limit)


def _shared_seed(daq: Daq, rng):
    """The key a single run's noise is shared by: ``None`` without noise, the seed if it is an
    int; ``False`` when the noise must be drawn anew (a generator, or fresh entropy)."""
    if daq.noise_rms == 0.0:
        return None  # no noise is drawn: the seed does not matter
    return rng if isinstance(rng, int) and not isinstance(rng, bool) else False


def _rows(fn, keys: Sequence[tuple], what: str) -> np.ndarray:
    """:func:`_each`, stacked ``(B, n)``."""
    if len(keys) == 1:  # a single run: nothing to share
        return _stack([_memo(fn, *keys[0])], what)
    return _stack(_each(fn, keys), what)


def _prepare(
    plants: Sequence[Plant],
    controllers: Sequence[Controller],
    reference,
    *,
    duration: float,
    ts: float,
    substeps: int | None,
    estimator: Estimator,
    daq: Daq,
    models: Sequence[SystemParameters],
    load,
    x0,
    rng,
    u_limit: float | None = None,
    kernel_table: dict | None = None,
) -> _Prepared:
    if len({type(p) for p in plants}) != 1:
        raise ValueError("plant: all batch members must be the same plant type")
    if len({type(c) for c in controllers}) != 1:
        raise ValueError("controller: all batch members must be the same controller type")
    t = _memo(_grid, duration, ts)
    plant0 = plants[0]
    nsub = plant0.default_substeps if substeps is None else substeps
    if isinstance(nsub, bool) or not isinstance(nsub, (int, np.integer)) or nsub < 1:
        raise ValueError(f"substeps: must be an integer >= 1 (got {nsub!r})")
    check_count("substeps", int(nsub), COUNT_LIMITS["substeps"], "RK4 sub-steps per period")
    ref = _memo(_reference_table, reference, duration, ts)
    try:
        r = _reference_column(reference, duration, ts)
    except TypeError:  # not hashable: not cached, a fresh column
        r = np.ascontiguousarray(ref[:, 0])
    if load is None:
        dist = _memo(_zeros, t.size)
    elif hasattr(load, "evaluate"):  # a signals.Reference holding forces
        dist = np.ascontiguousarray(load.evaluate(t)[:, 0])
    elif callable(load):
        dist = np.ascontiguousarray(np.broadcast_to(np.asarray(load(t), dtype=np.float64), t.shape))
    else:
        dist = np.full(t.size, float(load))
    noise = _as_rng(rng).standard_normal(t.size) if daq.noise_rms > 0 else _memo(_zeros, t.size)
    if x0 is None:
        x0s = _each(_rest, [(p,) for p in plants])
    else:
        x0 = np.asarray(x0, dtype=np.float64)
        x0s = [x0] * len(plants) if x0.ndim == 1 else list(x0)
    checked = set()  # the rows are alive in x0s: their identities are unique
    for p, x in zip(plants, x0s):
        if (id(p), id(x)) in checked:
            continue
        if np.shape(x) != (p.n_states,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x0: must be {p.n_states} finite values ({', '.join(p.state_names)})")
        checked.add((id(p), id(x)))
    b = len(plants)
    if u_limit is not None and not (u_limit > 0):  # math.inf: no actuator limit
        raise ValueError(f"u_limit: must be > 0 V or inf (got {u_limit!r})")
    cfg = _rows(_loop_config, [(p.params.Kf, m.u0 if u_limit is None else u_limit, daq)
                               for p, m in zip(plants, models)], "loop configuration")
    try:
        kernels = (KERNELS if kernel_table is None else kernel_table)[(plant0.family, controllers[0].name)]
    except KeyError:
        raise ValueError(
            f"controller: no compiled loop for plant family {plant0.family!r} and controller "
            f"{controllers[0].name!r} (register it and run python -m ehservo.sim.codegen)") from None
    if type(estimator) not in ESTIMATOR_CLASSES:
        raise ValueError(f"estimator: {type(estimator).__name__} is not registered in ESTIMATOR_CLASSES")
    return _Prepared(
        t=t,
        ts=float(ts),
        ref=ref,
        r=r,
        dist=dist,
        noise=noise,
        nsub=int(nsub),
        kernels=kernels,
        pp=_rows(_pack, [(p, m, ts) for p, m in zip(plants, models)], "plant"),
        x0=_stack(x0s, "x0"),
        cp=_rows(_pack, [(c, m, ts) for c, m in zip(controllers, models)], "controller"),
        cs0=_rows(_controller_state, [(c, m) for c, m in zip(controllers, models)], "controller state"),
        est_code=ESTIMATOR_CLASSES.index(type(estimator)),
        ep=_rows(_pack, [(estimator, m, ts) for m in models], "estimator"),
        es0=_stack([estimator.initial_state()] * b, "estimator state"),
        cfg=np.ascontiguousarray(cfg),
    )


#: output blocks a workspace keeps (by thread and length; see simulate_batch's ``workspace``)
_WORKSPACE_BLOCKS = 8


def _output_block(b: int, n: int, workspace: dict | None) -> np.ndarray:
    """The ``(2, b, n)`` block for y and u: the workspace's (grown when too small), or from the pool."""
    if workspace is None:
        return OUTPUTS.take((2, b, n))
    key = ("yu", threading.get_ident(), n)
    block = workspace.get(key)
    if block is None or block.shape[1] < b:
        if block is None and len(workspace) >= _WORKSPACE_BLOCKS:
            workspace.pop(next(iter(workspace)))  # the oldest
        block = workspace[key] = np.empty((2, b, n))
    return block[:, :b]


def _logged(full: tuple[int, int], nx: int, n_log: int) -> dict[str, np.ndarray]:
    """The arrays of every other recorded signal, ``full = (B, N)``."""
    return {"y_meas": np.zeros(full), "clamped": np.zeros(full), "x": np.zeros(full + (nx,)),
            "xh": np.zeros(full + (3,)), "log": np.zeros(full + (n_log,))}


@functools.lru_cache(maxsize=64)
def _unlogged(b: int, nx: int, n_log: int) -> dict[str, np.ndarray]:
    """Placeholders of the recorded signals for ``log=False``: the loop never writes them then,
    so calls (and threads) share one set per shape."""
    return _logged((b, 1), nx, n_log)


def _execute(prep: _Prepared, n_log: int, log_full: bool, workspace: dict | None = None) -> dict[str, np.ndarray]:
    b, n, nx = prep.pp.shape[0], prep.t.size, prep.x0.shape[1]
    full = (b, n) if log_full else (b, 1)
    # y and u share one block, reused once its results are gone (ehservo.sim.blocks: fresh
    # memory costs 1.3-2 ms of page faults for a batch of 30 ten-second runs), or the workspace's
    yu = _output_block(b, n, workspace)
    logged = _logged(full, nx, n_log) if log_full else _unlogged(b, nx, n_log)
    out = {"y": yu[0], "u": yu[1], **logged, "fail": np.full(b, _OK, dtype=np.int64)}
    common = (prep.ref, prep.dist, prep.noise, prep.ts, prep.nsub, log_full)
    run_one, run_batch = prep.kernels
    if b == 1:  # a single run: no thread-pool start-up
        out["fail"][0] = run_one(
            prep.pp[0], prep.x0[0], prep.cp[0], prep.cs0[0],
            prep.est_code, prep.ep[0], prep.es0[0], prep.cfg[0], *common,
            out["y"][0], out["y_meas"][0], out["u"][0], out["clamped"][0], out["x"][0],
            out["xh"][0], out["log"][0],
        )
    else:
        run_batch(
            prep.pp, prep.x0, prep.cp, prep.cs0,
            prep.est_code, prep.ep, prep.es0, prep.cfg, *common,
            out["y"], out["y_meas"], out["u"], out["clamped"], out["x"], out["xh"],
            out["log"], out["fail"],
        )
    return out


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class SimulationResult:
    """One closed-loop run.

    Attributes
    ----------
    t, r, y, u, e : ndarray
        Time [s], reference [m], true position [m], controller output after the
        actuator limit [V] and tracking error ``r - y`` [m]. ``t`` and ``r`` are
        read-only: every run of that grid and reference shares them (``.copy()``
        gives one to change).
    signals : dict of str to ndarray
        Every other recorded signal, in CSV column order: controller internals
        (``s``, ``p`` ...), ``clamped`` (1 where the actuator limit engaged),
        ``y_meas`` [m] when the data-acquisition path is not ideal, the
        estimator's ``est_pos, est_vel, est_acc`` [m, m/s, m/s^2] when an
        estimator is used, the plant states (``x_pos`` ...) and the load force
        ``F_L`` [N] when one is applied.
    config : dict
        The full configuration (what ``run.json`` holds).
    reference : object
        The reference signal object.
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    e: np.ndarray
    signals: dict[str, np.ndarray]
    config: dict[str, Any]
    reference: Any = field(repr=False)

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """All columns of ``to_csv`` in order."""
        return {"t": self.t, "r": self.r, "y": self.y, "u": self.u, "e": self.e, **self.signals}

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame``, one column per CSV column (SI; ``attrs["units"]``
        maps each column to its unit, as the CSV header states it). Needs the ``pandas`` extra."""
        from ehservo.core.frames import require_pandas
        from ehservo.sim.timeseries import header, split_header

        pd = require_pandas("SimulationResult")
        frame = pd.DataFrame({k: np.asarray(v) for k, v in self.columns.items()})
        frame.attrs["units"] = dict(split_header(cell) for cell in header(self))
        return frame

    def to_csv(self, path: str | Path) -> Path:
        """Write the time series (SI units, header ``t [s],r [m],y [m],u [V],e [m],...``;
        ``ehservo.sim.timeseries``)."""
        from ehservo.sim.timeseries import write_timeseries_csv

        return write_timeseries_csv(self, path)

    def metrics(self, *, band: float = 0.05, cutoff_hz: float = 50.0) -> dict[str, float | None]:
        """The metrics of docs/equations.md §7 that apply to this reference, as a dict.

        Step-like references give the step metrics, sines the attenuation and
        phase lag (fitted over the whole periods after the first, or over the
        whole record when it holds a single period: ``metrics.sine_fit_start``);
        tracking and effort metrics are always present.
        """
        from ehservo.analysis.select import reference_metrics

        return reference_metrics(self.t, self.y, self.u, self.e, self.reference, band=band, cutoff_hz=cutoff_hz)

    def plot(self, path: str | Path | None = None, *, title: str | None = None):
        """Reference vs output [mm], error [mm] and control [V]; saved to ``path`` if given."""
        from ehservo.sim.plotting import plot_response

        return plot_response(self, path, title=title)

    def write(self, out_dir: str | Path) -> dict[str, Path]:
        """Write ``timeseries.csv``, ``metrics.json``, ``run.json`` and ``response.png``."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        files = {
            "timeseries": self.to_csv(out_dir / "timeseries.csv"),
            "metrics": out_dir / "metrics.json",
            "run": out_dir / "run.json",
            "response": out_dir / "response.png",
        }
        files["metrics"].write_text(json.dumps(self.metrics(), indent=2) + "\n", encoding="utf-8")
        files["run"].write_text(json.dumps(self.config, indent=2) + "\n", encoding="utf-8")
        self.plot(files["response"])
        return files


@dataclass(frozen=True)
class BatchResult:
    """B runs of the same plant and controller types on a common time grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time [s]; read-only (shared by the runs of this grid, see :class:`SimulationResult`).
    r : ndarray, shape (N,)
        Reference position [m]; read-only, as ``t``.
    y, u : ndarray, shape (B, N)
    e : ndarray, shape (B, N)
        Tracking error ``r - y``, computed on first access.
    failed : ndarray of bool, shape (B,)
        True where the integration became non-finite (y, u are NaN from there).
    fail_time : ndarray, shape (B,)
        Time of the first non-finite sample, NaN where the run succeeded.
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    failed: np.ndarray
    fail_time: np.ndarray
    runs: tuple[SimulationResult, ...] = field(default=(), repr=False)

    @functools.cached_property
    def e(self) -> np.ndarray:
        """Tracking error ``r - y`` [m], shape (B, N) (built when first asked for)."""
        return self.r[None, :] - self.y

    def __len__(self) -> int:
        return self.y.shape[0]

    def to_pandas(self):
        """The batch as a long ``pandas.DataFrame``: columns ``run, t, r, y, u, e, failed``, one row per run
        and sample (run-major). Needs the ``pandas`` extra."""
        from ehservo.core.frames import require_pandas

        pd = require_pandas("BatchResult")
        b, n = self.y.shape
        return pd.DataFrame({"run": np.repeat(np.arange(b), n), "t": np.tile(self.t, b),
                             "r": np.tile(self.r, b), "y": self.y.ravel(), "u": self.u.ravel(),
                             "e": self.e.ravel(), "failed": np.repeat(self.failed, n)})

    def __getitem__(self, i: int) -> SimulationResult:
        """The i-th run with all its signals (only when logged)."""
        if not self.runs:
            raise IndexError("run the batch with log=True to get per-run results")
        return self.runs[i]


# --------------------------------------------------------------------------- API
def _load_to_json(load):
    """``run.json`` form of a load: null, newtons, a reference dict, or a description."""
    if load is None or isinstance(load, (int, float)):
        return load
    if hasattr(load, "to_dict"):
        return load.to_dict()
    return f"python callable {load!r}"


def _config(plant, controller, reference, estimator, daq, model, duration, ts, nsub, seed, load):
    return {
        "plant": plant.to_dict(),
        "controller": controller.to_dict(),
        "model": None if model == plant.params else model.to_dict(),
        "estimator": estimator.to_dict(),
        "reference": reference.to_dict(),
        "duration_s": duration,
        "ts_s": ts,
        "substeps": nsub,
        "u0_v": model.u0,
        "daq": daq.to_dict(),
        "load_n": _load_to_json(load),
        "seed": seed,
        "versions": versions(),
    }


def _results(prep, out, plants, controllers, reference, estimator, daq, models, duration, ts, seed, load,
             log: bool):
    t, r = prep.t, prep.r  # shared by later calls (see _memo): read-only when cached
    y = out["y"]
    fail = out["fail"]
    failed = fail != _OK
    if failed.any():
        fail_time = np.where(failed, t[np.clip(fail, 0, t.size - 1)], np.nan)
    else:
        fail_time = np.full(fail.shape, np.nan)
    runs: list[SimulationResult] = []
    if log:
        for i, (plant, ctrl, model) in enumerate(zip(plants, controllers, models)):
            signals: dict[str, np.ndarray] = {}
            for j, name in enumerate(ctrl.signal_names):
                signals[name] = out["log"][i, :, j]
            signals["clamped"] = out["clamped"][i]
            if not daq.is_ideal:
                signals["y_meas"] = out["y_meas"][i]
            if estimator.logs_estimate:
                for j, name in enumerate(("est_pos", "est_vel", "est_acc")):
                    signals[name] = out["xh"][i, :, j]
            for j, name in enumerate(plant.state_names):
                signals[name] = out["x"][i, :, j]
            if load is not None:
                signals["F_L"] = prep.dist
            runs.append(
                SimulationResult(
                    t=t, r=r, y=y[i], u=out["u"][i], e=r - y[i], signals=signals,
                    config=_config(plant, ctrl, reference, estimator, daq, model, duration, ts,
                                   prep.nsub, seed, load),
                    reference=reference,
                )
            )
    return BatchResult(t=t, r=r, y=y, u=out["u"], failed=failed, fail_time=fail_time,
                       runs=tuple(runs))


def simulate_batch(
    plants: Plant | Sequence[Plant],
    controllers: Controller | Sequence[Controller],
    reference,
    *,
    duration: float = 10.0,
    ts: float = 1e-3,
    substeps: int | None = None,
    estimator: Estimator | None = None,
    daq: Daq | None = None,
    model: SystemParameters | Sequence[SystemParameters] | None = None,
    load: float | Any | None = None,
    x0: np.ndarray | None = None,
    rng: int | np.random.Generator | None = 0,
    log: bool = False,
    u_limit: float | None = None,
    workspace: dict | None = None,
) -> BatchResult:
    """Simulate B closed loops in one compiled, multi-core call.

    Parameters
    ----------
    plants, controllers : Plant or Controller, or sequences of them
        One of each per batch member (a single object is broadcast). All plants
        must be of one type, and all controllers of one type.
    reference : Reference
        The position reference (``ehservo.sim.signals``), common to the batch.
    duration, ts : float
        Run length and controller period [s]; ``ts`` must divide ``duration``.
    substeps : int, optional
        Integrator sub-steps per period for nonlinear plants (default: the
        plant's own); linear plants are integrated exactly and ignore it.
    estimator : Estimator, optional
        Source of ``[y, y', y'']`` (default: the plant's own,
        ``default_estimator(plant)``: the true state on linear3, the
        observer on linear5, whose valve-lagged y'' the third-order laws cannot
        take, and on the bench, where only the position is measured).
    daq : Daq, optional
        Sensor, converters, delay (default: ``default_daq(plant)``: ideal on
        linear plants, the 12-bit DAQ with one sample of delay on the bench).
    model : SystemParameters or sequence, optional
        The nominal model the controllers are designed on (default: each plant's
        own parameters); its ``u0`` is the actuator limit.
    load : float, Reference or callable, optional
        External load force F_L(t) [N] for plants that model it (the bench):
        a constant, a ``signals`` reference holding forces (``parse_load``),
        or a function of the time array. Held over each controller period.
    x0 : ndarray, optional
        Initial plant state (default: at rest at 0).
    rng : int or numpy.random.Generator
        Seed of the sensor noise (one sequence shared by the batch: common
        random numbers make candidates comparable).
    log : bool
        Record every internal signal and return per-run ``SimulationResult``
        objects (default False: only y and u, as tuning needs).
    u_limit : float, optional
        The actuator limit the loop clamps the command to [V] (default: the
        design model's ``u0``; ``math.inf`` for none, as in the paper's
        simulation study). The controllers' own designs keep ``u0``.
    workspace : dict, optional
        A dict the caller owns, for a loop that simulates, evaluates and moves
        on (tuning, robustness): ``simulate_batch`` keeps the block that holds
        ``y`` and ``u`` in it and writes the next call of the same length
        there, instead of faulting a fresh block of memory in every call
        (2.4 MB per signal for 30 ten-second runs). The result's ``y`` and
        ``u`` are then views of that block, **overwritten by the next call
        with the same workspace**. Default: fresh arrays.

    Returns
    -------
    BatchResult
    """
    if workspace is not None and not isinstance(workspace, dict):
        raise ValueError(f"workspace: must be a dict or None (got {type(workspace).__name__})")
    if not isinstance(plants, Plant):
        plants = list(plants)
    if not isinstance(controllers, Controller):
        controllers = list(controllers)
    b = max(1 if isinstance(plants, Plant) else len(plants),
            1 if isinstance(controllers, Controller) else len(controllers))
    plants = [plants] * b if isinstance(plants, Plant) else plants
    controllers = [controllers] * b if isinstance(controllers, Controller) else controllers
    if len(plants) != b or len(controllers) != b or b == 0:
        raise ValueError("plants, controllers: need equal, non-zero batch sizes (or single objects)")
    check_run_size(duration, ts, batch=b, states=plants[0].n_states, signals=len(controllers[0].signal_names), log=log)
    if model is None:
        models = [p.params for p in plants]
    elif isinstance(model, SystemParameters):
        models = [model] * b
    else:
        models = list(model)
        if len(models) != b:
            raise ValueError("model: one per batch member")
    estimator = default_estimator(plants[0]) if estimator is None else estimator
    daq = default_daq(plants[0]) if daq is None else daq
    seed = rng if isinstance(rng, (int, type(None))) else "generator"
    seed_key = _shared_seed(daq, rng)
    if b == 1 and load is None and x0 is None and seed_key is not False:
        # a single run's preparation, shared by the calls with the same inputs (see _memo)
        prep = _memo(_prepared_one, plants[0], controllers[0], reference, duration, ts, substeps, estimator,
                     daq, models[0], u_limit, seed_key)
    else:
        prep = _prepare(plants, controllers, reference, duration=duration, ts=ts, substeps=substeps,
                        estimator=estimator, daq=daq, models=models, load=load, x0=x0, rng=rng,
                        u_limit=u_limit)
    out = _execute(prep, len(controllers[0].signal_names), log, workspace)
    return _results(prep, out, plants, controllers, reference, estimator, daq, models, duration, ts,
                    seed, load, log)


def simulate(
    plant: Plant,
    controller: Controller,
    reference,
    *,
    duration: float = 10.0,
    ts: float = 1e-3,
    substeps: int | None = None,
    estimator: Estimator | None = None,
    daq: Daq | None = None,
    model: SystemParameters | None = None,
    load: float | Any | None = None,
    x0: np.ndarray | None = None,
    rng: int | np.random.Generator | None = 0,
    u_limit: float | None = None,
) -> SimulationResult:
    """Simulate one closed loop and record every signal.

    The arguments are those of ``simulate_batch`` for a single member.

    Raises
    ------
    SimulationError
        If the integration became non-finite (the message gives the time).

    Examples
    --------
    >>> from ehservo.model.linear import Linear3Plant
    >>> from ehservo.control import PID
    >>> from ehservo.sim.signals import Step
    >>> res = simulate(Linear3Plant(), PID(kp=5.0), Step(final=0.02, at=0.1), duration=2.0)
    >>> round(float(res.y[-1]) * 1e3, 3)  # mm
    20.0
    """
    batch = simulate_batch(plant, controller, reference, duration=duration, ts=ts, substeps=substeps,
                           estimator=estimator, daq=daq, model=model, load=load, x0=x0, rng=rng,
                           log=True, u_limit=u_limit)
    if batch.failed[0]:
        raise SimulationError(
            f"simulation: the state became non-finite at t = {batch.fail_time[0]:.6g} s "
            f"(unstable loop or too few integrator sub-steps)"
        )
    return batch[0]
