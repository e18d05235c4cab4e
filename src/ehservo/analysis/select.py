"""Which metrics a run has: the one place that tells a step from a sine.

:func:`reference_kind` decides whether a reference is a step (any reference
with a final value: the ideal and the smoothed step) or a sine, and
:func:`reference_metrics` computes the metrics of docs/equations.md §7 that apply
to it. Every caller goes through these two (``SimulationResult.metrics``, the
study's metrics in :mod:`ehservo.analysis.vocabulary`, the tuning cost's
overshoot term, the scenario files' checks), so a new reference kind is
handled in one place.

The reference is duck-typed, so this module needs nothing above
:mod:`ehservo.analysis`: a sine has ``kind == "sine"`` and ``amplitude``,
``omega``, ``phase``; a step has a ``final_value`` that is not ``None``, an
``at`` and optionally an ``initial`` (default 0), as
:mod:`ehservo.sim.signals` defines them.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from numpy.typing import ArrayLike

from ehservo.analysis import metrics as _m

__all__ = ["reference_kind", "reference_metrics", "metric_keys"]


def reference_kind(reference: Any) -> str | None:
    """``"sine"``, ``"step"`` (a step-like reference: it has a final value) or ``None``.

    Examples
    --------
    >>> from types import SimpleNamespace as R
    >>> reference_kind(R(kind="sine", final_value=None)), reference_kind(R(kind="smoothstep", final_value=0.02))
    ('sine', 'step')
    >>> print(reference_kind(R(kind="ramp", final_value=None)))
    None
    """
    if getattr(reference, "kind", None) == "sine":
        return "sine"
    if getattr(reference, "final_value", None) is not None:
        return "step"
    return None


def metric_keys(cls: type) -> list[str]:
    """JSON keys of a metrics result class (its ``to_dict`` keys), e.g. of :class:`~.metrics.SineMetrics`."""
    probe = cls(**dict.fromkeys((f.name for f in fields(cls)), float("nan")))
    return list(probe.to_dict())


def reference_metrics(t: ArrayLike, y: ArrayLike, u: ArrayLike, e: ArrayLike, reference: Any, *,
                      band: float = 0.05,
                      cutoff_hz: float = _m.DEFAULT_CHATTER_CUTOFF_HZ) -> dict[str, float | None]:
    """The metrics of docs/equations.md §7 that apply to ``reference``, as a JSON-able dict.

    * a step-like reference: :func:`~.metrics.step_metrics` from the step
      instant ``reference.at``, with the step size measured from the
      reference's own ``initial`` value (not from the noisy output at ``t0``);
    * a sine: :func:`~.metrics.sine_metrics` fitted over the whole periods
      after the first one, or over the whole record when it holds a single
      period (:func:`~.metrics.sine_fit_start` on ``[t[0], t[-1]]``);
    * always: :func:`~.metrics.tracking_metrics` of ``e`` and
      :func:`~.metrics.effort_metrics` of ``u``.

    A metric the record is too short for (less than one period, no sample
    after the step) is ``None``, as are undefined values.

    Parameters
    ----------
    t, y, u, e : array_like, shape (N,)
        Time [s], output [m], command [V] and error ``r - y`` [m] of one run.
    reference : object
        The position reference (module docstring).
    band : float
        Settling band of a step, fraction of the step size.
    cutoff_hz : float
        Cutoff of the chattering index.

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace as R
    >>> t = np.linspace(0.0, 5.0, 5001); y = 1.0 - np.exp(-t / 0.5)
    >>> m = reference_metrics(t, y, 0 * t, 1.0 - y, R(kind="step", final_value=1.0, at=0.0, initial=0.0))
    >>> round(m["rise_time_s"], 4), "phase_lag_deg" in m
    (1.0986, False)
    """
    out: dict[str, float | None] = {}
    kind = reference_kind(reference)
    # checked here, not in the try below: a bad argument is an error, not a "too short" record
    if not (isinstance(band, (int, float)) and 0.0 < band < 1.0):
        raise ValueError(f"band must lie in (0, 1), got {band!r}")
    if kind == "step":
        keys = _m.StepMetrics

        def compute():
            return _m.step_metrics(t, y, final_value=reference.final_value, t0=reference.at,
                                   initial_value=float(getattr(reference, "initial", 0.0)), band=band)
    elif kind == "sine":
        keys = _m.SineMetrics
        start = _m.sine_fit_start(float(t[0]), float(t[-1]), reference.omega)

        def compute():
            if start is None:
                raise ValueError("t: shorter than one period")
            return _m.sine_metrics(t, y, amplitude=reference.amplitude, omega=reference.omega,
                                   phase=reference.phase, t_start=start)
    else:
        compute = None
    if compute is not None:
        try:
            out.update(compute().to_dict())
        except ValueError:  # record too short for the metric (e.g. less than one period)
            out.update(dict.fromkeys(metric_keys(keys)))
    out.update(_m.tracking_metrics(t, e).to_dict())
    out.update(_m.effort_metrics(t, u, cutoff_hz=cutoff_hz).to_dict())
    return out
