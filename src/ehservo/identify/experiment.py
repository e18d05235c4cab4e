"""The experiment a record came from, and how the model reproduces it.

``Experiment`` names the plant (fixed parameters and start values), the
controller that ran (closed loop) or none (open loop), its estimator, the rig's
DAQ and the controller's design model; ``simulate_experiment`` runs a batch
of plants through it on the record's time grid. ``fit_percent`` is the
NRMSE fit of MATLAB's ``compare``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ehservo.control.base import Controller
from ehservo.control.openloop import OpenLoop
from ehservo.identify.data import Dataset
from ehservo.model.base import Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Estimator
from ehservo.sim.signals import SampledReference, Step
from ehservo.sim.simulation import default_daq, simulate_batch

__all__ = ["Experiment", "simulate_experiment", "fit_percent", "stable_substeps", "rk4_substeps"]


@dataclass(frozen=True)
class Experiment:
    """How the model is driven to reproduce one record.

    Attributes
    ----------
    plant : Plant
        The plant with every fixed parameter at its value (free ones at their start).
    controller : Controller or None
        The controller that ran (closed-loop data, needs ``r``), None for open loop.
    estimator : Estimator or None
        The controller's state source (default: the plant's own).
    daq : Daq or None
        The rig's data-acquisition path (default: the plant's own). The
        simulation keeps its computation delay and drops noise and
        converters: both are in the data, and a quantiser in the simulated
        loop makes the residual piecewise constant in the parameters (the
        finite-difference Jacobian then points the wrong way).
    model : SystemParameters or None
        The nominal parameters the controller and estimator were designed on
        (default: the start plant's; they do not move with the fit).
    substeps : int or None
        RK4 sub-steps (nonlinear plants); None (default): per batch, enough for
        RK4 to be stable on its stiffest member (``stable_substeps``).
    """

    plant: Plant
    controller: Controller | None = None
    estimator: Estimator | None = None
    daq: Daq | None = None
    model: SystemParameters | None = None
    substeps: int | None = None

    @property
    def closed_loop(self) -> bool:
        """True when the loop is closed with ``controller``."""
        return self.controller is not None

    def rig_daq(self) -> Daq:
        """The rig's DAQ: ``daq``, or the plant's default."""
        return self.daq if self.daq is not None else default_daq(self.plant)

    def noiseless_daq(self) -> Daq:
        """The DAQ of the simulation: the rig's delay, no noise, ideal converters."""
        daq = self.rig_daq()
        return Daq(delay_samples=daq.delay_samples)

    def position_noise(self) -> float:
        """Position measurement noise [m rms] of the DAQ: noise and ADC step (uniform)."""
        daq = self.rig_daq()
        q = 2.0 * daq.adc_range / 2.0**daq.adc_bits if daq.adc_bits else 0.0
        return math.sqrt(daq.noise_rms**2 + q * q / 12.0) / self.plant.params.Kf


def simulate_experiment(experiment: Experiment, data: Dataset, plants: Sequence[Plant],
                        channels: Sequence[str] = ("y",), *, noisy: bool = False,
                        rng: int | np.random.Generator | None = 0,
                        ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Simulate ``plants`` through ``experiment`` on the time grid of ``data``.

    Returns ``({channel: array (B, N)}, failed (B,))``; ``channels`` are
    ``y`` (position, m) and the plant states by name (``P1``, ``P2``). By
    default the DAQ is the rig's without noise and ``y`` the true position;
    with ``noisy=True`` the rig's DAQ with its noise (seed ``rng``, one noise
    sequence for the whole batch) and ``y`` the measured position.
    """
    if experiment.closed_loop:
        if data.r is None:
            raise ValueError(f"{data.source}: closed-loop data needs the reference column r")
        controller = experiment.controller
        reference = SampledReference(data.t, data.r, source=data.source)
    else:
        controller = OpenLoop(u=tuple(data.u))
        reference = Step(0.0)
    load = data.load
    load_fn = None if load is None else (lambda t, f=load, tt=data.t: np.interp(t, tt, f))
    stroke = plants[0].params.stroke
    # the mean of the leading samples while the reference has not moved (at most 20, at rest:
    # one noisy sample would offset the start); in open loop the offset is eliminated below
    n0 = 1
    if data.r is not None:
        moved = np.flatnonzero(np.abs(data.r[:20] - data.r[0]) > 1e-6)
        n0 = int(moved[0]) if moved.size else min(20, data.n)
    y0 = float(np.clip(np.mean(data.y[:max(n0, 1)]), -stroke, stroke))
    x0 = np.array([p.initial_state(y0) for p in plants])
    need_states = [c for c in channels if c != "y"]
    daq = experiment.rig_daq() if noisy else experiment.noiseless_daq()
    batch = simulate_batch(
        list(plants), controller, reference, duration=data.duration, ts=data.ts,
        substeps=stable_substeps(experiment, plants, data.ts), estimator=experiment.estimator,
        daq=daq, model=experiment.model or experiment.plant.params,
        load=load_fn, x0=x0, rng=rng, log=bool(need_states) or noisy,
    )
    out = {"y": batch.y}
    if noisy and not daq.is_ideal:
        out["y"] = np.array([run.signals["y_meas"] for run in batch.runs])
    if not experiment.closed_loop:
        # open loop the initial position only shifts the record (the plant integrates): it is a
        # nuisance, eliminated by least squares (each simulated record gets the offset that
        # best matches the data), so that sensor noise on the first samples biases nothing
        out["y"] = out["y"] + np.mean(data.y[None, :] - out["y"], axis=1, keepdims=True)
    for name in need_states:
        out[name] = np.array([run.signals[name] for run in batch.runs])
    return out, batch.failed


def fit_percent(measured: np.ndarray, simulated: np.ndarray) -> float:
    """NRMSE fit [%] as MATLAB's ``compare``: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``."""
    measured = np.asarray(measured, dtype=np.float64)
    simulated = np.asarray(simulated, dtype=np.float64)
    if not np.all(np.isfinite(simulated)):
        return -math.inf
    spread = float(np.linalg.norm(measured - measured.mean()))
    if spread == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(measured - simulated)) / spread)


def stable_substeps(experiment: Experiment, plants: Sequence[Plant], ts: float) -> int | None:
    """RK4 sub-steps for one batch: the experiment's, or on the bench enough for RK4 to be stable.

    The bench refuses a sub-step beyond RK4's stability limit (the run turns
    NaN), and a fit moves ``beta_e``, ``Ksv``, ``mt`` ... far enough to
    cross it; each batched call takes the plant's default sub-steps or,
    when its stiffest member needs more, that many with a 10 % margin
    (``rk4_substeps``). The members of one call (the nominal and its
    perturbed copies) share it. RK4 is the default integrator
    (``ehservo.model.integrator``); the adaptive ``"dp54"`` would need no setting.
    """
    if experiment.substeps is not None:
        return experiment.substeps
    return rk4_substeps(plants, ts)


def rk4_substeps(plants: Sequence[Plant], ts: float) -> int | None:
    """Bench plants: the default sub-steps, or more when the stiffest member needs them; else None."""
    from ehservo.model.bench import RK4_LIMIT, BenchPlant

    if not isinstance(plants[0], BenchPlant):
        return None
    lam = max(p.stiffness(1, 1.0)["h_lambda_max"] for p in plants)
    return max(plants[0].default_substeps, int(math.ceil(1.1 * lam * ts / RK4_LIMIT)))
