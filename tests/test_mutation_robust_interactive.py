"""robust/interactive.py pinned (issue 25): the samples shown, the replay names and command, the
hover texts by hand, the scatter's points, menu and failures, the histograms' display values, the
worst-case table and the page's parts (``page`` and ``figure_html`` caught: no plotly.js written)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ehservo.control import PID
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.robust import interactive as ri
from ehservo.robust.design import Design
from ehservo.robust.study import StudyResult, StudySpec
from ehservo.robust.uncertainty import UncertaintySpace, parse_vary
from ehservo.sim.signals import Step

P0 = SystemParameters()


def _result(n=5, space=None, failed=None, iae=None):
    space = space if space is not None else parse_vary("mt=15..60kg,beta_e=±40%", P0)
    spec = StudySpec(plant=Linear3Plant(), controller=PID(kp=2.0), reference=Step(0.01), space=space, samples=n,
                     chunk_size=n)
    values = np.column_stack([20.0 + np.arange(n), 6e8 + 1e7 * np.arange(n)])[:, :space.dim]
    design = Design(space=space, unit=np.zeros_like(values), values=values, noise_seeds=np.arange(n),
                    method="sobol", seed=1)
    failed = np.zeros(n, bool) if failed is None else np.asarray(failed)
    iae = np.arange(1.0, n + 1) * 1e-4 if iae is None else iae
    reason = np.array(["non-finite state at t = 0.1 s" if f else "" for f in failed], dtype=str)
    cols = {"sample": np.arange(n), "failed": failed, "reason": reason, "iae": iae, "clamp_fraction": iae * 0 + 0.5}
    return StudyResult(spec=spec, design=design, columns=cols, metric_names=("iae", "clamp_fraction"), wall_time=1.0)


def test_shown_samples_edges():
    assert ri.MAX_SHOWN == 1000
    assert ri.shown_samples(1500, [1499]).tolist() == [*range(1000), 1499]
    assert ri.shown_samples(4, [], limit=1).tolist() == [0]
    assert ri.shown_samples(4, [2, 2], limit=4).dtype.kind == "i"
    with pytest.raises(ValueError) as exc:
        ri.shown_samples(4, [], limit=0)
    assert str(exc.value) == "limit: must be >= 1 (got 0)"
    assert ri.shown_samples(0, [], limit=3).tolist() == []


def test_replay_names_and_metric_display():
    assert ri.replay_file(12) == "replay/sample-12.json"
    assert ri.replay_command("out", 3) == "ehservo simulate --config out/replay/sample-3.json"
    assert ri.metric_display("iae") == ("IAE (mm s)", "mm s", 1e3)
    assert ri.metric_display("clamp_fraction") == ("clamp fraction", "", 1.0)


def test_hover_without_unit_and_with_an_unknown_parameter():
    text = ri.sample_hover(4, {"kv": 0.125, "beta_e": 7e8}, "clamp_fraction", 0.25, "cmd <x>")
    assert text.split("<br>") == ["sample 4: clamp_fraction = 0.25", "kv = 0.125", "beta_e = 7e+08 Pa",
                                  "cmd &lt;x&gt;"]
    assert ri._param_text("mt", 1234567.0) == "mt = 1.23457e+06 kg"


def test_the_scatter_points_menu_and_failures():
    res = _result(5, failed=[False, True, False, False, True])
    shown = np.array([0, 1, 3, 4])
    fig = ri._scatter(res, "iae", ["beta_e", "mt"], shown, "S")
    ok, bad = fig.data
    np.testing.assert_allclose(ok.x, res.design.values[[0, 3], 1])  # the first parameter of the order
    np.testing.assert_allclose(ok.y, [0.1, 0.4])  # mm s
    np.testing.assert_allclose(bad.x, res.design.values[[1, 4], 1])
    assert list(ok.customdata) == ["ehservo simulate --config S/replay/sample-0.json",
                                   "ehservo simulate --config S/replay/sample-3.json"]
    assert ok.text[1].split("<br>") == ["sample 3: iae = 0.4 mm s", "mt = 23 kg", "beta_e = 6.3e+08 Pa",
                                        "ehservo simulate --config S/replay/sample-3.json"]
    assert bad.text[0].startswith("sample 1: failed: non-finite state at t = 0.1 s<br>")
    lay = fig.layout
    assert lay.xaxis.title.text == "beta_e [Pa]" and lay.yaxis.title.text == "IAE (mm s)"
    assert lay.title.text == "IAE (mm s) of each sample (hover: its parameters and replay command; click: copy it)"
    (menu,) = lay.updatemenus
    assert (menu.x, menu.xanchor, menu.y, menu.yanchor, menu.showactive) == (1.0, "right", 1.12, "top", True)
    assert [b.label for b in menu.buttons] == ["beta_e", "mt"]
    mt = menu.buttons[1]
    assert mt.method == "update" and mt.args[1] == {"xaxis.title.text": "mt [kg]"}
    np.testing.assert_allclose(mt.args[0]["x"][0], res.design.values[[0, 3], 0])
    np.testing.assert_allclose(mt.args[0]["x"][1], res.design.values[[1, 4], 0])


def test_a_scatter_without_failures_has_one_x_per_button_and_one_parameter_no_menu():
    res = _result(3)
    fig = ri._scatter(res, "iae", ["mt", "beta_e"], np.arange(3), "S")
    assert len(fig.data) == 1 and [len(b.args[0]["x"]) for b in fig.layout.updatemenus[0].buttons] == [1, 1]
    one = _result(3, space=parse_vary("mt=15..60kg", P0))
    fig = ri._scatter(one, "iae", ["mt"], np.arange(3), "S")
    assert fig.layout.updatemenus == () and fig.layout.xaxis.title.text == "mt [kg]"
    fmu = _result(2, space=UncertaintySpace((parse_vary("mt=15..60kg", P0).factors[0].__class__(
        "kv", "fmu", "uniform", 1.0, 2.0, unit=""),)))
    assert ri._scatter(fmu, "iae", ["kv"], np.arange(2), "S").layout.xaxis.title.text == "kv"


def test_histograms_of_the_successful_samples_in_display_units():
    res = _result(4, failed=[False, True, False, False])
    fig = ri._histograms(res, ["iae", "clamp_fraction"])
    assert fig.layout.title.text == "Key metrics over the 3 successful samples"
    np.testing.assert_allclose(fig.data[0].x, [0.1, 0.3, 0.4])
    np.testing.assert_allclose(fig.data[1].x, [0.5, 0.5, 0.5])
    assert [a.text for a in fig.layout.annotations] == ["IAE (mm s)", "clamp fraction"]


def test_the_worst_case_table():
    summary = {"rank_metric": "iae", "worst_cases": [{"sample": 4, "iae": 2.5e-4}, {"sample": 1, "iae": 1e-4}]}
    assert ri._worst_table(summary, "my S") == (
        "<table><thead><tr><th>sample</th><th>IAE (mm s)</th><th>replay</th></tr></thead><tbody>"
        "<tr><td>4</td><td>0.25</td><td style=\"text-align:left\"><code>ehservo simulate --config "
        "&#x27;my S/replay/sample-4.json&#x27;</code></td></tr>"
        "<tr><td>1</td><td>0.1</td><td style=\"text-align:left\"><code>ehservo simulate --config "
        "&#x27;my S/replay/sample-1.json&#x27;</code></td></tr></tbody></table>")


@pytest.fixture
def caught(monkeypatch):
    got = {"figs": [], "pages": []}

    def figure_html(fig, div_id, *, post_script=None):
        got["figs"].append((div_id, fig, post_script))
        return f"<fig {div_id}>"

    monkeypatch.setattr(ri, "figure_html", figure_html)
    monkeypatch.setattr(ri, "page", lambda title, body: got["pages"].append((title, body)) or "PAGE")
    return got


def test_the_page_its_replays_and_its_parts(tmp_path, caught):
    res = _result(6, failed=[False, False, True, False, False, False])
    summary = {"rank_metric": "iae", "worst_cases": [{"sample": 5, "iae": 6e-4}], "command": "ehservo <x>"}
    configs = []

    def config(result, i):
        configs.append(i)
        return {"sample": i}

    files = ri.write_interactive(res, summary, tmp_path, "out dir", names=["iae"], influential="beta_e",
                                 config=config, limit=2)
    assert files == ["report.html", "replay/"] and configs == [0, 1, 5]
    assert sorted(p.name for p in (tmp_path / "replay").iterdir()) == ["sample-0.json", "sample-1.json",
                                                                      "sample-5.json"]
    assert (tmp_path / "replay" / "sample-5.json").read_text(encoding="utf-8") == json.dumps(
        {"sample": 5}, indent=1) + "\n"
    assert (tmp_path / "report.html").read_text(encoding="utf-8") == "PAGE"
    ((title, body),) = caught["pages"]
    assert title == "robustness: pid on linear3"
    assert body[0] == "<h1>pid on linear3: robustness</h1>"
    assert body[1] == ("<p>6 samples, 1 failed; 3 shown, each replayed by <code>ehservo simulate --config "
                       "out dir/replay/sample-I.json</code> (from the folder the study was run in).</p>")
    assert body[2] == "<pre>ehservo &lt;x&gt;</pre>"
    assert body[3:5] == ["<h2>Samples</h2>", "<fig samples>"]
    assert body[5] == '<p class="note">clicked sample\'s replay command:</p><pre id="replay">(click a point)</pre>'
    assert body[6:8] == ["<h2>Key metrics</h2>", "<fig metrics>"]
    assert body[8] == "<h2>Worst cases by iae</h2>" and body[9] == ri._worst_table(summary, "out dir")
    assert body[10].startswith('<p class="note">The static figures metrics.png and influence.png')
    assert len(body) == 11
    (sid, scatter, post), (mid, hist, mpost) = caught["figs"]
    assert post == ri.click_to_show("replay") and mpost is None
    assert [b.label for b in scatter.layout.updatemenus[0].buttons] == ["beta_e", "mt"]
    assert scatter.layout.xaxis.title.text == "beta_e [Pa]"
    np.testing.assert_allclose(scatter.data[0].x, res.design.values[[0, 1, 5], 1])


def test_a_page_without_command_influential_names_or_rank_metric(tmp_path, caught):
    res = _result(3)
    summary = {"rank_metric": "iae", "worst_cases": [], "command": ""}
    ri.write_interactive(res, summary, tmp_path, "o", names=[], influential=None, config=lambda r, i: {})
    ((_, body),) = caught["pages"]
    assert [b for b in body if b.startswith("<pre>")] == [] and "<h2>Key metrics</h2>" not in body
    (fig,) = [f for d, f, _ in caught["figs"] if d == "samples"]
    assert [b.label for b in fig.layout.updatemenus[0].buttons] == ["mt", "beta_e"]
    caught["pages"].clear()
    caught["figs"].clear()
    other = tmp_path / "b"
    other.mkdir()
    ri.write_interactive(res, {**summary, "rank_metric": "ise"}, other, "o", names=["iae"], influential=None,
                         config=lambda r, i: {})
    ((_, body),) = caught["pages"]
    assert "<h2>Samples</h2>" not in body and "<h2>Key metrics</h2>" in body
    assert sorted(p.name for p in (other / "replay").iterdir()) == ["sample-0.json", "sample-1.json",
                                                                   "sample-2.json"]
