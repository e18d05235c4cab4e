"""Closed-loop simulation: the Python front end of the compiled loop.

``simulate`` runs one closed loop and records every signal; ``simulate_batch``
runs B parameter sets of the same plant family and controller type in one
compiled call, spread over the cores with ``prange``. The loop itself is
``ehservo.sim.loop``; the entry point of each (plant family, controller) pair is
generated in ``ehservo.sim._kernels`` and compiles on its first use (cached on
disk, in a folder keyed by the hash of the kernel sources: ``ehservo.core.cache``).

The packing of the loop's inputs and the call into it are ``sim/prepare.py``, the
result objects ``sim/results.py``; both are re-exported here.
"""

from __future__ import annotations

import functools
import platform
from typing import Any, Sequence

import numpy as np

from ehservo.control.base import Controller
from ehservo.core.budget import check_run_size
from ehservo.model.base import Plant
from ehservo.model.integrator import Integrator
from ehservo.model.parameters import SystemParameters
from ehservo.sim.actuator import Actuator
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Estimator, make_estimator
from ehservo.sim.loop import OK as _OK, STOPPED as _STOPPED
# the packing of the loop's inputs and its call (sim/prepare.py) and the result objects
# (sim/results.py); the private names are imported by export/ and the tests from here
from ehservo.sim.prepare import (_controller_state, _execute, _grid, _loop_config, _memo,  # noqa: F401
                                 _prepare, _prepared_one, _reference_column, _reference_table, _shared_seed,
                                 time_grid, with_stop)
from ehservo.sim.results import BatchResult, SimulationResult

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


# --------------------------------------------------------------------------- results


# --------------------------------------------------------------------------- API
def _load_to_json(load):
    """``run.json`` form of a load: null, newtons, a reference dict, or a description."""
    if load is None or isinstance(load, (int, float)):
        return load
    if hasattr(load, "to_dict"):
        return load.to_dict()
    return f"python callable {load!r}"


def _config(plant, controller, reference, estimator, daq, model, duration, ts, integrator, seed, load,
            actuator=None):
    out = {
        "plant": plant.to_dict(),
        "controller": controller.to_dict(),
        "model": None if model == plant.params else model.to_dict(),
        "estimator": estimator.to_dict(),
        "reference": reference.to_dict(),
        "duration_s": duration,
        "ts_s": ts,
        **integrator.to_config(plant.default_substeps),
        "u0_v": model.u0,
        "daq": daq.to_dict(),
        "load_n": _load_to_json(load),
        "seed": seed,
        "versions": versions(),
    }
    if actuator is not None and not actuator.is_off:  # written only when on: the paper's runs are unchanged
        out["actuator"] = actuator.to_dict()
    return out


def _results(prep, out, plants, controllers, reference, estimator, daq, models, duration, ts, seed, load,
             log: bool, actuator=None):
    t, r = prep.t, prep.r  # shared by later calls (see _memo): read-only when cached
    y = out["y"]
    fail = out["fail"]
    stopped = fail <= _STOPPED  # stopped early (stop_above) at sample STOPPED - fail
    failed = (fail != _OK) & ~stopped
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
                                   prep.integrator, seed, load, actuator),
                    reference=reference,
                )
            )
    return BatchResult(t=t, r=r, y=y, u=out["u"], failed=failed, fail_time=fail_time,
                       runs=tuple(runs), stopped=stopped)


def simulate_batch(
    plants: Plant | Sequence[Plant],
    controllers: Controller | Sequence[Controller],
    reference,
    *,
    duration: float = 10.0,
    ts: float = 1e-3,
    substeps: int | None = None,
    integrator: Integrator | str | None = None,
    tol: float | None = None,
    estimator: Estimator | None = None,
    daq: Daq | None = None,
    model: SystemParameters | Sequence[SystemParameters] | None = None,
    load: float | Any | None = None,
    x0: np.ndarray | None = None,
    rng: int | np.random.Generator | None = 0,
    log: bool = False,
    u_limit: float | None = None,
    workspace: dict | None = None,
    actuator: Actuator | None = None,
    stop_above: float | Any | None = None,
    stop_index: str = "iae",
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
        RK4 sub-steps per period (``integrator="rk4"``; default: the plant's
        ``default_substeps``). Given without ``integrator``, it selects
        ``"rk4"``, so earlier calls repeat bit for bit.
    integrator : {"dp54", "rk4"} or Integrator, optional
        How nonlinear plants are integrated over each period
        (``ehservo.model.integrator``): ``"rk4"`` (default) with fixed
        sub-steps, or ``"dp54"``, Dormand-Prince 5(4) with error control. Linear
        plants are integrated exactly and ignore it.
    tol : float, optional
        Error tolerance of ``"dp54"`` relative to each state's scale
        (default ``ehservo.model.integrator.DEFAULT_TOL``; docs/bench.md).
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
    actuator : Actuator, optional
        The actuator-path stage between controller and limit: dead-band inverse and
        integral action (``ehservo.sim.actuator``; extensions beyond the paper).
        Default: off.
    stop_above : float or sequence, optional
        An optimizer's early stop (one value, or one per member; ``inf``: none):
        a member whose error index so far exceeds its value stops at that
        sample (``BatchResult.stopped``; its ``y`` and ``u`` NaN after it). The
        index is the tuning cost's (``stop_index``: ``"iae"``, the trapezoid of
        ``|r - y|`` over the samples, or ``"itae"``, of ``t |r - y|`` with ``t``
        from the run's start), accumulated sample by sample, so a run stops as
        soon as its whole-run index is known to exceed the value. Default: none.
    stop_index : {"iae", "itae"}
        The index ``stop_above`` bounds.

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
        prep = _memo(_prepared_one, plants[0], controllers[0], reference, duration, ts,
                     Integrator.resolve(integrator, substeps, tol), estimator, daq, models[0], u_limit, seed_key,
                     actuator)
    else:
        prep = _prepare(plants, controllers, reference, duration=duration, ts=ts, substeps=substeps,
                        integrator=integrator, tol=tol, estimator=estimator, daq=daq, models=models, load=load,
                        x0=x0, rng=rng, u_limit=u_limit, actuator=actuator)
    if stop_above is not None:
        prep = with_stop(prep, stop_above, stop_index)
    out = _execute(prep, len(controllers[0].signal_names), log, workspace)
    return _results(prep, out, plants, controllers, reference, estimator, daq, models, duration, ts,
                    seed, load, log, actuator)


def simulate(
    plant: Plant,
    controller: Controller,
    reference,
    *,
    duration: float = 10.0,
    ts: float = 1e-3,
    substeps: int | None = None,
    integrator: Integrator | str | None = None,
    tol: float | None = None,
    estimator: Estimator | None = None,
    daq: Daq | None = None,
    model: SystemParameters | None = None,
    load: float | Any | None = None,
    x0: np.ndarray | None = None,
    rng: int | np.random.Generator | None = 0,
    u_limit: float | None = None,
    actuator: Actuator | None = None,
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
                           integrator=integrator, tol=tol, estimator=estimator, daq=daq, model=model, load=load,
                           x0=x0, rng=rng, log=True, u_limit=u_limit, actuator=actuator)
    if batch.failed[0]:
        raise SimulationError(
            f"simulation: the state became non-finite at t = {batch.fail_time[0]:.6g} s "
            f"(unstable loop, or too few RK4 sub-steps)"
        )
    return batch[0]
