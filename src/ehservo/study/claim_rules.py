"""Which comparisons of a claim could go either way: the by-construction rules (issue 21).

A comparison is counted, for support **and** for refutation alike, only if its outcome
is not fixed by how the run is built. The rules look at the case and the controller,
never at the numbers:

* :func:`by_construction` - a noise-free run of a linear time-invariant plant: shifting its
  step in time cannot change it (step-time claim);
* :func:`exact_model` - a simulation on the design model itself (linear3 with its own
  parameters, the true state, an ideal data path, no actuator limit): the integrating
  loop has **zero steady-state error** by construction (no disturbance), and a controller
  whose law cancels the reference dynamics (the SMC's equivalent control, the DSVSC's
  feedforward) tracks a sine with **zero steady error**: what the sine fit sees is the start-up
  transient, which scales with the amplitude (relative errors equal for 20 and 30 mm); so steady-state
  errors (of runs long enough to settle: :data:`SETTLED_TIME_CONSTANTS`) and sine errors of such
  runs are not evidence (:func:`forced_metric`);
* :func:`forced_switching` - a ``sign`` switching law whose amplitude ``eps / b`` is at least
  the chattering threshold switches at the sample rate by construction: the SMC half of the
  chattering claim is then not evidence (a boundary layer makes it so again).

Each rule returns the reason (``str``) or ``None``; the claims list the excluded
comparisons with their reason (:class:`ehservo.study.claims.Verdict` ``excluded``).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["by_construction", "exact_model", "cancels_reference", "forced_metric", "forced_switching",
           "slowest_rate", "STEADY_KEYS", "SINE_KEYS", "SETTLED_TIME_CONSTANTS"]

#: metrics a matched, disturbance-free integrating loop drives to zero
STEADY_KEYS = ("steady_state_abs_error_m", "steady_state_error_m")
#: sine errors a loop that cancels the reference dynamics on its exact model keeps at zero
SINE_KEYS = ("amplitude_error_pct", "amplitude_attenuation_pct", "phase_lag_deg")


def _noise_free(case: Any) -> bool:
    daq = case.daq
    if daq is None:
        return case.plant.name in ("linear3", "linear5")  # their default data path is ideal
    return float(getattr(daq, "noise_rms", 0.0)) == 0.0


def by_construction(case: Any) -> bool:
    """A noise-free run of a linear time-invariant plant: shifting its step in time cannot change it."""
    return case.plant.name in ("linear3", "linear5") and _noise_free(case)


def exact_model(case: Any) -> bool:
    """A simulation on the design model itself: linear3, true state, ideal data path, no actuator limit."""
    if case.study != "simulation" or case.plant.name != "linear3":
        return False
    est = case.estimator
    if est is not None and getattr(est, "name", "full") != "full":
        return False
    daq = case.daq
    if daq is not None and any(float(getattr(daq, f, 0) or 0) != 0.0
                               for f in ("noise_rms", "adc_bits", "dac_bits", "delay_samples")):
        return False
    return case.u_limit is not None and math.isinf(case.u_limit)


def cancels_reference(controller: Any) -> bool:
    """The law cancels the reference dynamics on its design model (SMC family; DSVSC with feedforward)."""
    if controller is None:
        return False
    if controller.name == "dsvsc":
        return bool(getattr(controller, "feedforward", True))
    return controller.name in ("smc", "stsmc", "ismc", "tsmc")


#: decay (in time constants of the slowest designed mode) after which a settled error is below the
#: claims' resolution: exp(-15) = 3e-7 of a 30 mm step is 9 nm, under the 1 um resolution
SETTLED_TIME_CONSTANTS = 15.0


def slowest_rate(controller: Any, model: Any) -> float | None:
    """The slowest designed decay rate [1/s] of a controller's linear part on the design model, if known.

    SMC family: the roots of ``p^2 + c2 p + c1`` (the motion on ``s = 0``); DSVSC: the eigenvalues of
    ``A - B k^T`` (its base law, ``p = 0``). ``None`` for other controllers.
    """
    import numpy as np

    if controller is None:
        return None
    if controller.name == "dsvsc":
        return float(np.min(-np.real(controller.design(model).poles)))
    if hasattr(controller, "c1") and hasattr(controller, "c2"):
        return float(np.min(-np.real(np.roots([1.0, controller.c2, controller.c1]))))
    return None


def forced_metric(case: Any, key: str, controller: Any = None) -> str | None:
    """Why ``key`` of this run cannot go either way (``None``: it can).

    A steady-state error counts as forced only if the run lasts at least
    :data:`SETTLED_TIME_CONSTANTS` time constants of the controller's slowest designed mode after
    the step (:func:`slowest_rate`): then the matched loop has settled below the resolution.
    """
    if not exact_model(case):
        return None
    if key in STEADY_KEYS:
        rate = slowest_rate(controller, case.plant.params)
        after = case.duration - getattr(case.reference, "at", 0.0)
        if rate is None or not rate > 0.0 or after * rate < SETTLED_TIME_CONSTANTS:
            return None
        return ("exact design model without disturbance: the integrating loop's steady-state error is zero "
                "by construction")
    if key in SINE_KEYS and cancels_reference(controller):
        return ("exact design model and a law that cancels the reference dynamics: the steady sine error is "
                "zero, the fit sees the start-up transient, which scales with the amplitude")
    return None


def forced_switching(controller: Any, threshold_v: float | None, b: float) -> str | None:
    """Why the SMC's steady switching is certain (``sign`` law with ``eps / b >= threshold``), else ``None``."""
    if controller is None or threshold_v is None or getattr(controller, "switching", None) != "sign":
        return None
    eps = getattr(controller, "eps", None)
    if eps is None or eps / b < threshold_v:
        return None
    return (f"a sign law at the sample rate with eps/b = {eps / b:.3g} V >= the threshold {threshold_v:.3g} V "
            "switches every sample by construction")
