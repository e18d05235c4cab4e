"""Outputs of a robustness study: table, summary, worst cases, sensitivity, figures.

``write_study(result, out)`` writes, atomically (``core/atomic.py``: built in
a hidden partial folder next to ``out`` and moved into place; an existing
``out`` is replaced only if its marker says an earlier study wrote it)::

    samples.parquet      one row per sample: parameters (SI), failed, reason, metrics
    summary.json         quantiles, failure rate and reasons, worst cases,
                         sensitivity indices, executor and timing
    worst/NN-sample-I/run.json   replay with ``ehservo simulate --config``
    metrics.png          histogram and ECDF of the key metrics
    influence.png        the most influential parameter against the rank metric
    report.html          interactive figures; replay/sample-I.json per sample shown (robust/interactive.py)

Sensitivity: the study's sample is a Sobol'/LHS design, not a Saltelli
design, so Sobol' indices proper would need a second, dedicated sample.
Instead the first-order indices are estimated on the given sample with
RBD-FAST (``SALib.analyze.rbd_fast``: the sample is sorted along each
parameter in turn and the output's spectrum at the first ``M = 10``
harmonics gives the share of variance explained by that parameter alone;
Tarantola et al. 2006, Plischke 2010), which works on any space-filling sample
and costs nothing beyond the runs. SALib's bias correction divides by
``1 - 2 M / n`` for the whole sample and for its bootstrap halves of
``n // 2`` values (``ZeroDivisionError`` at ``n // 2 = 2 M``, e.g. 40 or 41
samples with ``M = 10``), so ``M`` is lowered to the largest value with
``2 M < n // 2`` (:func:`rbd_harmonics`; recorded per metric in ``M_used``) and a
metric with fewer than 10 usable values (``M < 2``) is skipped with the reason.
A failure of the analysis itself skips that metric with the reason; the
study's files are written in any case.
It is computed for each key metric over the successful samples and, when some
samples failed, for the failure indicator (0/1) over all samples: which
parameter drives the failures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ehservo.core.atomic import atomic_output
from ehservo.robust.study import StudyResult, sample_plant
from ehservo.sim.config import RunSpec, spec_to_dict

__all__ = ["summarize", "sensitivity", "worst_samples", "run_config", "write_study", "GENERATOR", "metric_label",
           "KEY_METRICS"]

#: the generator named in the output folder's marker (``core/atomic.py``)
GENERATOR = "ehservo robustness"
#: metrics shown in the figures and analysed for sensitivity (those present)
KEY_METRICS = ("iae", "max_abs_error_m", "overshoot_pct", "settling_time_s",
               "amplitude_attenuation_pct", "phase_lag_deg", "control_total_variation_v",
               "chattering_index", "clamp_fraction")
_QUANTILES = (0.05, 0.5, 0.95, 0.99)
_RBD_M = 10


def _finite(obj: Any) -> Any:
    """NaN/inf -> None, numpy scalars -> Python, recursively (strict JSON)."""
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def key_metrics(result: StudyResult) -> list[str]:
    """The key metrics this study has (with at least one finite value)."""
    return [k for k in KEY_METRICS if k in result.columns and np.isfinite(result.columns[k]).any()]


def worst_samples(result: StudyResult, metric: str, k: int) -> list[int]:
    """Indices of the ``k`` successful samples with the largest ``metric`` (ties: lower index)."""
    if metric not in result.columns:
        raise ValueError(f"rank metric: {metric!r} is not a metric of this study; "
                         f"known: {', '.join(result.metric_names)}")
    values = np.where(result.columns["failed"], np.nan, result.columns[metric])
    ok = np.flatnonzero(np.isfinite(values))
    order = ok[np.lexsort((ok, -values[ok]))]
    return [int(i) for i in order[:k]]


def run_config(result: StudyResult, i: int) -> dict[str, Any]:
    """The ``run.json`` of sample ``i`` (what ``simulate --config`` replays)."""
    spec = result.spec
    if hasattr(spec.plant, "run_config"):  # a plant factory (ehservo.robust.study), e.g. an FMU
        return spec.plant.run_config(spec, result.design.values[i], int(result.design.noise_seeds[i]))
    run = RunSpec(plant=sample_plant(spec, result.design.values[i]), controller=spec.controller,
                  reference=spec.reference, duration=spec.duration, ts=spec.ts,
                  substeps=spec.integrator_used.substeps_used(spec.plant.default_substeps),
                  integrator=spec.integrator_used.method, tol=spec.integrator_used.tol,
                  estimator=spec.estimator_used, daq=spec.daq_used,
                  model=spec.nominal, seed=int(result.design.noise_seeds[i]), load=spec.load,
                  actuator=spec.actuator)
    return spec_to_dict(run)


def sensitivity(result: StudyResult, metrics: list[str] | None = None) -> dict[str, Any]:
    """First-order RBD-FAST indices per metric (module docstring); ``{metric: {param: S1}}``."""
    from SALib.analyze import rbd_fast

    space = result.spec.space
    if space.dim == 0:
        return {"method": "rbd_fast", "note": "no varied parameter"}
    problem = {"num_vars": space.dim, "names": list(space.names),
               "bounds": [list(f.bounds) for f in space.factors]}
    X = result.design.values
    failed = result.columns["failed"]
    out: dict[str, Any] = {"method": "rbd_fast", "M": _RBD_M, "indices": {}, "skipped": {}}
    targets = [(m, result.columns[m]) for m in (metrics or key_metrics(result))]
    if 0 < failed.sum() < len(failed):
        targets.append(("failed", failed.astype(float)))
    out["M_used"] = {}
    for name, y in targets:
        keep = np.isfinite(y) if name == "failed" else np.isfinite(y) & ~failed
        n = int(keep.sum())
        m = rbd_harmonics(n)
        if m < 2:
            out["skipped"][name] = f"needs >= 10 finite values (has {n})"
            continue
        if np.ptp(y[keep]) == 0:
            out["skipped"][name] = f"constant over the {n} samples"
            continue
        try:
            with np.errstate(invalid="ignore", divide="ignore"):  # a resample of zero variance gives NaN
                res = rbd_fast.analyze(problem, X[keep], y[keep], M=m, num_resamples=20, seed=1)
        except Exception as exc:  # noqa: BLE001 - the study is kept, the index is not
            out["skipped"][name] = f"RBD-FAST failed: {type(exc).__name__}: {' '.join(str(exc).split())}"
            continue
        out["indices"][name] = {p: float(s) for p, s in zip(space.names, res["S1"])}
        out["M_used"][name] = m
    return out


def rbd_harmonics(n: int, m: int = _RBD_M) -> int:
    """Harmonics ``M`` for RBD-FAST on ``n`` values: at most ``m``, with ``2 M < n // 2``
    (SALib's bias correction of the bootstrap halves divides by ``1 - 2 M / (n // 2)``).

    Examples
    --------
    >>> rbd_harmonics(1000), rbd_harmonics(41), rbd_harmonics(40), rbd_harmonics(39), rbd_harmonics(11)
    (10, 9, 9, 9, 2)
    """
    return max(0, min(m, (n // 2 - 1) // 2))


def _most_influential(result: StudyResult, sens: Mapping[str, Any], metric: str) -> str:
    idx = sens.get("indices", {}).get(metric)
    if idx:
        return max(idx, key=lambda p: idx[p])
    y = result.columns[metric]
    ok = np.isfinite(y)
    corr = {}
    for j, name in enumerate(result.spec.space.names):  # fallback: |rank correlation|
        x = result.design.values[ok, j]
        corr[name] = abs(np.corrcoef(np.argsort(np.argsort(x)), np.argsort(np.argsort(y[ok])))[0, 1]) \
            if ok.sum() > 2 else 0.0
    return max(corr, key=lambda p: np.nan_to_num(corr[p]))


def summarize(result: StudyResult, *, rank_metric: str = "iae", worst: int = 5) -> dict[str, Any]:
    """The content of ``summary.json`` (without file names)."""
    cols, spec = result.columns, result.spec
    failed = cols["failed"]
    reasons: dict[str, int] = {}
    for r in cols["reason"][failed]:
        kind = r.split(":", 1)[0] if not r.startswith("non-finite") else "non-finite state"
        reasons[kind] = reasons.get(kind, 0) + 1
    quant = {}
    for m in result.metric_names:
        y = cols[m][~failed]
        y = y[np.isfinite(y)]
        quant[m] = ({"n": int(y.size), "mean": float(y.mean()), "min": float(y.min()), "max": float(y.max()),
                     **{f"p{round(100 * q)}": float(np.quantile(y, q)) for q in _QUANTILES}}
                    if y.size else {"n": 0})
    failures = [{"sample": int(i), "reason": str(cols["reason"][i]),
                 "parameters": dict(zip(spec.space.names, result.design.values[i].tolist()))}
                for i in np.flatnonzero(failed)[:20]]
    cases = [{"sample": i, rank_metric: float(cols[rank_metric][i]), "noise_seed": int(cols["noise_seed"][i]),
              "parameters": dict(zip(spec.space.names, result.design.values[i].tolist()))}
             for i in worst_samples(result, rank_metric, worst)]
    return {
        "samples": spec.samples, "failed": int(failed.sum()),
        "failure_rate": float(failed.mean()), "failure_reasons": reasons, "first_failures": failures,
        "plant": spec.plant.to_dict(), "controller": spec.controller.to_dict(),
        "nominal_model": spec.nominal.to_dict(), "reference": spec.reference.to_dict(),
        "duration_s": spec.duration, "ts_s": spec.ts, "uncertainty": spec.space.to_dict(),
        "design": {"method": spec.method, "seed": spec.seed, "noise_seeds": spec.noise_seeds,
                   "chunk_size": spec.chunk_size},
        "quantiles": quant, "rank_metric": rank_metric, "worst_cases": cases,
        "timing": {"wall_s": result.wall_time, "runs_per_s": result.runs_per_s,
                   "chunks": int(result.task_times.size),
                   "task_s_mean": float(result.task_times.mean()) if result.task_times.size else None,
                   "sim_s_mean": float(result.sim_times.mean()) if result.sim_times.size else None},
        "executor": result.executor.to_dict() if result.executor is not None else None,
    }


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


#: display unit of a metric key's SI suffix, for keys the report's vocabulary does not list
_SUFFIX_UNITS = {"_m": ("mm", 1e3), "_s": ("s", 1.0), "_v": ("V", 1.0), "_pct": ("%", 1.0), "_deg": ("deg", 1.0)}


def metric_label(name: str) -> tuple[str, float]:
    """A metric column's axis label with its display unit, and the factor from its SI value.

    The report's vocabulary (``ehservo.analysis.vocabulary.METRICS``) where it lists the key,
    else words from the key with the unit its suffix names.

    Examples
    --------
    >>> metric_label("iae")
    ('IAE (mm s)', 1000.0)
    >>> metric_label("final_error_m")
    ('final error (mm)', 1000.0)
    """
    from ehservo.analysis.vocabulary import METRICS

    known = METRICS.get(name)
    if known is not None:
        return known.label, float(known.scale)
    for suffix, (unit, scale) in _SUFFIX_UNITS.items():
        if name.endswith(suffix):
            return f"{name[:-len(suffix)].replace('_', ' ')} ({unit})", scale
    return name.replace("_", " "), 1.0


def _plain_ticks(ax) -> None:
    """Tick labels as plain numbers: no offset ("1e-7+2e-2") and no exponent above the axis."""
    ax.ticklabel_format(axis="both", style="plain", useOffset=False)


def plot_metrics(result: StudyResult, path: Path, names: list[str], *, per_row: int = 4) -> Path:
    """Histogram (upper panel) and empirical CDF (lower panel) of each metric of ``names``."""
    plt = _pyplot()
    cols = max(1, min(per_row, len(names)))
    rows = -(-max(len(names), 1) // cols)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(3.6 * cols, 2.9 * 2 * rows), squeeze=False)
    ok = ~result.columns["failed"]
    for j in range(rows * cols):
        hist, ecdf = axes[2 * (j // cols), j % cols], axes[2 * (j // cols) + 1, j % cols]
        if j >= len(names):
            hist.axis("off")
            ecdf.axis("off")
            continue
        label, scale = metric_label(names[j])
        y = result.columns[names[j]][ok] * scale
        y = np.sort(y[np.isfinite(y)])
        hist.hist(y, bins=min(50, max(5, y.size // 10)), color="tab:blue")
        hist.set_title(label, fontsize=9)
        ecdf.set_xlabel(label, fontsize=8)
        ecdf.step(y, np.arange(1, y.size + 1) / max(y.size, 1), where="post", color="tab:blue")
        ecdf.set_ylim(0, 1)
        for ax in (hist, ecdf):
            ax.locator_params(axis="x", nbins=4)
            _plain_ticks(ax)
        if j % cols == 0:
            hist.set_ylabel("samples")
            ecdf.set_ylabel("ECDF")
    fig.suptitle(f"{result.spec.controller.name} on {result.spec.plant.name}: {result.spec.samples} samples, "
                 f"{result.n_failed} failed")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_influence(result: StudyResult, path: Path, param: str, metric: str) -> Path:
    """Scatter of ``param`` against ``metric``; failed samples marked at the top."""
    plt = _pyplot()
    j = result.spec.space.names.index(param)
    x = result.design.values[:, j]
    label, scale = metric_label(metric)
    y = result.columns[metric] * scale
    failed = result.columns["failed"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.scatter(x[~failed], y[~failed], s=6, alpha=0.6, label="runs")
    if failed.any():
        top = np.nanmax(y[~failed]) if (~failed).any() and np.isfinite(y[~failed]).any() else 1.0
        ax.scatter(x[failed], np.full(failed.sum(), top), marker="x", color="tab:red", label="failed")
        ax.legend()
    unit = result.spec.space.factors[j].to_dict()["unit"]
    ax.set_xlabel(f"{param} [{unit}]")
    ax.set_ylabel(label)
    ax.set_title(f"most influential parameter on {label}")
    _plain_ticks(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_study(result: StudyResult, out: str | Path, *, rank_metric: str = "iae", worst: int = 5,
                command: str = "") -> dict[str, Any]:
    """Write the study folder (module docstring); return the summary written."""
    import pyarrow.parquet as pq

    from ehservo.robust.interactive import write_interactive

    out = Path(out)
    summary = summarize(result, rank_metric=rank_metric, worst=worst)
    try:
        sens = sensitivity(result)
    except Exception as exc:  # noqa: BLE001 - never lose the study's runs to its analysis
        from ehservo.core.warn import warn

        reason = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        warn(f"sensitivity: not computed ({reason}); the study's other files are written")
        sens = {"method": "rbd_fast", "note": f"not computed: {reason}"}
    summary["sensitivity"] = sens
    summary["command"] = command
    with atomic_output(out, generator=GENERATOR) as tmp:
        pq.write_table(result.to_arrow(), tmp / "samples.parquet")
        for n, case in enumerate(summary["worst_cases"], start=1):
            folder = tmp / "worst" / f"{n:02d}-sample-{case['sample']}"
            folder.mkdir(parents=True)
            (folder / "run.json").write_text(
                json.dumps(_finite(run_config(result, case["sample"])), indent=2) + "\n", encoding="utf-8")
            case["run_json"] = str(Path("worst") / folder.name / "run.json")
        names = key_metrics(result)
        files = ["samples.parquet", "summary.json"]
        if names:
            plot_metrics(result, tmp / "metrics.png", names)
            files.append("metrics.png")
        if rank_metric in names and result.spec.space.dim:
            param = _most_influential(result, sens, rank_metric)
            plot_influence(result, tmp / "influence.png", param, rank_metric)
            summary["most_influential"] = {"metric": rank_metric, "parameter": param}
            files.append("influence.png")
        files += write_interactive(result, summary, tmp, out, names=names, config=lambda r, i: _finite(run_config(r, i)),
                                   influential=summary.get("most_influential", {}).get("parameter"))
        summary["files"] = files + [c["run_json"] for c in summary["worst_cases"]]
        (tmp / "summary.json").write_text(json.dumps(_finite(summary), indent=2, allow_nan=False) + "\n",
                                          encoding="utf-8")
    return summary
