"""The interactive figures' builders (ehservo.core.interactive) and the robustness page's replay files.

The browser checks (the pages render offline, hovers, screenshots) are in
tests/test_interactive_browser.py; these check the figures' data against independent
computations and the page's structure.
"""

from __future__ import annotations

import json
import re
import shlex

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ehservo.core.interactive import (Channel, Line, Panel, envelope, figure_html, fit_figure, histogram_figure,
                                      page, scatter_figure, timeseries_figure)
from ehservo.robust import interactive as robust_html


# --------------------------------------------------------------------------- envelope
@settings(max_examples=60, deadline=None)
@given(y=arrays(np.float64, st.integers(1, 400), elements=st.floats(-1e6, 1e6)), buckets=st.integers(1, 60))
def test_envelope_keeps_each_buckets_extremes_at_their_times(y, buckets):
    t = np.arange(y.size) * 1e-3
    tt, yy = envelope(t, y, buckets)
    if y.size <= 2 * buckets:
        assert tt is t and yy is y
        return
    k = y.size // buckets
    expected_t, expected_y = [], []
    for b in range(buckets):  # one bucket at a time, by hand
        seg = list(range(b * k, (b + 1) * k))
        lo = min(seg, key=lambda i: (y[i], i))
        hi = max(seg, key=lambda i: (y[i], -i))
        for i in sorted((lo, hi)):
            expected_t.append(t[i])
            expected_y.append(y[i])
    expected_t += list(t[buckets * k:])
    expected_y += list(y[buckets * k:])
    assert tt.tolist() == expected_t and yy.tolist() == expected_y
    assert yy.max() == y.max() and yy.min() == y.min()
    assert np.all(np.diff(tt) >= 0)


def test_envelope_refuses_no_bucket():
    with pytest.raises(ValueError, match="buckets: must be >= 1"):
        envelope(np.arange(3.0), np.arange(3.0), 0)


# --------------------------------------------------------------------------- figures
def _trace_y(trace) -> np.ndarray:
    return np.asarray(trace.y, dtype=float)


def test_timeseries_figure_scales_labels_and_shares_time():
    t = np.linspace(0.0, 1.0, 101)
    y1, y2, u = 0.01 * t, 0.02 * t ** 2, np.sin(t)
    fig = timeseries_figure("case", t, [Panel("position", "mm", [Line("ref", y1, dash="dash"), Line("smc", y2)],
                                              scale=1e3),
                                        Panel("command u", "V", [Line("smc", u)])])
    assert [tr.name for tr in fig.data] == ["ref", "smc", "smc"]
    # float32 on the page: 7 significant digits
    np.testing.assert_allclose(_trace_y(fig.data[0]), [v * 1000.0 for v in y1.tolist()], rtol=1e-7, atol=1e-30)
    np.testing.assert_allclose(_trace_y(fig.data[2]), u, rtol=1e-7)
    assert np.asarray(fig.data[2].x).dtype == np.float32
    assert "mm" in fig.data[1].hovertemplate and fig.data[2].hovertemplate.endswith(" V<extra></extra>")
    assert [tr.showlegend for tr in fig.data] == [True, True, False]  # one legend entry per name
    assert fig.data[1].line.color == fig.data[2].line.color
    assert fig.layout.yaxis.title.text == "position [mm]" and fig.layout.yaxis2.title.text == "command u [V]"
    assert fig.layout.xaxis.matches == "x2" or fig.layout.xaxis2.matches == "x"  # one zoom for every panel
    with pytest.raises(ValueError, match="panels: needs at least one panel"):
        timeseries_figure("x", t, [])


def test_fit_figure_residual_is_measured_minus_simulated():
    t = np.linspace(0.0, 2.0, 201)
    meas, sim = 0.01 * np.sin(3 * t), 0.0098 * np.sin(3 * t + 0.01)
    p_meas, p_sim = 3e6 + 1e5 * np.cos(t), 3.02e6 + 1e5 * np.cos(t)
    fig = fit_figure("fit", t, [Channel("y", "mm", 1e3, meas, sim, 97.5), Channel("P1", "MPa", 1e-6, p_meas, p_sim)])
    names = [tr.name for tr in fig.data]
    assert names == ["measured", "simulated", "residual"] * 2
    residual_mm = [(m - s) * 1e3 for m, s in zip(meas.tolist(), sim.tolist())]  # element by element
    np.testing.assert_allclose(_trace_y(fig.data[2]), residual_mm, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(_trace_y(fig.data[5]), (p_meas - p_sim) / 1e6, rtol=1e-6)
    assert all(" mm<extra>" in tr.hovertemplate for tr in fig.data[:3])
    assert all(" MPa<extra>" in tr.hovertemplate for tr in fig.data[3:])
    assert fig.layout.annotations[0].text == "y: fit 97.5 %"


def test_scatter_figure_marks_failures_and_checks_lengths():
    x, y = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, np.nan, 2.0, 1.0])
    failed = np.array([False, True, False, False])
    fig = scatter_figure("s", x, y, x_title="mt [kg]", y_title="IAE", hover=["a", "b", "c", "d"],
                         custom=["ca", "cb", "cc", "cd"], failed=failed)
    ok, bad = fig.data
    assert list(ok.x) == [1.0, 3.0, 4.0] and list(ok.text) == ["a", "c", "d"] and list(ok.customdata) == ["ca", "cc",
                                                                                                        "cd"]
    assert list(bad.x) == [2.0] and list(bad.y) == [2.0] and list(bad.text) == ["b"]  # at the top of the others
    with pytest.raises(ValueError, match="one length"):
        scatter_figure("s", x, y, x_title="", y_title="", hover=["a"])


def test_histogram_figure_drops_non_finite_values():
    fig = histogram_figure("m", [("IAE (mm s)", "mm s", np.array([1.0, np.nan, 2.0, np.inf, 3.0]))])
    assert list(fig.data[0].x) == [1.0, 2.0, 3.0] and "mm s" in fig.data[0].hovertemplate
    with pytest.raises(ValueError, match="columns"):
        histogram_figure("m", [])


def test_page_holds_plotly_js_once_and_figures_without_it():
    from plotly.offline import get_plotlyjs

    t = np.linspace(0, 1, 11)
    frags = [figure_html(timeseries_figure("a", t, [Panel("y", "mm", [Line("y", t)])]), f"f{i}") for i in range(2)]
    js = get_plotlyjs()
    assert all(js[:2000] not in f and len(f) < 20_000 for f in frags)  # a fragment: the figure only
    text = page("t", frags)
    assert text.count(js) == 1 and text.index(js) < text.index('id="f0"')
    assert not re.search(r"<(script|link)\b[^>]*\b(src|href)=", text)  # nothing loaded from elsewhere
    assert "mathjax" not in text.split(js)[1].lower()
    assert '"displaylogo": false' in frags[0]


# --------------------------------------------------------------------------- robustness page
def test_shown_samples_replay_command_and_hover():
    assert robust_html.shown_samples(3000, [2999, 5], limit=4).tolist() == [0, 1, 2, 3, 5, 2999]
    assert robust_html.shown_samples(3, [], limit=10).tolist() == [0, 1, 2]
    with pytest.raises(ValueError, match="limit: must be >= 1"):
        robust_html.shown_samples(3, [], limit=0)
    cmd = robust_html.replay_command("my study/S", 7)
    assert shlex.split(cmd) == ["ehservo", "simulate", "--config", "my study/S/replay/sample-7.json"]
    text = robust_html.sample_hover(7, {"mt": 31.25, "Bp": 1234.5}, "iae", 2.5e-4, cmd)
    assert text.split("<br>") == ["sample 7: iae = 0.25 mm s", "mt = 31.25 kg", "Bp = 1234.5 N s/m",
                                  "ehservo simulate --config &#x27;my study/S/replay/sample-7.json&#x27;"]
    failed = robust_html.sample_hover(2, {"mt": 1.0}, "iae", float("nan"), "c", reason="non-finite <state>")
    assert failed.startswith("sample 2: failed: non-finite &lt;state&gt;<br>")


def _study(samples: int):
    from ehservo.control import PID
    from ehservo.model.linear import Linear3Plant
    from ehservo.model.parameters import SystemParameters
    from ehservo.robust.design import sample_design
    from ehservo.robust.study import StudyResult, StudySpec, make_jobs, run_chunk
    from ehservo.robust.uncertainty import parse_vary
    from ehservo.sim.signals import Step

    spec = StudySpec(plant=Linear3Plant(), controller=PID(kp=4.0), reference=Step(0.01, at=0.05),
                     space=parse_vary("mt=20..60kg", SystemParameters()), samples=samples, duration=0.3,
                     chunk_size=samples)
    design = sample_design(spec.space, samples, seed=spec.seed)
    res = run_chunk(make_jobs(spec, design)[0])
    cols = {"sample": np.arange(samples), "noise_seed": design.noise_seeds, "mt": design.values[:, 0],
            "failed": res.failed, "reason": np.array(res.reason, dtype=str), "fail_time_s": res.fail_time,
            **res.metrics}
    return StudyResult(spec=spec, design=design, columns=cols, metric_names=tuple(res.metrics), wall_time=1.0)


def test_every_shown_sample_has_a_replay_that_reproduces_it(tmp_path, monkeypatch):
    from ehservo.robust.report import write_study
    from ehservo.sim.config import read_run_json

    result = _study(12)
    monkeypatch.setattr(robust_html, "MAX_SHOWN", 4)
    summary = write_study(result, tmp_path / "S", rank_metric="iae", worst=2)
    worst = [c["sample"] for c in summary["worst_cases"]]
    files = sorted((tmp_path / "S" / "replay").iterdir(), key=lambda p: int(p.stem.split("-")[1]))
    assert [int(p.stem.split("-")[1]) for p in files] == sorted({0, 1, 2, 3, *worst})
    assert "report.html" in summary["files"] and "replay/" in summary["files"]
    iae = result.columns["iae"]
    for p in files[::2] + [tmp_path / "S" / "replay" / f"sample-{worst[0]}.json"]:
        i = int(p.stem.split("-")[1])
        assert read_run_json(p).run().metrics()["iae"] == iae[i]
    # the worst case's replay file is the worst/ folder's run.json
    assert (json.loads((tmp_path / "S" / summary["worst_cases"][0]["run_json"]).read_text())
            == json.loads((tmp_path / "S" / "replay" / f"sample-{worst[0]}.json").read_text()))
    html = (tmp_path / "S" / "report.html").read_text()
    assert html.count('class="plotly-graph-div"') == 2
    assert f"ehservo simulate --config {(tmp_path / 'S').as_posix()}/replay/sample-{worst[0]}.json" in html


@pytest.mark.parametrize("rows", [1, 2, 4])
def test_timeseries_figure_is_plotlys_own_subplots_figure(rows):
    """The figure built from dicts (validated once) is the one plotly's make_subplots,
    add_trace and update_* build, property for property (plotly's JSON, key order aside)."""
    import json

    import plotly.graph_objects as go
    import plotly.io as pio
    from plotly.subplots import make_subplots

    from ehservo.core.interactive import envelope

    gen = np.random.default_rng(rows)
    t = np.linspace(0.0, 2.0, 4001)
    panels = [Panel(f"panel {k}", "mm" if k % 2 else "V",
                    [Line(name, gen.standard_normal(t.size), dash="dash" if name == "ref" else "solid")
                     for name in (("ref", "smc") if k % 2 else ("smc", "dsvsc"))], scale=1e3 if k % 2 else 1.0)
              for k in range(rows)]
    ours = timeseries_figure("case", t, panels, buckets=300)
    ref = make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    palette = {}
    for row, p in enumerate(panels, start=1):
        for line in p.lines:
            first = line.name not in palette
            palette.setdefault(line.name, ours.data[len(ref.data)].line.color)
            x, y = envelope(t, line.y * p.scale, 300)
            ref.add_trace(go.Scatter(x=x.astype(np.float32), y=y.astype(np.float32), name=line.name, mode="lines",
                                     legendgroup=line.name, showlegend=first,
                                     line={"color": palette[line.name], "width": 1.2, "dash": line.dash},
                                     hovertemplate="t = %{x:.6~g} s<br>%{fullData.name}: %{y:.5~g} " + p.unit
                                     + "<extra></extra>"), row=row, col=1)
        ref.update_yaxes(title_text=f"{p.quantity} [{p.unit}]", row=row, col=1)
    ref.update_xaxes(title_text="t [s]", row=rows, col=1)
    ref.update_layout(title="case", height=90 + 230 * rows, hovermode="closest",
                      margin={"l": 70, "r": 20, "t": 50, "b": 40}, template="plotly_white")
    assert json.loads(pio.to_json(ours)) == json.loads(pio.to_json(ref))
    assert len({tr.line.color for tr in ours.data}) == len(palette)  # one colour per name


def test_a_figures_data_goes_to_another_process_and_comes_back_the_same_page(tmp_path):
    """``timeseries_spec`` holds no plotly object (it pickles, as a report worker's task does), and
    the fragment ``write_fragment`` writes from it is ``figure_html`` of ``timeseries_figure``; the
    Document embeds that file's text where it was named, read when the page is rendered."""
    import pickle

    from ehservo.core.interactive import spec_figure, timeseries_spec
    from ehservo.study.document import Document
    from ehservo.study.interactive import write_fragment

    t = np.linspace(0.0, 1.0, 3001)
    panels = [Panel("position", "mm", [Line("ref", np.sin(t), dash="dash"), Line("smc", np.cos(t))], scale=1e3),
              Panel("command u", "V", [Line("smc", t ** 2)])]
    spec = timeseries_spec("case", t, panels)
    blob = pickle.dumps(spec)
    assert b"plotly" not in blob
    moved = pickle.loads(blob)
    assert spec_figure(moved).to_plotly_json() == timeseries_figure("case", t, panels).to_plotly_json()
    doc = Document(tmp_path)
    path = tmp_path / "frag.html"
    doc.interactive(2, "Interactive", "i", [("a <b>", path)])
    write_fragment("x", moved, path)
    expected = figure_html(timeseries_figure("case", t, panels), "case-x")
    assert path.read_text(encoding="utf-8") == expected
    assert f"<figure>{expected}<figcaption>a &lt;b&gt;</figcaption></figure>" in doc.render_html("t")
