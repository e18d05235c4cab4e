"""The metric vocabulary of the study: every metric the report shows, and how runs fill it.

:data:`METRICS` names each metric by its JSON key (with its unit suffix), says
how the paper's value of it is typed in a scenario file, how it is displayed,
and to which references it applies. :func:`study_metrics` computes all of them
for one run (from :func:`ehservo.analysis.select.reference_metrics` plus the
study's derived keys); :func:`complete_metrics` fills the derived keys of a set
of values both ways (durations <-> absolute times, |error| from values), so our
numbers and the paper's are compared on the same keys.

Conventions (docs/equations.md §7, ``docs/reproduce.md``): step times are durations
from the step instant t0, and the ``*_abs_s`` keys add t0 back as the paper's
Table 4 and section 5 print them; the sine fit uses the whole periods after the
first one (or the whole record when it holds only one period, as the paper's
0.2 pi rad/s sine in 10 s does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike

from ehservo.analysis import metrics as _m
from ehservo.analysis.select import metric_keys, reference_kind, reference_metrics

__all__ = ["MetricDef", "METRICS", "study_metrics", "complete_metrics"]


@dataclass(frozen=True)
class MetricDef:
    """One metric of the report: how the paper's value is typed and how it is shown.

    Attributes
    ----------
    key : str
        Key in the report's JSON and in the table specs, with its unit suffix
        (``phase_lag_deg``, ``rise_time_abs_s``).
    paper_key : str
        Key of the paper's value in a scenario file (``phase_lag``,
        ``rise_time_abs``); ``None`` if the paper never reports it.
    quantity : str or None
        :mod:`ehservo.core.units` kind of the paper's value (a unit is then
        required); ``None`` for percentages and indices (bare numbers).
    to_json : float
        Factor from the SI value of ``parse_quantity`` to the JSON unit of
        ``key`` (``180/pi`` for degrees, 1 otherwise).
    label : str
        Row label in the tables.
    unit : str
        Display unit in the tables.
    scale : float
        Factor from the JSON unit to the display unit (1e3 for m -> mm).
    applies : str
        ``"sine"``, ``"step"`` or ``"any"``: which references have the metric.
    """

    key: str
    paper_key: str | None
    quantity: str | None
    to_json: float
    label: str
    unit: str
    scale: float
    applies: str


def _metric_table() -> Mapping[str, MetricDef]:
    deg = 180.0 / math.pi
    rows = [
        # key, paper key, quantity, to_json, label, unit, scale, applies
        ("amplitude_attenuation_pct", "amplitude_attenuation_pct", None, 1.0,
         "Amplitude attenuation (%)", "%", 1.0, "sine"),
        ("amplitude_error_pct", "amplitude_error_pct", None, 1.0,
         "Amplitude error |attenuation| (%)", "%", 1.0, "sine"),
        ("phase_lag_deg", "phase_lag", "angle", deg, "Phase lag (deg)", "deg", 1.0, "sine"),
        ("steady_state_value_m", "steady_state_value", "length", 1.0,
         "Steady-state value (mm)", "mm", 1e3, "step"),
        ("steady_state_error_m", "steady_state_error", "length", 1.0,
         "Steady-state error r - y (mm)", "mm", 1e3, "step"),
        ("steady_state_abs_error_m", None, None, 1.0,
         "|Steady-state error| (mm)", "mm", 1e3, "step"),
        ("rise_time_s", "rise_time", "time", 1.0, "Rise time 10-90 % (s)", "s", 1.0, "step"),
        ("rise_time_abs_s", "rise_time_abs", "time", 1.0,
         "Rise: t0 + rise time (s)", "s", 1.0, "step"),
        ("peak_time_s", "peak_time", "time", 1.0, "Peak time from t0 (s)", "s", 1.0, "step"),
        ("peak_time_abs_s", "peak_time_abs", "time", 1.0,
         "Peak time, absolute (s)", "s", 1.0, "step"),
        ("overshoot_pct", "overshoot_pct", None, 1.0, "Overshoot (%)", "%", 1.0, "step"),
        ("settling_time_s", "settling_time", "time", 1.0,
         "Settling time from t0 (s)", "s", 1.0, "step"),
        ("settling_time_abs_s", "settling_time_abs", "time", 1.0,
         "Settling (adjust) time, absolute (s)", "s", 1.0, "step"),
        ("rmse_m", "rmse", "length", 1.0, "RMS error (mm)", "mm", 1e3, "any"),
        ("max_abs_error_m", "max_abs_error", "length", 1.0, "Max |error| (mm)", "mm", 1e3, "any"),
        ("iae", None, None, 1.0, "IAE (mm s)", "mm s", 1e3, "any"),
        ("itae", None, None, 1.0, "ITAE (mm s^2)", "mm s^2", 1e3, "any"),
        ("control_total_variation_v", "control_total_variation", "voltage", 1.0,
         "Control total variation (V)", "V", 1.0, "any"),
        ("steady_total_variation_v", None, None, 1.0,
         "Control total variation, last 20 % of the run (V)", "V", 1.0, "any"),
        ("chattering_index", "chattering_index", None, 1.0,
         "Chattering index (share of u power above 50 Hz)", "", 1.0, "any"),
        ("peak_command_v", "peak_command", "voltage", 1.0, "Peak |u| (V)", "V", 1.0, "any"),
        ("clamp_share_pct", "clamp_share_pct", None, 1.0,
         "Clamp share |u| = u0 (% of samples)", "%", 1.0, "any"),
        ("output_steady_variation_m", None, None, 1.0,
         "Output total variation after settling (mm)", "mm", 1e3, "step"),
    ]
    return MappingProxyType({r[0]: MetricDef(*r) for r in rows})


#: every metric the report computes, by JSON key
METRICS: Mapping[str, MetricDef] = _metric_table()

_STEP_KEYS = ("rise_time_s", "peak_time_s", "overshoot_pct", "settling_time_s", "steady_state_value_m",
              "steady_state_error_m")


def study_metrics(t: ArrayLike, y: ArrayLike, u: ArrayLike, e: ArrayLike, reference: Any, *,
                  band: float = 0.05, clamped: ArrayLike | None = None) -> dict[str, float | None]:
    """Every :data:`METRICS` key of one run, in JSON units (``None`` where undefined or not applicable).

    Parameters
    ----------
    t, y, u, e : array_like, shape (N,)
        Time [s], output [m], command [V], error [m] of the run.
    reference : object
        The position reference (duck-typed, :mod:`ehservo.analysis.select`).
    band : float
        Settling band of a step.
    clamped : array_like of bool, optional
        Samples at the actuator limit (the loop's ``clamped`` signal); gives ``clamp_share_pct``.
    """
    t, y, u = np.asarray(t, dtype=float), np.asarray(y, dtype=float), np.asarray(u, dtype=float)
    out: dict[str, float | None] = dict.fromkeys(METRICS)
    base = reference_metrics(t, y, u, e, reference, band=band)
    kind = reference_kind(reference)
    if kind == "sine":
        att = base["amplitude_attenuation_pct"]
        out["amplitude_attenuation_pct"] = att
        out["amplitude_error_pct"] = None if att is None else abs(att)
        out["phase_lag_deg"] = base["phase_lag_deg"]
    elif kind == "step":
        out.update({k: base[k] for k in _STEP_KEYS})
        sse = base["steady_state_error_m"]
        out["steady_state_abs_error_m"] = None if sse is None else abs(sse)
        for k in ("rise_time", "peak_time", "settling_time"):
            v = base[f"{k}_s"]
            out[f"{k}_abs_s"] = None if v is None else reference.at + v  # absolute, as the paper prints
    out.update({k: base[k] for k in (*metric_keys(_m.TrackingMetrics), *metric_keys(_m.EffortMetrics))
                if k in out})
    tail = t >= t[0] + 0.8 * (t[-1] - t[0])
    out["steady_total_variation_v"] = float(_m.total_variation(u[tail]))
    if kind == "step":
        out["output_steady_variation_m"] = float(_m.total_variation(y[tail]))
    out["clamp_share_pct"] = None if clamped is None else 100.0 * float(np.mean(clamped))
    out["peak_command_v"] = float(np.max(np.abs(u))) if u.size else None  # the command after the loop's clamp
    return {k: (None if v is None or not math.isfinite(float(v)) else float(v)) for k, v in out.items()}


def complete_metrics(values: Mapping[str, float | None], reference: Any) -> dict[str, float | None]:
    """Fill derived keys both ways (durations <-> absolute times, |error| from values)."""
    out = dict(values)
    if reference_kind(reference) == "step":
        for k in ("rise_time", "peak_time", "settling_time"):
            dur, ab = f"{k}_s", f"{k}_abs_s"
            if out.get(dur) is None and out.get(ab) is not None:
                out[dur] = out[ab] - reference.at
            if out.get(ab) is None and out.get(dur) is not None:
                out[ab] = out[dur] + reference.at
        if out.get("steady_state_error_m") is None and out.get("steady_state_value_m") is not None:
            out["steady_state_error_m"] = reference.final_value - out["steady_state_value_m"]
        sse = out.get("steady_state_error_m")
        if out.get("steady_state_abs_error_m") is None:
            out["steady_state_abs_error_m"] = None if sse is None else abs(sse)
    elif out.get("amplitude_error_pct") is None and out.get("amplitude_attenuation_pct") is not None:
        out["amplitude_error_pct"] = abs(out["amplitude_attenuation_pct"])
    return out
