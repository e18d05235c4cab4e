"""What the compiled loop reads, and the call into it (internal to ``sim/simulation.py``).

``_prepare`` turns plants, controllers, a reference, an estimator and a DAQ into the packed
float64 arrays of the generated kernels (``ehservo.sim._kernels``), memoised per distinct
input; ``_execute`` runs one batch through ``run_one`` / ``run_batch`` into output blocks
reused between calls (``ehservo.sim.blocks``). :func:`time_grid` is re-exported by
:mod:`ehservo.sim.simulation`.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numba
import numpy as np

from ehservo.control.base import Controller
from ehservo.core.budget import COUNT_LIMITS, check_count
from ehservo.model.base import Plant
from ehservo.model.integrator import Integrator
from ehservo.model.parameters import SystemParameters
from ehservo.sim.compile_wait import before_first_call
from ehservo.sim._kernels import KERNELS
from ehservo.sim.actuator import Actuator
from ehservo.sim.blocks import OUTPUTS
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import ESTIMATOR_CLASSES, Estimator
from ehservo.sim.loop import LOOP_LAYOUT, OK as _OK

__all__ = ["time_grid"]


# Threading layer of the batch loop. numba's default (OpenMP) pool makes later
# OpenBLAS calls in the same process (scipy's expm, Lyapunov solvers ...) up to
# 200x slower on a 2-core machine; the "workqueue" layer is as fast for this
# loop and leaves BLAS alone. NUMBA_THREADING_LAYER in the environment wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"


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
    integrator: Integrator
    integ: np.ndarray  # the integrator array the plant's step kernel reads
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


#: the stage of a run without one (``ehservo.sim.actuator``)
_OFF = Actuator()


@functools.lru_cache(maxsize=64)
def _integrator_array(integrator: Integrator, default_substeps: int) -> np.ndarray:
    return integrator.pack(default_substeps)


@functools.lru_cache(maxsize=256)
def _loop_config(kf: float, u_limit: float, daq: Daq, actuator: Actuator) -> np.ndarray:
    return LOOP_LAYOUT.pack({"Kf": kf, "u_limit": u_limit, **daq.packed(), **actuator.packed(u_limit),
                             "stop_above": math.inf, "stop_itae": 0.0})


#: the error indices the loop's early stop accumulates (``simulate_batch(stop_above=...)``)
STOP_INDICES = ("iae", "itae")


def with_stop(prep: "_Prepared", stop_above, stop_index: str) -> "_Prepared":
    """``prep`` with each member's early stop set (``simulate_batch``, ``stop_above``)."""
    if stop_index not in STOP_INDICES:
        raise ValueError(f"stop_index: must be one of {', '.join(STOP_INDICES)} (got {stop_index!r})")
    b = prep.cfg.shape[0]
    try:
        stop = np.broadcast_to(np.asarray(stop_above, dtype=float), (b,))
    except (TypeError, ValueError):
        raise ValueError(f"stop_above: needs a number or one per batch member ({b}) (got {stop_above!r})") from None
    if np.isnan(stop).any():
        raise ValueError("stop_above: must not be NaN (inf: no stop)")
    cfg = prep.cfg.copy()  # the rows may be shared with other calls (_loop_config)
    cfg[:, LOOP_LAYOUT.index("stop_above")] = stop
    cfg[:, LOOP_LAYOUT.index("stop_itae")] = 1.0 if stop_index == "itae" else 0.0
    return replace(prep, cfg=cfg)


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
def _prepared_one(plant, controller, reference, duration, ts, integrator, estimator, daq, model, u_limit, rng,
                  actuator=None):
    return _prepare([plant], [controller], reference, duration=duration, ts=ts, integrator=integrator,
                    estimator=estimator, daq=daq, models=[model], load=None, x0=None, rng=rng,
                    u_limit=u_limit, actuator=actuator)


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
    substeps: int | None = None,
    integrator: Integrator | str | None = None,
    tol: float | None = None,
    estimator: Estimator,
    daq: Daq,
    models: Sequence[SystemParameters],
    load,
    x0,
    rng,
    u_limit: float | None = None,
    kernel_table: dict | None = None,
    actuator: Actuator | None = None,
) -> _Prepared:
    if len({type(p) for p in plants}) != 1:
        raise ValueError("plant: all batch members must be the same plant type")
    if len({type(c) for c in controllers}) != 1:
        raise ValueError("controller: all batch members must be the same controller type")
    t = _memo(_grid, duration, ts)
    plant0 = plants[0]
    integ = Integrator.resolve(integrator, substeps, tol)
    if integ.substeps is not None:
        check_count("substeps", int(integ.substeps), COUNT_LIMITS["substeps"], "RK4 sub-steps per period")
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
    stage = _OFF if actuator is None else actuator
    cfg = _rows(_loop_config, [(p.params.Kf, m.u0 if u_limit is None else u_limit, daq, stage)
                               for p, m in zip(plants, models)], "loop configuration")
    try:
        family = plant0.loop_family(integ.method)
        kernels = (KERNELS if kernel_table is None else kernel_table)[(family, controllers[0].name)]
    except KeyError:
        raise ValueError(
            f"controller: no compiled loop for plant family {family!r} and controller "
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
        integrator=integ,
        integ=_memo(_integrator_array, integ, plant0.default_substeps),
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
    common = (prep.ref, prep.dist, prep.noise, prep.ts, prep.integ, log_full)
    run_one, run_batch = prep.kernels
    kernel = run_one if b == 1 else run_batch
    if not getattr(kernel, "signatures", True):  # its first call here: numba compiles (or loads) it now
        before_first_call(kernel.py_func.__name__)  # a second process may be compiling it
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
