"""The regime a run operates in: inside the DSVSC's guarantee? does the SMC switch? clamped?

For every (case, controller) run :func:`run_regime` reports what decides whether the
comparison is the paper's comparison (``docs/reproduce.md``, "The regime"):

* DSVSC: the guaranteed level ``c_max``, the largest guaranteed step, the level
  ``V(x0) / c_max`` of the initial error state (<= 1: the run starts inside the
  guaranteed ellipsoid), the largest level reached in the run (the continuous-time
  guarantee keeps it <= the start; the sampled, noisy loop may exceed it), and the share of the ``p l`` term in the feedback
  ``v = -(k + p l)^T x`` (RMS ratio ``rms(p l^T x) / rms(v)``);
* DSVSC, issue 21: the range ``[p_min, p_max]`` the selection parameter took in the run, its
  bound ``P``, the interval of ``p`` on which the frozen law ``A - B (k + p l)^T`` is Hurwitz
  (:func:`ehservo.control.dsvsc_design.frozen_hurwitz_interval`) and the largest real part of the
  frozen law's eigenvalues over the run's range of ``p`` (> 0: the run visits frozen laws that are
  unstable on their own; the Lyapunov identity of docs/dsvsc.md §3 does not need them stable, the
  sampled, observed loop has no such guarantee);
* SMC family: the switching amplitude ``eps / b`` [V];
* every run: the clamp share (samples at the actuator limit) and the gains that sit on
  a bound of the search box of the tuning that produced them (from the tuned file).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = ["run_regime", "REGIME_KEYS"]

#: keys of a run's regime record, in the order of the report's table
REGIME_KEYS = ("level_start", "level_max", "c_max", "max_step_m", "step_limit_m", "step_constraint_met", "pl_share", "p_min", "p_max", "p_bound",
               "hurwitz_p", "frozen_worst_real", "frozen_worst_p", "switching_v", "clamp_share_pct",
               "peak_command_v", "on_bound")


def _error_state(result: Any, reference: Any, kf: float) -> np.ndarray | None:
    """Volt-scale error state ``x = Kf [r, r', r''] - xh`` the controller saw, shape (N, 3)."""
    sig = result.signals
    names = (("est_pos", "est_vel", "est_acc"), ("x_pos", "x_vel", "x_acc"))
    for triple in names:
        if all(n in sig for n in triple):
            xh = np.column_stack([sig[n] for n in triple])
            rd = np.asarray(reference.evaluate(result.t))[:, :3]
            return kf * (rd - xh)
    return None


def initial_error(reference: Any, kf: float) -> np.ndarray:
    """The error state the DSVSC starts from, the plant at rest at the reference's initial value.

    A step: ``Kf [final - initial, 0, 0]`` at the step instant; a sine (or any
    reference from t = 0): ``Kf [r(0) - r0, r'(0), r''(0)]`` with ``r0`` the
    plant's rest position (the reference's offset).
    """
    if getattr(reference, "kind", "") in ("step", "smoothstep"):
        return kf * np.array([reference.final_value - reference.initial, 0.0, 0.0])
    r = np.asarray(reference.evaluate(np.array([0.0])))[0, :3]
    return kf * (r - np.array([getattr(reference, "offset", 0.0), 0.0, 0.0]))


def run_regime(controller: Any, case: Any, result: Any, *, metrics: Mapping[str, Any],
               on_bound: Mapping[str, str] | None = None, step_limit: float | None = None) -> dict[str, Any]:
    """The regime record of one run (``None`` where a quantity does not apply).

    Parameters
    ----------
    controller : Controller
        The controller simulated.
    case : Case
        Supplies the plant (design model) and the reference.
    result : SimulationResult
        The logged run.
    metrics : Mapping
        The run's metrics (``clamp_share_pct``).
    on_bound : Mapping, optional
        Gains on a bound of the tuning box (``[KIND.tuning] on_bound`` of the tuned file).
    step_limit : float, optional
        The guaranteed-step constraint [m] the gains were tuned under (``step_limit_m``; the
        record ``step_constraint_met`` says whether today's guarantee still meets it).
    """
    model = case.plant.params
    out: dict[str, Any] = dict.fromkeys(REGIME_KEYS)
    out["clamp_share_pct"] = metrics.get("clamp_share_pct")
    out["peak_command_v"] = metrics.get("peak_command_v")
    out["on_bound"] = dict(on_bound) if on_bound else {}
    if controller.name == "dsvsc":
        design = controller.design(model)
        out["c_max"] = float(design.c_max)
        out["max_step_m"] = float(controller.max_step(model))
        if step_limit is not None:
            out["step_limit_m"] = float(step_limit)
            out["step_constraint_met"] = bool(out["max_step_m"] >= step_limit)
        out["level_start"] = float(design.level(initial_error(case.reference, model.Kf)))
        V = result.signals.get("V")
        if V is not None and np.any(np.isfinite(V)):
            out["level_max"] = float(np.nanmax(V) / design.c_max)
        x = _error_state(result, case.reference, model.Kf)
        p = result.signals.get("p")
        out["p_bound"] = float(design.P)
        out["hurwitz_p"] = list(design.hurwitz_interval())
        if p is not None and np.any(np.isfinite(p)):
            from ehservo.control.dsvsc_design import frozen_worst_real

            out["p_min"], out["p_max"] = float(np.nanmin(p)), float(np.nanmax(p))
            worst, where = frozen_worst_real(design.A, design.B, design.k, design.l, out["p_min"], out["p_max"],
                                             n=41)
            out["frozen_worst_real"], out["frozen_worst_p"] = worst, where
        if x is not None and p is not None:
            pl = p * (x @ controller.l)
            v = x @ controller.k + pl
            rms_v = math.sqrt(float(np.nanmean(v * v)))
            out["pl_share"] = math.sqrt(float(np.nanmean(pl * pl))) / rms_v if rms_v > 0 else 0.0
    eps = getattr(controller, "eps", None)
    if eps is not None:
        out["switching_v"] = float(eps) / model.b
    return out
