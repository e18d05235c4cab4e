"""Outputs of ``ehservo identify``: validation, identified.toml, fit.json, fit.png, fit.html."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ehservo.identify.data import Dataset
from ehservo.identify.experiment import fit_percent, simulate_experiment
from ehservo.identify.uncertainty import FitResult
from ehservo.model.bench import BenchPlant

__all__ = ["validate", "write_params", "write_fit_json", "plot_fit", "write_fit_html", "summary_lines"]


def validate(result: FitResult, data: Dataset) -> dict[str, float]:
    """NRMSE fit [%] per channel of the identified model on another record.

    The record is driven as the estimation data were (same experiment:
    controller, estimator, DAQ); its channels are those the fit used that
    ``data`` has.
    """
    channels = [c for c in result.fit_percent if c == "y" or c in data.channels]
    out, failed = simulate_experiment(result.experiment, data, [result.plant], channels)
    if failed[0]:
        return {c: -math.inf for c in channels}
    return {c: fit_percent(data.y if c == "y" else data.channels[c], out[c][0]) for c in channels}


def write_params(result: FitResult, path: Path, *, command: str = "", substeps: int | None = None,
                 structure: str | None = None, adequate: bool | None = None, daq=None,
                 envelope=None) -> Path:
    """``identified.toml``: ``[plant]`` (all Table 1 fields), ``[bench]`` on the bench.

    With ``substeps`` (the RK4 sub-steps the identified plant needs, more than
    the plant's default) a ``[simulation] substeps`` table, which ``simulate
    --params`` applies. With ``daq`` (``ehservo.sim.daq.Daq``: the rig's data
    acquisition the fit was told of, ``identify --params [daq]``) a complete
    ``[daq]`` table, so that a controller tuned, simulated or studied on the
    identified plant sees the rig's noise, converters and delay, not the plant's
    default ones. ``ehservo simulate --params`` and ``ehservo tune --params``
    read it as it is. With ``envelope`` (``ehservo.sim.envelope.Envelope``) an
    ``[envelope]`` table: what the data exercised, for the warnings of ``simulate``,
    ``tune`` and ``robustness`` when a run leaves it.
    """
    import tomli_w

    tables: dict[str, Any] = {"plant": result.plant.params.to_dict()}
    if isinstance(result.plant, BenchPlant):
        tables["bench"] = result.plant.bench.to_dict()
    if daq is not None:
        tables["daq"] = daq.to_dict()
    if substeps is not None:
        tables["simulation"] = {"substeps": int(substeps)}
    if envelope is not None:
        tables["envelope"] = envelope.to_dict()
    sources = [getattr(d, "source", "?") for d in (result.records or [result.data])]
    lines = [f"# identified by ehservo from {', '.join(sources)}"]
    if structure is not None:
        lines.append(f"# structure {structure}" + ("" if adequate is None else
                                                   (": adequate" if adequate else
                                                    ": NOT adequate, intervals conditional on the model")))
    if command:
        lines.append(f"# {command}")
    for p in result.free:
        lines.append(f"# {p.name} = {result.estimate[p.name]:.6g} {p.unit} "
                     f"(95 % interval {result.ci_low[p.name]:.6g} .. {result.ci_high[p.name]:.6g})")
    path.write_text("\n".join(lines) + "\n" + tomli_w.dumps(tables), encoding="utf-8")
    return path


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def write_fit_json(result: FitResult, path: Path, *, validation: dict[str, float] | None = None,
                   validation_source: str | None = None, adequacy=None, structure: str | None = None,
                   structures: list[dict] | None = None, substeps: int | None = None,
                   envelope=None) -> Path:
    """``fit.json``: estimates, intervals, correlations, fit %, counts and times.

    With ``adequacy`` (``ehservo.identify.adequacy.Adequacy``) the top-level
    ``adequate``, ``failures``, ``warnings``, the per-record diagnostics and
    ``intervals``: what the intervals cover; with ``structure`` the chosen
    name and ``structures`` the ranked ladder.
    """
    data: dict[str, Any] = {}
    if adequacy is not None:
        data["adequate"] = adequacy.adequate
        data["failures"] = adequacy.failures
        data["warnings"] = adequacy.warnings
        data["intervals"] = ("noise and model error (docs/identify.md)" if adequacy.adequate
                             else "conditional on the model: the model is not adequate")
    if structure is not None:
        data["structure"] = structure
    if structures is not None:
        data["structures"] = structures
    if substeps is not None:
        data["substeps"] = substeps
    if envelope is not None:
        data["envelope"] = envelope.to_dict()
    data.update(result.to_dict())
    if adequacy is not None:
        data["diagnostics"] = adequacy.to_dict()["records"]
    if validation is not None:
        data["validation"] = {"data": validation_source, "fit_percent": validation}
    path.write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
    return path


def plot_fit(result: FitResult, path: Path, adequacy=None) -> Path:
    """Measured vs simulated and the residual, one row per channel; with ``adequacy`` a
    last row: the residual's autocorrelation and its cross-covariance with the input of
    each record, with their 99 % bands (``ehservo.identify.adequacy``)."""
    from ehservo.core.plot import pyplot

    plt = pyplot()
    data = result.data
    channels = list(result.simulated)
    scale = {"y": (1e3, "mm")}
    rows = len(channels) + (1 if adequacy is not None else 0)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 2.6 * rows), squeeze=False)
    if adequacy is not None:
        _plot_tests(axes[-1], adequacy)
        axes = axes[:-1]
    for row, c in zip(axes, channels):
        factor, unit = scale.get(c, (1e-6, "MPa"))
        meas = data.y if c == "y" else data.channels[c]
        sim = result.simulated[c]
        row[0].plot(data.t, meas * factor, lw=0.8, label="measured")
        row[0].plot(data.t, sim * factor, lw=0.8, label="simulated")
        row[0].set_ylabel(f"{c} [{unit}]")
        row[0].set_title(f"{c}: fit {result.fit_percent[c]:.1f} %", fontsize=9)
        row[0].legend(fontsize=8, loc="upper right")
        row[1].plot(data.t, (meas - sim) * factor, lw=0.6, color="C3")
        row[1].set_ylabel(f"residual [{unit}]")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: display unit and factor from SI of a fitted channel (the position; the others are pressures)
_CHANNEL_UNITS = {"y": ("mm", 1e3)}


def write_fit_html(result: FitResult, path: Path, *, command: str = "") -> Path:
    """``fit.html``: the estimates with their intervals and the interactive fit, measured against simulated
    and the residual per channel, with units in every hover (``ehservo.core.interactive``; offline)."""
    import html

    from ehservo.core.interactive import Channel, figure_html, fit_figure, page

    data = result.data
    channels = [Channel(c, *_CHANNEL_UNITS.get(c, ("MPa", 1e-6)), data.y if c == "y" else data.channels[c],
                        result.simulated[c], result.fit_percent[c]) for c in result.simulated]
    rows = "".join(f"<tr><td>{html.escape(p.name)}</td><td>{result.estimate[p.name]:.6g}</td>"
                   f"<td>{result.ci_low[p.name]:.6g} .. {result.ci_high[p.name]:.6g}</td>"
                   f"<td>{html.escape(p.unit)}</td></tr>" for p in result.free)
    body = [f"<h1>Identification of {html.escape(type(result.plant).__name__)} from "
            f"{html.escape(str(getattr(data, 'source', '?')))}</h1>",
            *([f"<pre>{html.escape(command)}</pre>"] if command else []),
            "<table><thead><tr><th>parameter</th><th>estimate</th><th>95 % interval</th><th>unit</th></tr>"
            f"</thead><tbody>{rows}</tbody></table>",
            figure_html(fit_figure("Measured vs simulated, and the residual (drag to zoom, double-click to reset)",
                                   data.t, channels), "fit"),
            '<p class="note">fit.png holds the same with the residual tests; fit.json every number.</p>']
    path.write_text(page("ehservo identify: fit", body), encoding="utf-8")
    return path


def _plot_tests(row, adequacy) -> None:
    """Residual tests of every record: autocorrelation and input cross-covariance with bands."""
    for k, rec in enumerate(adequacy.records):
        w, ind = rec.whiteness, rec.independence
        label = f"{rec.role} {Path(rec.source).name}"
        row[0].plot(w.lags, w.values, marker=".", lw=0.8, color=f"C{k}", label=label)
        row[0].plot(w.lags, w.band, ls="--", lw=0.6, color=f"C{k}")
        row[0].plot(w.lags, [-b for b in w.band], ls="--", lw=0.6, color=f"C{k}")
        scale = np.maximum(np.array(ind.band), 1e-300)
        row[1].plot(ind.lags, np.array(ind.values) / scale, marker=".", lw=0.8, color=f"C{k}",
                    label=f"{label}: {ind.statistic:.1f} / {ind.threshold:.1f}")
    row[1].axhline(1.0, ls="--", lw=0.6, color="k")
    row[1].axhline(-1.0, ls="--", lw=0.6, color="k")
    row[0].set_title("residual autocorrelation, 99 % band (whiteness)", fontsize=9)
    row[1].set_title("residual-input cross-covariance / its 99 % band (independence)", fontsize=9)
    row[0].set_xlabel("lag [samples]")
    row[1].set_xlabel("lag [samples]")
    row[0].legend(fontsize=7)
    row[1].legend(fontsize=7)


def summary_lines(result: FitResult, validation: dict[str, float] | None = None) -> list[str]:
    """Human-readable summary of a fit (the CLI prints it)."""
    lines = []
    for p in result.free:
        est = result.estimate[p.name]
        rel = 100 * result.std_error[p.name] / est if est else math.nan
        lines.append(f"  {p.name:22s} {est:12.6g} {p.unit:12s} +/- {rel:5.2f} %  "
                     f"95 % [{result.ci_low[p.name]:.6g}, {result.ci_high[p.name]:.6g}]")
    lines.append("  fit: " + ", ".join(f"{c} {v:.1f} %" for c, v in result.fit_percent.items()))
    if validation is not None:
        lines.append("  validation: " + ", ".join(f"{c} {v:.1f} %" for c, v in validation.items()))
    for p in result.free:
        est = result.estimate[p.name]
        # relative only: numpy's default atol (1e-8, in SI) would put a leakage coefficient (1e-17 m^3/s/Pa)
        # at its bounds whatever its estimate
        if np.isclose(est, p.low, rtol=1e-6, atol=0.0) or np.isclose(est, p.high, rtol=1e-6, atol=0.0):
            lines.append(f"  warning: {p.name} ended at its bound ({est:.6g} {p.unit}): widen --bounds, or "
                         "the record does not excite what separates it (see docs/identify.md)")
    for a, b, c in result.flagged_pairs:
        lines.append(f"  warning: {a} and {b} correlated {c:+.3f}: the data hardly separate them")
    for text in result.unidentifiable:
        lines.append(f"  warning: not identifiable from these data: {text}")
    return lines


def finite(values: dict[str, float]) -> bool:
    """True when every value is finite."""
    return all(np.isfinite(v) for v in values.values())
