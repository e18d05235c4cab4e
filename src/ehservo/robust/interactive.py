"""The robustness study's interactive page (``report.html``) and the per-sample replay files.

``report.html`` beside ``samples.parquet`` shows (figures of
:mod:`ehservo.core.interactive`, plotly.js inline once, offline):

* the rank metric against a varied parameter, one point per sample shown
  (a menu picks the parameter; the most influential one first); a sample's
  hover gives its metric and parameters with their units and the command
  that replays it, ``ehservo simulate --config OUT/replay/sample-I.json``;
  a click writes that command below the figure, where it can be copied;
* histograms of the key metrics in their display units.

At most :data:`MAX_SHOWN` samples are shown and given a replay file: the
first ones of the design (a Sobol'/LHS design is space-filling from its
start) and every worst case. ``replay/sample-I.json`` is the run.json of
sample ``I`` (:func:`ehservo.robust.report.run_config`, the same as
``worst/``'s), so ``simulate --config`` reruns it and reproduces its metrics.
"""

from __future__ import annotations

import html
import json
import shlex
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ehservo.analysis.vocabulary import METRICS
from ehservo.core.interactive import click_to_show, figure_html, histogram_figure, page, scatter_figure
from ehservo.robust.uncertainty import FIELD_UNITS

__all__ = ["MAX_SHOWN", "shown_samples", "replay_command", "sample_hover", "metric_display",
           "write_interactive"]

#: samples shown in the scatter, each with its replay file (the worst cases always among them)
MAX_SHOWN = 1000


def shown_samples(n: int, worst: Sequence[int], limit: int = MAX_SHOWN) -> np.ndarray:
    """The samples shown: the first ``limit`` of ``n`` and every worst case, sorted.

    Examples
    --------
    >>> shown_samples(5, [3]).tolist(), shown_samples(10, [8, 2], limit=3).tolist()
    ([0, 1, 2, 3, 4], [0, 1, 2, 8])
    """
    if limit < 1:
        raise ValueError(f"limit: must be >= 1 (got {limit})")
    return np.union1d(np.arange(min(n, limit)), np.asarray(list(worst), dtype=int)).astype(int)


def replay_file(i: int) -> str:
    """The replay file of sample ``i`` relative to the study folder."""
    return f"replay/sample-{i}.json"


def replay_command(out: str | Path, i: int) -> str:
    """The shell command that replays sample ``i`` of the study written to ``out`` (as given)."""
    return f"ehservo simulate --config {shlex.quote(Path(out).joinpath(replay_file(i)).as_posix())}"


def metric_display(name: str) -> tuple[str, str, float]:
    """``(label, unit, factor from the JSON value)`` of a metric (``analysis.vocabulary.METRICS``)."""
    m = METRICS.get(name)
    if m is None:
        return name.replace("_", " "), "", 1.0
    return m.label, m.unit, m.scale


def _param_text(name: str, value: float) -> str:
    unit = FIELD_UNITS.get(name, ("", ""))[1]
    return f"{name} = {value:.6g} {unit}".rstrip()


def sample_hover(i: int, params: Mapping[str, float], metric: str, value: float, command: str,
                 reason: str = "") -> str:
    """A sample's hover text (HTML line breaks): its metric, parameters with units, the replay command."""
    label, unit, scale = metric_display(metric)
    head = (f"sample {i}: failed: {reason}" if reason else
            f"sample {i}: {metric} = {value * scale:.6g} {unit}".rstrip())
    return "<br>".join([html.escape(head), *(html.escape(_param_text(k, v)) for k, v in params.items()),
                        html.escape(command)])


def _scatter(result, rank_metric: str, order: Sequence[str], shown: np.ndarray, out: str | Path):
    """The scatter of the rank metric against ``order[0]``, a menu switching its x to each parameter."""
    names = list(result.spec.space.names)
    values = result.design.values[shown]
    failed = result.columns["failed"][shown]
    reasons = result.columns["reason"][shown]
    label, unit, scale = metric_display(rank_metric)
    y = result.columns[rank_metric][shown] * scale
    commands = [replay_command(out, int(i)) for i in shown]
    hover = [sample_hover(int(i), dict(zip(names, values[k].tolist())), rank_metric,
                          float(result.columns[rank_metric][i]), commands[k],
                          str(reasons[k]) if failed[k] else "") for k, i in enumerate(shown)]

    def x_title(p: str) -> str:
        u = FIELD_UNITS.get(p, ("", ""))[1]
        return f"{p} [{u}]" if u else p

    first = names.index(order[0])
    fig = scatter_figure(f"{label} of each sample (hover: its parameters and replay command; click: copy it)",
                         values[:, first], y, x_title=x_title(order[0]), y_title=label, hover=hover,
                         custom=commands, failed=failed)
    if len(names) > 1:
        buttons = []
        for p in order:
            j = names.index(p)
            xs = [values[~failed, j]] + ([values[failed, j]] if failed.any() else [])
            buttons.append({"label": p, "method": "update", "args": [{"x": xs}, {"xaxis.title.text": x_title(p)}]})
        fig.update_layout(updatemenus=[{"buttons": buttons, "x": 1.0, "xanchor": "right", "y": 1.12,
                                        "yanchor": "top", "showactive": True}])
    return fig


def _histograms(result, names: Sequence[str]):
    ok = ~result.columns["failed"]
    cols = []
    for m in names:
        label, unit, scale = metric_display(m)
        cols.append((label, unit, result.columns[m][ok] * scale))
    return histogram_figure(f"Key metrics over the {int(ok.sum())} successful samples", cols)


def _worst_table(summary: Mapping[str, Any], out: str | Path) -> str:
    rm = summary["rank_metric"]
    label, unit, scale = metric_display(rm)
    rows = "".join(f"<tr><td>{c['sample']}</td><td>{c[rm] * scale:.6g}</td>"
                   f"<td style=\"text-align:left\"><code>{html.escape(replay_command(out, c['sample']))}</code></td></tr>"
                   for c in summary["worst_cases"])
    return (f"<table><thead><tr><th>sample</th><th>{html.escape(label)}</th><th>replay</th></tr></thead>"
            f"<tbody>{rows}</tbody></table>")


def write_interactive(result, summary: Mapping[str, Any], root: Path, out: str | Path, *, names: Sequence[str],
                      influential: str | None, config: Callable[[Any, int], dict],
                      limit: int | None = None) -> list[str]:
    """Write ``replay/sample-I.json`` for the samples shown (:func:`shown_samples`, at most ``limit``, default
    :data:`MAX_SHOWN`, plus the worst cases) and ``report.html`` into ``root`` (the folder being built for
    ``out``); ``config(result, i)`` is sample ``i``'s run.json content. Returns the files written."""
    spec = result.spec
    rm = summary["rank_metric"]
    shown = shown_samples(spec.samples, [c["sample"] for c in summary["worst_cases"]],
                          MAX_SHOWN if limit is None else limit)
    (root / "replay").mkdir()
    for i in shown:
        (root / replay_file(int(i))).write_text(json.dumps(config(result, int(i)), indent=1) + "\n",
                                                encoding="utf-8")
    body = [f"<h1>{html.escape(spec.controller.name)} on {html.escape(spec.plant.name)}: robustness</h1>",
            f"<p>{spec.samples} samples, {result.n_failed} failed; {shown.size} shown, each replayed by "
            f"<code>ehservo simulate --config {html.escape(Path(out).as_posix())}/replay/sample-I.json</code> "
            "(from the folder the study was run in).</p>"]
    if summary.get("command"):
        body.append(f"<pre>{html.escape(summary['command'])}</pre>")
    if spec.space.dim and rm in result.columns:
        order = [influential] if influential else []
        order += [p for p in spec.space.names if p not in order]
        body += ["<h2>Samples</h2>", figure_html(_scatter(result, rm, order, shown, out), "samples",
                                                 post_script=click_to_show("replay")),
                 '<p class="note">clicked sample\'s replay command:</p><pre id="replay">(click a point)</pre>']
    if names:
        body += ["<h2>Key metrics</h2>", figure_html(_histograms(result, names), "metrics")]
    body += [f"<h2>Worst cases by {html.escape(rm)}</h2>", _worst_table(summary, out),
             '<p class="note">The static figures metrics.png and influence.png are beside this page; every '
             "number is in samples.parquet and summary.json.</p>"]
    (root / "report.html").write_text(page(f"robustness: {spec.controller.name} on {spec.plant.name}", body),
                                      encoding="utf-8")
    return ["report.html", "replay/"]
