"""The report's figures: one per case in the paper's layout, one overview per study (matplotlib).

Each figure is made in two steps: :func:`case_figure` / :func:`overview_figure`
take what the figure shows out of the study (plain numbers, strings and arrays:
:class:`FigureCase`, :class:`FigureRun`, picklable), and :func:`draw_case` /
:func:`draw_overview` draw it. The drawing needs only numpy and matplotlib, so
``ehservo reproduce`` runs it in worker processes that never load the
simulation (:mod:`ehservo.study.workers`); :func:`plot_case` and
:func:`plot_overview` do both steps in this process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ehservo.core.plot import figure as _figure

if TYPE_CHECKING:  # only for the annotations: the drawing functions need neither
    from ehservo.study.run import RunRecord, Study
    from ehservo.study.scenarios import Case

__all__ = ["FigureCase", "FigureRun", "case_figure", "overview_figure", "draw_case", "draw_overview", "draw_sweep",
           "plot_case", "plot_overview", "warm_up"]


@dataclass(frozen=True, eq=False)
class FigureRun:
    """What a figure shows of one run: its label, whether it failed, its signals."""

    label: str
    failed: bool
    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    e: np.ndarray | None = None
    u: np.ndarray | None = None
    #: the steady-state value [m] of a step (widens the zoom), None if undefined
    steady_state: float | None = None
    #: the controller's internal signal shown in its own panel: ("s" or "p", values), if logged
    internal: tuple[str, np.ndarray] | None = None


@dataclass(frozen=True, eq=False)
class FigureCase:
    """What a figure shows of its case: kind, reference numbers, title."""

    id: str
    kind: str  # "step" or "sine"
    heading: str  # the figure's title
    panel: str  # the case's title in an overview panel
    reference: Mapping[str, float | None]  # at, initial, final_value (step); omega, amplitude (sine)

_INTERNAL = ("s", "p")  # the sliding variable (SMC family) and the DSVSC selection parameter
#: their units: s = c1 e1 + c2 e2 + e3 on the volt scale (Eq. 19; e3 in V/s^2), p dimensionless
_INTERNAL_UNITS = {"s": "V/s²", "p": "-"}


def internal_limits(values: np.ndarray, *, share: float = 0.5) -> tuple[float, float] | None:
    """The y range of an internal signal's panel: the central ``100 - 2 share`` % of its values
    with a 10 % margin, when the rest (a spike at the step, say) would flatten the panel;
    ``None`` when all of it fits in that range.

    Examples
    --------
    >>> v = np.r_[np.zeros(999), 4e5]; v[::2] = 1.0
    >>> internal_limits(v)
    (-0.1, 1.1)
    >>> internal_limits(np.linspace(0, 1, 11)) is None
    True
    """
    finite = np.asarray(values, float)
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return None
    lo, hi = np.percentile(finite, [share, 100.0 - share])
    pad = 0.1 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    lo, hi = float(lo - pad), float(hi + pad)
    if finite.min() >= lo and finite.max() <= hi:
        return None
    return lo, hi


def _envelope(t: np.ndarray, y: np.ndarray, buckets: int = 1200) -> tuple[np.ndarray, np.ndarray]:
    """Min/max per bucket, interleaved ("peak detect"): what a long line looks like at figure size.

    A chattering command switching every sample draws as a band either way; drawing the
    envelope instead of 10^4 segments makes the figures several times faster.
    """
    n = t.size
    if n <= 2 * buckets:
        return t, y
    k = n // buckets
    m = k * buckets
    yb = y[:m].reshape(buckets, k)
    tb = t[:m].reshape(buckets, k)
    lo_i, hi_i = np.argmin(yb, axis=1), np.argmax(yb, axis=1)
    first = np.minimum(lo_i, hi_i)
    second = np.maximum(lo_i, hi_i)
    rows = np.arange(buckets)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def _line(ax, t, y, *args, **kwargs):
    ax.plot(*_envelope(t, y), *args, **kwargs)


#: PNG encoding of the report's figures: zlib level 3 instead of 6 writes them in about
#: 8 % less time for 10 % more bytes
_PNG = {"compress_level": 3}

_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def _crest(case: FigureCase, t: np.ndarray, r: np.ndarray) -> float:
    """Time of the highest reference sample in the last period of a sine."""
    period = 2.0 * math.pi / case.reference["omega"]
    last = np.flatnonzero(t >= t[-1] - period)
    return float(t[last[np.argmax(r[last])]]) if last.size else float(t[-1])


def _zoom_window(case: FigureCase, runs: Sequence[FigureRun]) -> slice:
    """Samples shown in the zoom panel: after the step, or around a crest of the last period."""
    t = runs[0].t
    if case.kind == "step":
        return slice(int(np.searchsorted(t, case.reference["at"])), None)
    tc = _crest(case, t, runs[0].r)
    win = 2.0 * math.pi / case.reference["omega"] / 40.0
    return slice(int(np.searchsorted(t, tc - win)), int(np.searchsorted(t, tc + win, side="right")))


def _zoom(ax, case: FigureCase, runs: Sequence[FigureRun]) -> None:
    t = runs[0].t
    r = runs[0].r
    ref = case.reference
    if case.kind == "step":
        final = ref["final_value"]
        span = abs(final - ref["initial"])
        lo, hi = final - 0.03 * span, final + 0.03 * span
        for run in runs:
            ss = run.steady_state
            if ss is not None:
                lo, hi = min(lo, ss - 0.01 * span), max(hi, ss + 0.01 * span)
        ax.set_xlim(ref["at"], t[-1])
        ax.set_ylim(lo * 1e3, hi * 1e3)
        _title(ax, "zoom: steady state")
    else:
        sel = _zoom_window(case, runs)
        tc = _crest(case, t, r)
        win = 2.0 * math.pi / ref["omega"] / 40.0
        crest, amp = float(r[sel].max()), ref["amplitude"]
        lo, hi = crest - 0.02 * amp, crest + 0.01 * amp
        for run in runs:  # widen to show the outputs, but not beyond +/-10 % of the amplitude
            if not run.failed:
                lo = max(min(lo, float(np.nanmin(run.y[sel]))), crest - 0.1 * amp)
                hi = min(max(hi, float(np.nanmax(run.y[sel]))), crest + 0.1 * amp)
        ax.set_xlim(tc - win, tc + win)
        ax.set_ylim(lo * 1e3, hi * 1e3)
        _title(ax, "zoom: a crest of the last period")


def _title(ax, text: str, fontsize: float = 9) -> None:
    # y given: matplotlib then keeps the title where it is instead of measuring every tick
    # label of the axes at each draw to lift it above an offset text (11 % of a case figure's
    # time); the axes never show one (:func:`_canvas`), so the title stands where it would
    ax.set_title(text, fontsize=fontsize, y=1.0)


def _figure_run(run: RunRecord, *, signals: bool = True) -> FigureRun:
    res = run.result
    internal = None
    if signals:
        name = next((n for n in _INTERNAL if n in res.signals), None)
        if name is not None:
            internal = (name, np.asarray(res.signals[name]))
    return FigureRun(run.label, bool(run.failed), res.t, res.r, res.y,
                     res.e if signals else None, res.u if signals else None,
                     run.metrics.get("steady_state_value_m") if signals else None, internal)


def _figure_case(case: Case) -> FigureCase:
    ref = case.reference
    if case.kind == "step":
        numbers = {"at": float(ref.at), "initial": float(ref.initial), "final_value": float(ref.final_value)}
    else:
        numbers = {"omega": float(ref.omega), "amplitude": float(ref.amplitude)}
    return FigureCase(case.id, case.kind, f"{case.figure + ': ' if case.figure else ''}{case.title}",
                      f"{case.figure or case.id}: {case.reference_text}", numbers)


def case_figure(case: Case, runs: Sequence[RunRecord]) -> tuple[FigureCase, list[FigureRun]]:
    """What the figure of ``case`` shows of it and of its ``runs`` (the arguments of :func:`draw_case`)."""
    return _figure_case(case), [_figure_run(r) for r in runs]


def overview_figure(cases: Sequence[Case], study: Study) -> list[tuple[FigureCase, list[FigureRun]]]:
    """What the overview of ``cases`` shows (the argument of :func:`draw_overview`)."""
    panels = []
    for case in cases:
        runs = [study.run(case.id, label) for label in case.controllers]
        panels.append((_figure_case(case), [_figure_run(r, signals=False) for r in runs if r is not None]))
    return panels


def _canvas(reuse: dict | None, key: tuple, figsize: tuple[float, float], nrows: int, ncols: int,
            adjust: Mapping[str, float]):
    """A figure with its grid of axes: new, or the one of the same layout in ``reuse``, emptied.

    Making the axes and their ticks is about a third of a figure's time; a
    process that draws many figures of one layout keeps them in ``reuse`` (a
    dict it owns, e.g. a figure worker's) and empties them between figures:
    the lines, legends, titles and labels go, the axes become visible and
    autoscaled again, so the figure draws exactly as a new one (the tests
    compare the PNG bytes).
    """
    if reuse is not None and key in reuse:
        from matplotlib.transforms import Bbox

        fig, axes = reuse[key]
        for ax in fig.axes:
            for line in list(ax.lines):
                line.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            ax.set_visible(True)
            ax.set_title("")
            ax.set_xlabel("")
            ax.set_ylabel("")
            ax.dataLim.set_points(Bbox.null().get_points())
            ax.ignore_existing_data_limits = True
            ax.set_autoscale_on(True)
        fig.suptitle("")
        return fig, axes
    fig = _figure(figsize=figsize)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    fig.subplots_adjust(**adjust)
    for ax in axes.flat:  # plain tick labels: no offset or exponent text beside an axis
        ax.ticklabel_format(axis="both", style="plain", useOffset=False)
    if reuse is not None:
        reuse[key] = (fig, axes)
    return fig, axes


def _case_layout(nrows: int) -> tuple:
    """The canvas of a case figure with ``nrows`` rows: (key, figsize, nrows, ncols, margins)."""
    height = 2.6 * nrows + 0.6
    return (("case", nrows), (11, height), nrows, 2,
            dict(left=0.085, right=0.985, top=1 - 0.75 / height, bottom=0.06, hspace=0.4, wspace=0.25))


def _overview_layout(n: int) -> tuple:
    """The canvas of an overview of ``n`` cases: (key, figsize, nrows, ncols, margins)."""
    ncols = 2 if n > 1 else 1
    nrows = (n + ncols - 1) // ncols
    height = 2.8 * nrows + 0.5
    return (("overview", nrows, ncols), (5.5 * ncols, height), nrows, ncols,
            dict(left=0.08, right=0.98, top=1 - 0.7 / height, bottom=0.07, hspace=0.4, wspace=0.2))


def draw_case(case: FigureCase, runs: Sequence[FigureRun], path: str | Path, *, dpi: int = 90,
              reuse: dict | None = None) -> Path:
    """The paper's layout for one case: responses, zoom, error, control, s and p.

    Panels: reference and every controller's position [mm]; the same zoomed
    on the steady state (step) or a crest (sine); the error r - y [mm]; the
    control u [V]; then one panel per internal signal: ``s`` of every
    controller of the SMC family that logs it, ``p`` of every DSVSC (one
    quantity and unit per panel, each controller in its colour of the other
    panels). ``reuse``: see :func:`_canvas`.
    """
    internal: dict[str, list[tuple[int, FigureRun]]] = {}
    for i, run in enumerate(runs):
        if run.internal is not None:
            internal.setdefault(run.internal[0], []).append((i, run))
    nrows = 2 + (len(internal) + 1) // 2
    fig, axes = _canvas(reuse, *_case_layout(nrows))
    t = runs[0].t
    zoom = _zoom_window(case, runs)
    for ax, sel in ((axes[0, 0], slice(None)), (axes[0, 1], zoom)):
        # the full view draws envelopes, the zoom the samples of its window
        draw = _line if sel == slice(None) else (lambda a, x, y, *p, **k: a.plot(x, y, *p, **k))
        draw(ax, t[sel], runs[0].r[sel] * 1e3, "k--", lw=1.0, label="reference")
        for i, run in enumerate(runs):
            draw(ax, t[sel], run.y[sel] * 1e3, color=_COLORS[i % len(_COLORS)], lw=1.1,
                 label=run.label.upper() + (" (failed)" if run.failed else ""))
        ax.set_ylabel("position [mm]")
    axes[0, 0].legend(loc="best", fontsize=8)
    _title(axes[0, 0], "response")
    _zoom(axes[0, 1], case, runs)
    for i, run in enumerate(runs):
        color = _COLORS[i % len(_COLORS)]
        _line(axes[1, 0], t, run.e * 1e3, color=color, lw=0.8, label=run.label.upper())
        _line(axes[1, 1], t, run.u, color=color, lw=0.6, label=run.label.upper())
    axes[1, 0].set_ylabel("error r - y [mm]")
    _title(axes[1, 0], "error")
    axes[1, 1].set_ylabel("control u [V]")
    _title(axes[1, 1], "control signal")
    axes[1, 1].legend(loc="best", fontsize=8)
    if case.kind == "step":
        # the error of a step is dominated by the step itself: show the tracking phase
        ref = case.reference
        span = abs(ref["final_value"] - ref["initial"]) * 1e3
        axes[1, 0].set_ylim(-0.1 * span, 0.1 * span)
    slots = [axes[2 + k // 2, k % 2] for k in range(2 * (nrows - 2))]
    for ax, (name, members) in zip(slots, internal.items()):
        for i, run in members:
            _line(ax, t, run.internal[1], color=_COLORS[i % len(_COLORS)], lw=0.7)
        limits = internal_limits(np.concatenate([run.internal[1] for _, run in members]))
        labels = ", ".join(run.label.upper() for _, run in members)
        _title(ax, f"{name} ({labels})" + (", spikes clipped" if limits else ""))
        ax.set_ylabel(f"{name} [{_INTERNAL_UNITS.get(name, '-')}]")
        if limits is not None:
            ax.set_ylim(*limits)
    for ax in slots[len(internal):]:
        ax.set_visible(False)
    # the time panels of a column share their time axis: only the lowest one labels it (the
    # tick labels are most of a figure's drawing time); the zoom has its own
    lowest = [max(r for r in range(nrows) if axes[r, c].get_visible()) for c in range(2)]
    for (r, c), ax in np.ndenumerate(axes):
        ax.grid(True, alpha=0.3)
        labelled = r == lowest[c] or (r, c) == (0, 1)
        ax.tick_params(axis="x", labelbottom=labelled)
        if labelled:
            ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle(case.heading, fontsize=10, y=0.995)
    path = Path(path)
    fig.savefig(path, dpi=dpi, pil_kwargs=_PNG)
    return path


def draw_overview(panels: Sequence[tuple[FigureCase, Sequence[FigureRun]]], path: str | Path, title: str, *,
                  dpi: int = 80, reuse: dict | None = None) -> Path:
    """The responses of several cases side by side (the paper's Fig. 8 / Fig. 10 grid)."""
    n = len(panels)
    layout = _overview_layout(n)
    ncols = layout[3]
    fig, axes = _canvas(reuse, *layout)
    spans = [(runs[0].t[0], runs[0].t[-1]) for _, runs in panels]
    for k, (ax, (case, runs)) in enumerate(zip(axes.flat, panels)):
        t = runs[0].t
        _line(ax, t, runs[0].r * 1e3, "k--", lw=1.0, label="reference")
        for i, run in enumerate(runs):
            _line(ax, t, run.y * 1e3, color=_COLORS[i % len(_COLORS)], lw=1.0, label=run.label.upper())
        _title(ax, case.panel)
        # the panel below shows the same time span: it labels the time axis for both
        labelled = k + ncols >= n or spans[k + ncols] != spans[k]
        ax.tick_params(axis="x", labelbottom=labelled)
        if labelled:
            ax.set_xlabel("time [s]", fontsize=8)
        ax.set_ylabel("position [mm]", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes.flat[0].legend(loc="best", fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10, y=0.995)
    path = Path(path)
    fig.savefig(path, dpi=dpi, pil_kwargs=_PNG)
    return path


def draw_sweep(points: Sequence[tuple[str, float, float]], path, *, reuse: dict | None = None) -> None:
    """Overshoot vs surface damping, one line per family; ``points`` = (family, zeta, overshoot %).

    The surface-damping sweep of ``ehservo.study.ablation`` (:func:`~ehservo.study.ablation.sweep_points`).
    Here, not there, so that a figure worker imports no simulation to draw it (the ablation
    module's imports were most of its time); without ``pyplot`` and with fixed margins, like
    the case figures.
    ``reuse`` is the worker task protocol's and not used.
    """
    fig = _figure(figsize=(6.0, 3.6), dpi=100)
    ax = fig.subplots()
    fig.subplots_adjust(left=0.11, right=0.98, top=0.96, bottom=0.14)
    for family in dict.fromkeys(p[0] for p in points):
        xs = [p[1] for p in points if p[0] == family and p[2] is not None]
        ys = [p[2] for p in points if p[0] == family and p[2] is not None]
        ax.plot(xs, ys, marker="o", lw=1.2, label=family)
    ax.axhline(40.0, color="k", ls="--", lw=0.8, label="paper, Fig. 8(b): 40 %")
    ax.set_xlabel("damping zeta of the sliding surface")
    ax.set_ylabel("overshoot (%)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path)


def plot_case(case: Case, runs: Sequence[RunRecord], path: str | Path, *, dpi: int = 90) -> Path:
    """The paper's layout for one case (:func:`draw_case` of :func:`case_figure`)."""
    return draw_case(*case_figure(case, runs), path, dpi=dpi)


def plot_overview(cases: Sequence[Case], study: Study, path: str | Path, title: str, *, dpi: int = 80) -> Path:
    """The responses of several cases side by side (:func:`draw_overview` of :func:`overview_figure`)."""
    return draw_overview(overview_figure(cases, study), path, title, dpi=dpi)


def warm_up(reuse: dict | None = None) -> None:
    """Load matplotlib and its fonts (a worker process does it before its first figure).

    With ``reuse`` (see :func:`_canvas`), also make the canvases of the usual
    layouts there: a case figure of two compared controllers (three rows) and
    the packaged study's overviews (8 and 6 cases). Making a canvas is about a
    third of a figure's time; a worker does it while it waits for its first
    task. Other layouts are made on first use.
    """
    fig = _figure(figsize=(1, 1))
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="a")
    ax.set_title("a", fontsize=9)
    ax.legend(fontsize=8)
    fig.canvas.draw()  # the first draw loads the font files
    if reuse is not None:
        for layout in (_case_layout(3), _overview_layout(8), _overview_layout(6)):
            _canvas(reuse, *layout)
