"""Outputs of a tuning run: the params TOML, the convergence CSV and plot, a comparison table."""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ehservo.core.plot import pyplot as _pyplot
from ehservo.model.parameters import SystemParameters
from ehservo.optimize.tuning.driver import TuningResult

__all__ = ["comparison_table", "write_tuned_toml", "write_convergence_csv", "plot_convergence"]


def comparison_table(results: Mapping[str, Sequence[TuningResult]], *, scale: float = 1.0,
                     unit: str = "") -> str:
    """Markdown table of final best costs per method (mean, std, median, best, worst).

    ``scale`` multiplies the costs for display (e.g. 1e3 for mm s); also shown:
    the cost at a quarter and at half of the budget (median over seeds) and
    the mean wall time.
    """
    label = f" [{unit}]" if unit else ""
    lines = [
        f"| method | runs | candidates | mean{label} | std | median | best | worst | "
        f"median at 25 % | median at 50 % | mean wall [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for method, runs in results.items():
        final = np.array([r.cost for r in runs]) * scale

        def at(frac: float) -> float:
            vals = []
            for r in runs:
                target = frac * r.n_agents * r.n_iter
                k = int(np.searchsorted(r.nfev_history, target))
                vals.append(r.history[min(k, len(r.history) - 1)])
            return float(np.median(vals)) * scale

        std = float(np.std(final, ddof=1)) if final.size > 1 else 0.0
        lines.append(
            f"| {method} | {len(runs)} | {runs[0].nfev} | {np.mean(final):.5g} | {std:.3g} | "
            f"{np.median(final):.5g} | {np.min(final):.5g} | {np.max(final):.5g} | "
            f"{at(0.25):.5g} | {at(0.5):.5g} | {np.mean([r.wall_time for r in runs]):.2f} |"
        )
    return "\n".join(lines)


def _toml_value(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_toml_value(v) for v in np.asarray(value).tolist()] if isinstance(value, np.ndarray) \
            else [_toml_value(v) for v in value]
    return value


def write_tuned_toml(result: TuningResult, path: str | Path, *, command: str = "",
                     date: str | None = None, carry: Mapping[str, Any] | None = None) -> Path:
    """Write a params file ``ehservo simulate --params`` can run: the same plant, path and stage.

    Tables: ``[controller]`` (kind, gains), ``[plant]`` when the plant's
    parameters differ from Table 1, ``[bench]`` (the bench's ``BenchParameters``)
    when they differ from the defaults, ``[estimator]`` / ``[daq]`` when the problem
    set them explicitly, ``[simulation] substeps`` when the problem fixed them,
    ``[actuator]`` when the runs had an actuator-path stage, the raw tables of
    ``carry`` (e.g. the ``[uncertainty]`` of the parameter file read, kept so that
    the file describes everything it was made from), and ``[tuning]`` (ignored by
    the reader): command,
    method, seed, cost, index, budget, scenarios, noise seeds, date (UTC, ISO
    8601), the search box (``bounds``), the tuned ``point``, the parameters that
    sit on a bound (``on_bound``) and the constraint report (``constraints``:
    name, limit, margin, whether active at the optimum).
    """
    import tomli_w

    from ehservo import __version__

    if result.controller is None:
        raise ValueError("result: no feasible controller to write")
    problem = result.problem
    data: dict[str, Any] = {
        "controller": {"kind": result.controller.name,
                       "gains": {k: _toml_value(v) for k, v in result.controller.gains().items()}},
    }
    if problem.plant.params != SystemParameters():
        data["plant"] = problem.plant.params.to_dict()
    if problem.estimator is not None:
        data["estimator"] = {k: _toml_value(v) for k, v in problem.estimator.to_dict().items()}
    if problem.daq is not None:
        data["daq"] = {k: _toml_value(v) for k, v in problem.daq.to_dict().items()}
    bench = getattr(problem.plant, "bench", None)
    if bench is not None and bench != type(bench)():
        data["bench"] = {k: _toml_value(v) for k, v in bench.to_dict().items() if v is not None}
    if problem.substeps is not None:
        data["simulation"] = {"substeps": int(problem.substeps)}
    if problem.actuator is not None and not problem.actuator.is_off:
        data["actuator"] = {k: _toml_value(v) for k, v in problem.actuator.to_dict().items() if v is not None}
    for name, table in (carry or {}).items():
        if table is not None and name not in data:
            data[name] = dict(table)
    tuning: dict[str, Any] = {
        "command": command,
        "method": result.method,
        "plant": problem.plant.name,
        "index": problem.index,
        "cost": float(result.cost),
        "overshoot_weight": problem.overshoot_weight,
        "tv_weight": problem.tv_weight,
        "agents": result.n_agents,
        "iterations": result.n_iter,
        "candidates": result.nfev,
        "scenarios": [s.name for s in problem.scenarios],
        "durations_s": [s.duration for s in problem.scenarios],
        "noise_seed": int(problem.noise_seed),
        "date": date or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "ehservo": __version__,
    }
    if getattr(problem.plant, "family", "") == "fmu":  # not a registry plant: the FMU file instead
        del tuning["plant"]
        tuning["fmu"] = str(problem.plant.path)
    if result.seed is not None:
        tuning["seed"] = result.seed
    tuning["noise_seeds"] = list(problem.seeds)
    tuning["bounds"] = {p.name: [p.low, p.high] for p in problem.parameters}
    tuning["point"] = {p.name: float(v) for p, v in zip(problem.parameters, result.x)}
    tuning["on_bound"] = problem.on_bound(result.x)  # {} when no tuned parameter sits on a bound
    tuning["constraints"] = [{k: _toml_value(v) for k, v in c.items()} for c in problem.constraint_report(result.x)]
    if hasattr(problem, "sampled"):  # robust tuning (ehservo.robust.tuning): where its plants came from
        tuning["robust_stat"] = problem.stat
        tuning["robust_samples"] = len(problem.sampled)
        if problem.uncertainty:
            tuning["robust_uncertainty"] = problem.uncertainty
        if problem.sample_seed is not None:
            tuning["robust_seed"] = int(problem.sample_seed)
            tuning["robust_design"] = problem.design
        nominal = problem.nominal_problem
        tuning["nominal_plant_cost"] = float(nominal.evaluate([result.controller], all_terms=False).total[0])
        tuning["nominal_plant_constraints"] = [{k: _toml_value(v) for k, v in c.items()}
                                               for c in nominal.constraint_report(result.x)]
    data["tuning"] = tuning
    path = Path(path)
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def write_convergence_csv(result: TuningResult, path: str | Path) -> Path:
    """``iteration,nfev,best_cost``, one row per batch."""
    path = Path(path)
    it = np.arange(1, result.nit + 1)
    data = np.column_stack([it, result.nfev_history, result.history])
    np.savetxt(path, data, delimiter=",", header="iteration,nfev,best_cost", comments="",
               fmt=["%d", "%d", "%.12g"])
    return path


def plot_convergence(results: Mapping[str, Sequence[TuningResult]] | TuningResult,
                     path: str | Path | None = None, *, title: str | None = None,
                     scale: float = 1.0, unit: str = "", relative_to: float | None = None,
                     floor: float = 1e-7, ax=None):
    """Best cost so far versus candidates evaluated (log scale).

    ``results`` is one result, or ``{label: [results]}``; for several runs per
    label the median is drawn with the min-max band over the runs. With
    ``relative_to = J*`` (e.g. the best cost any run found) the excess
    ``J / J* - 1`` is drawn instead, floored at ``floor``: it separates methods
    whose costs agree to a fraction of a percent.
    """
    plt = _pyplot()
    if isinstance(results, TuningResult):
        results = {results.method: [results]}
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
    else:
        fig = ax.figure
    for label, runs in results.items():
        n = min(len(r.history) for r in runs)
        H = np.array([r.history[:n] for r in runs])
        if relative_to is not None:
            H = np.maximum(H / relative_to - 1.0, floor)
        else:
            H = H * scale
        nf = runs[0].nfev_history[:n]
        line, = ax.step(nf, np.median(H, axis=0), where="post", lw=1.4,
                        label=f"{label} (median of {len(runs)})" if len(runs) > 1 else label)
        if len(runs) > 1:
            ax.fill_between(nf, H.min(axis=0), H.max(axis=0), alpha=0.2, step="post",
                            color=line.get_color(), lw=0)
    ax.set_yscale("log")
    ax.set_xlabel("candidates evaluated")
    if relative_to is not None:
        ax.set_ylabel("excess cost J / J* - 1")
    else:
        ax.set_ylabel(f"best cost{f' [{unit}]' if unit else ''}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    if own and path is not None:
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig
