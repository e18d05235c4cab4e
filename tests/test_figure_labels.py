"""Figures a reader can read (issue 24 item 9): metric axes with words and units, no offset
tick labels, the internal-signal panels with a unit and not flattened by a spike."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

from ehservo.analysis.vocabulary import METRICS  # noqa: E402
from ehservo.robust.report import metric_label, plot_influence, plot_metrics  # noqa: E402
from ehservo.study.figures import internal_limits  # noqa: E402


@pytest.mark.parametrize("key", ["iae", "max_abs_error_m", "overshoot_pct", "settling_time_s"])
def test_metric_label_is_the_reports_vocabulary(key):
    label, scale = metric_label(key)
    assert label == METRICS[key].label and scale == METRICS[key].scale
    assert "_" not in label and "(" in label


def test_metric_label_of_an_unlisted_key_reads_its_suffix():
    assert metric_label("final_error_m") == ("final error (mm)", 1e3)
    assert metric_label("lag_s") == ("lag (s)", 1.0)
    assert metric_label("score") == ("score", 1.0)


def _fake_study(n=60):
    gen = np.random.default_rng(3)
    cols = {"iae": 0.02 + 1e-7 * gen.random(n), "max_abs_error_m": 1e-3 + 1e-9 * gen.random(n),
            "failed": np.zeros(n, bool)}
    factor = SimpleNamespace(to_dict=lambda: {"unit": "kg"})
    spec = SimpleNamespace(controller=SimpleNamespace(name="smc"), plant=SimpleNamespace(name="bench"), samples=n,
                           space=SimpleNamespace(names=("mt",), factors=(factor,)))
    return SimpleNamespace(columns=cols, spec=spec, n_failed=0,
                           design=SimpleNamespace(values=(25 + gen.random(n))[:, None]))


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plot functions save, drawn (offset texts are computed at draw time)."""
    figures = []

    def keep(self, *args, **kwargs):
        self.canvas.draw()
        figures.append(self)

    monkeypatch.setattr(Figure, "savefig", keep)
    return figures


def test_metrics_figure_titles_units_and_plain_ticks(tmp_path, drawn):
    plot_metrics(_fake_study(), tmp_path / "m.png", ["iae", "max_abs_error_m"])
    (fig,) = drawn
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == ["IAE (mm s)", "Max |error| (mm)"]
    for ax in fig.axes:
        assert ax.xaxis.get_offset_text().get_text() == "", ax.get_title()
        assert ax.yaxis.get_offset_text().get_text() == ""
    # the values are shown in the display unit: IAE 0.02 m s -> about 20 mm s
    hist = fig.axes[0]
    assert 19.9 < hist.get_xlim()[0] < 20.0001 < hist.get_xlim()[1] < 20.1


def test_influence_figure_labels_its_metric_with_unit(tmp_path, drawn):
    plot_influence(_fake_study(), tmp_path / "i.png", "mt", "iae")
    (fig,) = drawn
    ax = fig.axes[0]
    assert ax.get_ylabel() == "IAE (mm s)" and ax.get_xlabel() == "mt [kg]"
    assert ax.get_title() == "most influential parameter on IAE (mm s)"
    assert ax.yaxis.get_offset_text().get_text() == ""


def test_internal_panel_limits_clip_a_spike_and_keep_a_plain_signal():
    t = np.linspace(0, 1, 2001)
    s = np.sin(2 * np.pi * 5 * t)
    assert internal_limits(s) is None  # nothing to clip
    s[1000] = 4e5  # the sliding variable's spike at the step
    lo, hi = internal_limits(s)
    assert -1.3 < lo < -0.9 and 0.9 < hi < 1.3


def test_case_figure_puts_each_internal_signal_of_every_controller_in_one_panel(tmp_path, drawn):
    """Four controllers (two of the SMC family, two DSVSCs): one ``s`` panel and one ``p`` panel,
    each controller in the colour it has in the control panel, the range from all its lines."""
    from ehservo.study.figures import FigureCase, FigureRun, draw_case

    t = np.linspace(0.0, 1.0, 1001)
    r = np.where(t >= 0.1, 0.02, 0.0)
    wave = np.sin(2 * np.pi * 7 * t)
    s_small, s_wide = wave.copy(), 5.0 * wave
    s_small[100] = 4e5  # a spike at the step: clipped, from the union of both lines
    p_a, p_b = -np.clip(t - 0.1, 0, None), -0.2 * np.clip(t - 0.1, 0, None)
    internal = {"smc": ("s", s_small), "dsvsc": ("p", p_a), "smc_paper": ("s", s_wide), "dsvsc_paper": ("p", p_b)}
    runs = [FigureRun(label, False, t, r, r * (1 - 0.01 * k), r * 0.01 * k, wave * (k + 1), 0.02, internal[label])
            for k, label in enumerate(internal)]
    case = FigureCase("c", "step", "a step", "c", {"at": 0.1, "initial": 0.0, "final_value": 0.02})
    draw_case(case, runs, tmp_path / "c.png")
    (fig,) = drawn
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(fig.axes) == 6 and len(shown) == 6  # 3 rows: responses, error/control, s/p
    by_title = {ax.get_title(): ax for ax in shown}
    s_ax = by_title["s (SMC, SMC_PAPER), spikes clipped"]
    p_ax = by_title["p (DSVSC, DSVSC_PAPER)"]
    control = by_title["control signal"]
    colours = {line.get_label(): line.get_color() for line in control.lines}
    assert [line.get_color() for line in s_ax.lines] == [colours["SMC"], colours["SMC_PAPER"]]
    assert [line.get_color() for line in p_ax.lines] == [colours["DSVSC"], colours["DSVSC_PAPER"]]
    lo, hi = s_ax.get_ylim()
    assert -6.0 < lo < -4.9 and 4.9 < hi < 6.0  # the wide line shows whole, the spike is clipped
    assert p_ax.get_ylim()[0] < -0.89  # the deeper p sets the range (autoscaled, no clipping)


def test_surface_sweep_figure_draws_each_family_and_the_papers_overshoot(tmp_path, drawn):
    from ehservo.study.figures import draw_sweep

    points = [("paper-fit", 0.1, 60.0), ("paper-fit", 0.5, 20.0), ("tuned", 0.1, 5.0), ("tuned", 0.5, None),
              ("tuned", 0.9, 0.0)]
    draw_sweep(points, tmp_path / "s.png")
    (fig,) = drawn
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.lines}
    assert list(lines) == ["paper-fit", "tuned", "paper, Fig. 8(b): 40 %"]
    assert list(lines["tuned"].get_xdata()) == [0.1, 0.9]  # an undefined overshoot is left out
    assert list(lines["paper-fit"].get_ydata()) == [60.0, 20.0]
    assert list(lines["paper, Fig. 8(b): 40 %"].get_ydata()) == [40.0, 40.0]
    assert ax.get_xlabel() == "damping zeta of the sliding surface" and ax.get_ylabel() == "overshoot (%)"


def test_surface_sweep_figure_needs_no_pyplot_and_no_simulation(tmp_path):
    """A figure worker draws it from the pickled task (the function by its module and name):
    importing pyplot or the simulation (the ablation module's) there cost more than the figure."""
    import pickle
    import subprocess
    import sys

    from ehservo.study import output

    # the function the report submits (ehservo.study.output), pickled as its task is
    task = pickle.dumps((output.draw_sweep, ([("a", 0.1, 5.0), ("a", 0.5, 1.0)], str(tmp_path / "s.png"))))
    code = ("import pickle, sys; fn, args = pickle.loads(sys.stdin.buffer.read()); fn(*args); "
            "print(sorted(m for m in ('matplotlib.pyplot', 'numba', 'scipy', 'ehservo.study.ablation') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], input=task, capture_output=True, check=True)
    assert out.stdout.decode().strip() == "[]"
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
