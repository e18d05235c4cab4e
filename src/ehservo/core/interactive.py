"""Interactive plotly figures for the HTML reports (``report.html``, robustness ``report.html``, ``fit.html``).

Every page carries ONE inline copy of plotly.js (:func:`plotly_script`, in the
page's ``<head>``) and its figures as ``<div>`` fragments without it
(:func:`figure_html`: ``include_plotlyjs=False``, ``include_mathjax=False``, a
config with no link to a plotly server), so a page works offline, from a file,
with nothing fetched from the network. The static PNGs stay for ``report.md``.

The builders are pure functions of plain arrays (SI units in, display units
out, stated in every axis title and hover label):

* :func:`timeseries_figure`: panels of signals sharing the time axis (zoom on
  one zooms them all), hover ``t = ... s``, ``y = ... mm``; its data alone
  (:func:`timeseries_spec`, no plotly) can go to a worker process, which makes
  the figure (:func:`spec_figure`);
* :func:`scatter_figure`: one point per Monte Carlo sample, its hover text
  given by the caller (parameters and the replay command), a click shows the
  text below the figure where it can be copied;
* :func:`histogram_figure`: histograms of several metrics;
* :func:`fit_figure`: measured against simulated, and the residual, per channel.

Long signals are reduced to the min/max envelope of :data:`BUCKETS` buckets
(:func:`envelope`): what a line of 10^4 samples looks like at page size, with
its extremes kept (a chattering command still draws as a band). The lines go
to the page as float32 (:func:`_f32`: 7 significant digits, the hover shows 5),
half the bytes of float64 in plotly's base64 arrays.
"""

from __future__ import annotations

import copy
import functools
import html
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["BUCKETS", "CONFIG", "Channel", "Line", "Panel", "envelope", "plotly_script", "figure_html", "page",
           "TimeseriesSpec", "timeseries_spec", "spec_figure", "timeseries_figure", "scatter_figure", "click_to_show", "histogram_figure", "fit_figure"]

#: buckets of the min/max envelope of a long signal (2 points each)
BUCKETS = 1000
#: plotly's config for every figure: no plotly logo or cloud link, nothing that loads from the network
CONFIG = {"displaylogo": False, "showSendToCloud": False,
          "responsive": True, "scrollZoom": False}
_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


@dataclass(frozen=True, eq=False)
class Line:
    """One signal of a panel: its name, values in SI units and, optionally, a dash style."""

    name: str
    y: np.ndarray
    dash: str = "solid"


@dataclass(frozen=True, eq=False)
class Panel:
    """A row of a time-series figure: the quantity, its display unit, the factor SI -> display, its lines."""

    quantity: str
    unit: str
    lines: Sequence[Line]
    scale: float = 1.0

    def axis_title(self) -> str:
        return f"{self.quantity} [{self.unit}]" if self.unit else self.quantity


@dataclass(frozen=True, eq=False)
class Channel:
    """A fitted channel: name, display unit, factor SI -> display, measured and simulated values, fit [%]."""

    name: str
    unit: str
    scale: float
    measured: np.ndarray
    simulated: np.ndarray
    fit_percent: float = float("nan")


def _go():
    import plotly.graph_objects as go

    return go


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = BUCKETS) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of ``y`` in each of ``buckets`` equal runs of samples, in time order (the rest kept).

    A signal of at most ``2 * buckets`` samples is returned as it is. The
    result holds every bucket's extreme values at their own times, so the
    maximum and minimum of the whole signal are kept exactly.

    Examples
    --------
    >>> t = np.arange(10.0); y = np.array([0, 5, 1, 2, -3, 4, 0, 0, 1, 9.0])
    >>> tt, yy = envelope(t, y, buckets=2)
    >>> tt.tolist(), yy.tolist()
    ([1.0, 4.0, 6.0, 9.0], [5.0, -3.0, 0.0, 9.0])
    """
    t, y = np.asarray(t), np.asarray(y)
    if buckets < 1:
        raise ValueError(f"buckets: must be >= 1 (got {buckets})")
    n = t.size
    if n <= 2 * buckets:
        return t, y
    k = n // buckets
    m = k * buckets
    yb, tb = y[:m].reshape(buckets, k), t[:m].reshape(buckets, k)
    lo, hi = np.argmin(yb, axis=1), np.argmax(yb, axis=1)
    rows = np.arange(buckets)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def plotly_script() -> str:
    """The one ``<script>`` holding plotly.js inline (about 5 MB), for a page's ``<head>``."""
    from plotly.offline import get_plotlyjs

    return f'<script type="text/javascript">{get_plotlyjs()}</script>'


def figure_html(fig, div_id: str, *, post_script: str | None = None) -> str:
    """A figure as a ``<div>`` and its ``<script>``, without plotly.js or MathJax (:func:`plotly_script`)."""
    import plotly.io as pio

    return pio.to_html(fig, include_plotlyjs=False, include_mathjax=False, full_html=False, config=CONFIG,
                       div_id=div_id, post_script=post_script, default_height=f"{fig.layout.height or 450}px")


def page(title: str, body: Sequence[str], *, style: str = "") -> str:
    """A complete HTML page: plotly.js once in the head, then ``body`` (HTML fragments)."""
    base = ("body{font-family:sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}"
            "table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}"
            "th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}th{background:#eee}"
            "pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}.note{font-size:0.85em;color:#555}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{base}{style}</style>\n{plotly_script()}\n</head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def _f32(t: np.ndarray, y: np.ndarray, buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """The envelope of a line as float32 arrays, for the page."""
    tt, yy = envelope(t, y, buckets)
    return tt.astype(np.float32), yy.astype(np.float32)


def _t_hover(unit: str) -> str:
    return "t = %{x:.6~g} s<br>%{fullData.name}: %{y:.5~g} " + unit + "<extra></extra>"


@functools.lru_cache(maxsize=16)
def _stacked_layout(rows: int) -> str:
    """The layout (JSON) of ``rows`` subplots stacked over one shared time axis: plotly's own
    ``make_subplots(rows, 1, shared_xaxes=True, vertical_spacing=0.04)``, computed once per row count."""
    from plotly.subplots import make_subplots

    return make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=0.04).layout.to_plotly_json()


@dataclass(frozen=True, eq=False)
class TimeseriesSpec:
    """What :func:`timeseries_figure` draws, as plain data (no plotly object): the traces (dicts,
    float32 envelopes), the panels' axis titles top to bottom, the title and the height [px].
    Cheap to pickle, so a worker process can build the figure (:func:`spec_figure`)."""

    title: str
    traces: tuple
    axis_titles: tuple[str, ...]
    height: int


def timeseries_spec(title: str, t: np.ndarray, panels: Sequence[Panel], *, buckets: int = BUCKETS,
                    row_height: int = 230) -> TimeseriesSpec:
    """The data of :func:`timeseries_figure` (its arguments), without importing plotly."""
    if not panels:
        raise ValueError("panels: needs at least one panel")
    colors: dict[str, str] = {}
    data = []
    for row, p in enumerate(panels, start=1):
        axis = "" if row == 1 else str(row)
        for line in p.lines:
            first = line.name not in colors
            color = colors.setdefault(line.name, _COLORS[len(colors) % len(_COLORS)])
            x, y = _f32(np.asarray(t, float), np.asarray(line.y, float) * p.scale, buckets)
            data.append({"type": "scatter", "x": x, "y": y, "name": line.name, "mode": "lines",
                         "legendgroup": line.name, "showlegend": first,
                         "line": {"color": color, "width": 1.2, "dash": line.dash},
                         "hovertemplate": _t_hover(p.unit), "xaxis": f"x{axis}", "yaxis": f"y{axis}"})
    return TimeseriesSpec(title, tuple(data), tuple(p.axis_title() for p in panels),
                          90 + row_height * len(panels))


def spec_figure(spec: TimeseriesSpec):
    """The plotly figure of a :class:`TimeseriesSpec`: the traces and the layout as plain dicts,
    validated once by ``go.Figure`` (the same figure as ``make_subplots`` + ``add_trace`` +
    ``update_*``, 7x faster)."""
    rows = len(spec.axis_titles)
    layout = copy.deepcopy(_stacked_layout(rows))
    for row, text in enumerate(spec.axis_titles, start=1):
        layout[f"yaxis{'' if row == 1 else row}"]["title"] = {"text": text}
    layout[f"xaxis{'' if rows == 1 else rows}"]["title"] = {"text": "t [s]"}
    layout.update(title={"text": spec.title}, height=spec.height, hovermode="closest",
                  margin={"l": 70, "r": 20, "t": 50, "b": 40}, template="plotly_white")
    return _go().Figure(data=list(spec.traces), layout=layout)


def timeseries_figure(title: str, t: np.ndarray, panels: Sequence[Panel], *, buckets: int = BUCKETS,
                      row_height: int = 230):
    """Panels of signals over one shared, zoomable time axis [s]; each line's hover gives t and its value with
    the panel's unit. Lines of one name share a colour across panels (legend once).

    ``spec_figure(timeseries_spec(...))``: the data in this process, the plotly figure from it.
    """
    return spec_figure(timeseries_spec(title, t, panels, buckets=buckets, row_height=row_height))


def scatter_figure(title: str, x: np.ndarray, y: np.ndarray, *, x_title: str, y_title: str,
                   hover: Sequence[str], custom: Sequence[str] | None = None, failed: np.ndarray | None = None,
                   failed_y: float | None = None):
    """One point per sample, ``hover[i]`` its hover text (HTML ``<br>`` line breaks); ``custom[i]`` (default
    the hover text) is what a click on it shows below the figure. Failed samples (``failed`` mask) are
    red crosses drawn at ``failed_y`` (default: the top of the others)."""
    go = _go()
    x, y = np.asarray(x, float), np.asarray(y, float)
    hover = np.asarray(list(hover), dtype=object)
    custom = hover if custom is None else np.asarray(list(custom), dtype=object)
    if not (x.size == y.size == hover.size == custom.size):
        raise ValueError(f"scatter: x, y, hover, custom must have one length (got {x.size}, {y.size}, "
                         f"{hover.size}, {custom.size})")
    bad = np.zeros(x.size, bool) if failed is None else np.asarray(failed, bool)
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=x[~bad], y=y[~bad], mode="markers", name="samples", text=list(hover[~bad]),
                             customdata=list(custom[~bad]), hovertemplate="%{text}<extra></extra>",
                             marker={"size": 7, "color": "#1f77b4", "opacity": 0.75}))
    if bad.any():
        ok = y[~bad][np.isfinite(y[~bad])]
        top = failed_y if failed_y is not None else (float(ok.max()) if ok.size else 1.0)
        fig.add_trace(go.Scatter(x=x[bad], y=np.full(int(bad.sum()), top), mode="markers", name="failed",
                                 text=list(hover[bad]), customdata=list(custom[bad]),
                                 hovertemplate="%{text}<extra></extra>",
                                 marker={"size": 9, "color": "#d62728", "symbol": "x"}))
    fig.update_layout(title=title, xaxis_title=x_title, yaxis_title=y_title, height=480, hovermode="closest",
                      template="plotly_white", margin={"l": 70, "r": 20, "t": 50, "b": 50})
    return fig


def click_to_show(target_id: str) -> str:
    """A ``post_script`` for :func:`figure_html`: a click on a point writes its ``customdata`` into the
    element ``target_id`` (where the text can be selected and copied)."""
    return ("var gd = document.getElementById('{plot_id}');"
            "gd.on('plotly_click', function (ev) {"
            f"  document.getElementById('{target_id}').textContent = ev.points[0].customdata;"
            "});")


def histogram_figure(title: str, columns: Sequence[tuple[str, str, np.ndarray]], *, per_row: int = 3):
    """One histogram per ``(title, unit, values)`` (values already in the display unit; non-finite dropped);
    the hover gives the bin's range with the unit and its count."""
    from plotly.subplots import make_subplots

    if not columns:
        raise ValueError("columns: needs at least one metric")
    cols = max(1, min(per_row, len(columns)))
    rows = -(-len(columns) // cols)
    fig = make_subplots(rows=rows, cols=cols, subplot_titles=[c[0] for c in columns],
                        vertical_spacing=0.5 / rows, horizontal_spacing=0.08)
    go = _go()
    for k, (name, unit, values) in enumerate(columns):
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        fig.add_trace(go.Histogram(x=v, name=name, showlegend=False, marker={"color": "#1f77b4"},
                                   nbinsx=int(min(50, max(5, v.size // 5))),
                                   hovertemplate=f"%{{x}} {unit}<br>%{{y}} samples<extra>{html.escape(name)}</extra>"),
                      row=k // cols + 1, col=k % cols + 1)
        fig.update_xaxes(title_text=unit, row=k // cols + 1, col=k % cols + 1)
    fig.update_layout(title=title, height=80 + 260 * rows, template="plotly_white", bargap=0.05,
                      margin={"l": 60, "r": 20, "t": 80, "b": 40})
    return fig


def fit_figure(title: str, t: np.ndarray, channels: Sequence[Channel], *, buckets: int = BUCKETS):
    """Per channel a row: measured and simulated (left), the residual measured - simulated (right), all on one
    zoomable time axis [s], each hover with the channel's unit."""
    from plotly.subplots import make_subplots

    if not channels:
        raise ValueError("channels: needs at least one channel")
    titles = []
    for c in channels:
        titles += [f"{c.name}: fit {c.fit_percent:.1f} %", f"{c.name}: residual measured - simulated"]
    fig = make_subplots(rows=len(channels), cols=2, shared_xaxes=True, subplot_titles=titles,
                        horizontal_spacing=0.09, vertical_spacing=0.35 / len(channels))
    go = _go()
    t = np.asarray(t, float)
    for row, c in enumerate(channels, start=1):
        meas, sim = np.asarray(c.measured, float) * c.scale, np.asarray(c.simulated, float) * c.scale
        for name, y, color, col in (("measured", meas, "#1f77b4", 1), ("simulated", sim, "#ff7f0e", 1),
                                    ("residual", meas - sim, "#d62728", 2)):
            xx, yy = _f32(t, y, buckets)
            fig.add_trace(go.Scatter(x=xx, y=yy, name=name, mode="lines", legendgroup=name,
                                     showlegend=row == 1, line={"color": color, "width": 1.0},
                                     hovertemplate=_t_hover(c.unit)), row=row, col=col)
        unit = f" [{c.unit}]" if c.unit else ""
        fig.update_yaxes(title_text=f"{c.name}{unit}", row=row, col=1)
        fig.update_yaxes(title_text=f"residual{unit}", row=row, col=2)
    for col in (1, 2):
        fig.update_xaxes(title_text="t [s]", row=len(channels), col=col)
    fig.update_layout(title=title, height=100 + 280 * len(channels), hovermode="closest",
                      template="plotly_white", margin={"l": 70, "r": 20, "t": 80, "b": 40})
    return fig
