"""The outputs of ``ehservo identify``, pinned (issue 25, mutation testing).

``identify/report.py`` on a hand-built fit result (a duck-typed ``FitResult`` of two free
parameters, a short record with a pressure, a duck-typed adequacy verdict): the
validation's channels and MATLAB ``compare`` fits by hand, ``identified.toml`` read
back with ``tomllib`` line by line, ``fit.json`` read back with ``json`` (non-finite
numbers as null), the figure's every line, label, title and size read from the
matplotlib objects, the HTML page's table and channels, the summary's lines and
warnings. No fit, no simulation: a few ms (the PNG is 1210 x 572 pixels).
"""

from __future__ import annotations

import json
import math
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

import ehservo.core.interactive as interactive
import ehservo.core.plot as core_plot
import ehservo.identify.report as rp
from ehservo.identify.data import dataset_from_arrays
from ehservo.identify.parameters import FreeParameter
from ehservo.model.bench import BenchPlant
from ehservo.model.linear import Linear3Plant
from ehservo.sim.daq import Daq

T = np.arange(40) * 0.01
Y = 0.01 * np.sin(3.0 * T)
P1 = 2e6 + 1e5 * np.cos(2.0 * T)
FREE = [FreeParameter("Ksv", "plant", 0.004, 0.001, 0.01, "m^3/s/V"),
        FreeParameter("mt", "plant", 25.0, 10.0, 40.0, "kg")]


def _data(source="est.csv", pressure=True):
    cols = {"t": T, "u": np.sin(T), "y": Y, **({"P1": P1} if pressure else {})}
    return dataset_from_arrays(cols, source=source)


def _result(plant=None, **kw):
    sim = {"y": Y + 1e-3 * np.cos(9.0 * T), "P1": P1 + 2e4 * np.sin(5.0 * T)}
    base = dict(plant=plant or Linear3Plant(), free=FREE, estimate={"Ksv": 0.005, "mt": 40.0},
                std_error={"Ksv": 0.0001, "mt": 0.5}, ci_low={"Ksv": 0.0048, "mt": 39.0},
                ci_high={"Ksv": 0.0052, "mt": 41.0}, fit_percent={"y": 91.25, "P1": 78.5}, simulated=sim,
                data=_data(), records=[], experiment="EXP", flagged_pairs=[], unidentifiable=[],
                to_dict=lambda: {"estimate": {"Ksv": 0.005}, "condition": math.inf,
                                 "nested": [math.nan, 1.5, {"x": -math.inf}], "tuple": (1.0, math.nan)})
    base.update(kw)
    return SimpleNamespace(**base)


def _compare(y, yhat):  # MATLAB compare's NRMSE fit, written out
    return 100.0 * (1.0 - math.sqrt(np.sum((y - yhat) ** 2)) / math.sqrt(np.sum((y - y.mean()) ** 2)))


def test_validate_channels_the_record_has_and_a_failed_run(monkeypatch):
    calls = []
    fail = [False]

    def sim(experiment, data, plants, channels):
        calls.append((experiment, data, plants, list(channels)))
        out = {"y": (Y + 2e-3)[None, :], "P1": (P1 * 1.01)[None, :]}
        return {c: out[c] for c in channels}, np.array([fail[0]])

    monkeypatch.setattr(rp, "simulate_experiment", sim)
    res = _result(fit_percent={"P1": 1.0, "y": 2.0, "P2": 3.0})
    data = _data("val.csv")
    got = rp.validate(res, data)
    assert list(got) == ["P1", "y"] and calls[0][3] == ["P1", "y"]
    assert calls[0][0] == "EXP" and calls[0][1] is data and calls[0][2] == [res.plant]
    assert got["y"] == pytest.approx(_compare(Y, Y + 2e-3), rel=1e-12)
    assert got["P1"] == pytest.approx(_compare(P1, P1 * 1.01), rel=1e-12)
    assert rp.validate(res, _data(pressure=False)) == {"y": pytest.approx(_compare(Y, Y + 2e-3))}
    fail[0] = True
    assert rp.validate(res, data) == {"P1": -math.inf, "y": -math.inf}


def test_write_params_tables_and_header(tmp_path):
    res = _result(records=[_data("a.csv"), _data("b.csv")])
    path = rp.write_params(res, tmp_path / "identified.toml", command="ehservo identify --data a.csv",
                           structure="base+friction", adequate=True)
    assert path == tmp_path / "identified.toml"
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert lines[:5] == ["# identified by ehservo from a.csv, b.csv", "# structure base+friction: adequate",
                         "# ehservo identify --data a.csv",
                         "# Ksv = 0.005 m^3/s/V (95 % interval 0.0048 .. 0.0052)",
                         "# mt = 40 kg (95 % interval 39 .. 41)"]
    doc = tomllib.loads(text)
    assert doc == {"plant": Linear3Plant().params.to_dict()}
    assert text.endswith("\n")
    # the bench's table, the DAQ, the sub-steps, the envelope; one record; no structure verdict
    bench = BenchPlant()
    daq = Daq(noise_rms=1e-3, adc_bits=12)
    env = SimpleNamespace(to_dict=lambda: {"y_min": -0.01, "y_max": 0.02})
    res = _result(plant=bench, records=[])
    rp.write_params(res, tmp_path / "b.toml", substeps=7.0, structure="base", adequate=None, daq=daq, envelope=env)
    text = (tmp_path / "b.toml").read_text(encoding="utf-8")
    assert text.splitlines()[:2] == ["# identified by ehservo from est.csv", "# structure base"]
    assert text.splitlines()[2].startswith("# Ksv = ")
    doc = tomllib.loads(text)
    assert doc == {"plant": bench.params.to_dict(), "bench": bench.bench.to_dict(), "daq": daq.to_dict(),
                   "simulation": {"substeps": 7}, "envelope": {"y_min": -0.01, "y_max": 0.02}}
    assert isinstance(doc["simulation"]["substeps"], int)
    rp.write_params(res, tmp_path / "c.toml", structure="base", adequate=False)
    assert (tmp_path / "c.toml").read_text().splitlines()[1] == (
        "# structure base: NOT adequate, intervals conditional on the model")
    rp.write_params(_result(records=[], data=SimpleNamespace()), tmp_path / "d.toml")
    assert (tmp_path / "d.toml").read_text().splitlines()[:2] == ["# identified by ehservo from ?",
                                                                  "# Ksv = 0.005 m^3/s/V (95 % interval "
                                                                  "0.0048 .. 0.0052)"]


def test_clean_turns_non_finite_numbers_into_null():
    assert rp._clean({"a": math.nan, "b": [1.0, math.inf, (2.0, -math.inf)], "c": "x", "d": 3}) == {
        "a": None, "b": [1.0, None, [2.0, None]], "c": "x", "d": 3}
    assert rp._clean(np.float64(1.5)) == 1.5 and rp._clean(math.inf) is None


def test_write_fit_json_every_section(tmp_path):
    adequacy = SimpleNamespace(adequate=True, failures=[], warnings=["w1"],
                               to_dict=lambda: {"records": [{"role": "estimation", "q": math.nan}]})
    env = SimpleNamespace(to_dict=lambda: {"y_max": 0.02})
    path = rp.write_fit_json(_result(), tmp_path / "fit.json", validation={"y": 88.0, "P1": -math.inf},
                             validation_source="val.csv", adequacy=adequacy, structure="base",
                             structures=[{"name": "base", "bic": 1.0}], substeps=4, envelope=env)
    assert path == tmp_path / "fit.json"
    text = path.read_text(encoding="utf-8")
    assert text.endswith("}\n") and text.startswith('{\n  "adequate": true')
    doc = json.loads(text)
    assert doc == {"adequate": True, "failures": [], "warnings": ["w1"],
                   "intervals": "noise and model error (docs/identify.md)", "structure": "base",
                   "structures": [{"name": "base", "bic": 1.0}], "substeps": 4, "envelope": {"y_max": 0.02},
                   "estimate": {"Ksv": 0.005}, "condition": None, "nested": [None, 1.5, {"x": None}],
                   "tuple": [1.0, None], "diagnostics": [{"role": "estimation", "q": None}],
                   "validation": {"data": "val.csv", "fit_percent": {"y": 88.0, "P1": None}}}
    assert list(doc)[:8] == ["adequate", "failures", "warnings", "intervals", "structure", "structures",
                             "substeps", "envelope"] and list(doc)[-2:] == ["diagnostics", "validation"]
    bad = SimpleNamespace(adequate=False, failures=["f"], warnings=[], to_dict=lambda: {"records": []})
    doc = json.loads(rp.write_fit_json(_result(), tmp_path / "b.json", adequacy=bad).read_text())
    assert doc["intervals"] == "conditional on the model: the model is not adequate"
    assert doc["adequate"] is False and doc["failures"] == ["f"] and doc["diagnostics"] == []
    doc = json.loads(rp.write_fit_json(_result(), tmp_path / "c.json").read_text())
    assert doc == {"estimate": {"Ksv": 0.005}, "condition": None, "nested": [None, 1.5, {"x": None}],
                   "tuple": [1.0, None]}
    assert (tmp_path / "c.json").read_text().startswith('{\n  "estimate": {\n    "Ksv": 0.005\n  },')


class _Plt:
    """``pyplot`` whose ``close`` keeps the figure for the test."""

    def __init__(self, real):
        self.real, self.figures = real, []

    def subplots(self, *args, **kwargs):
        self.subplots_kwargs = kwargs
        return self.real.subplots(*args, **kwargs)

    def close(self, fig):
        self.figures.append(fig)
        self.real.close(fig)


def _line(ax, label=None, index=None):
    lines = ax.get_lines()
    return lines[index] if index is not None else next(l for l in lines if l.get_label() == label)


def _adequacy():
    def rec(role, source, k):
        w = SimpleNamespace(lags=[1, 2, 3], values=[0.1 * k, -0.2, 0.05], band=[0.3, 0.3, 0.3])
        ind = SimpleNamespace(lags=[-1, 0, 1], values=[2.0, -4.0, 0.0], band=[4.0, 0.0, 2.0], statistic=12.34,
                              threshold=21.66)
        return SimpleNamespace(role=role, source=source, whiteness=w, independence=ind)

    return SimpleNamespace(records=[rec("estimation", "/data/run/est.csv", 1), rec("validation", "val.csv", 2)])


def test_plot_fit_draws_every_channel_and_the_residual_tests(tmp_path, monkeypatch):
    import matplotlib.colors as mcolors
    from matplotlib.image import imread

    plt = _Plt(core_plot.pyplot())
    monkeypatch.setattr(core_plot, "pyplot", lambda: plt)
    res = _result()
    path = rp.plot_fit(res, tmp_path / "fit.png", adequacy=_adequacy())
    assert path == tmp_path / "fit.png"
    assert imread(path).shape[:2] == (round(2.6 * 3 * 110), 11 * 110)  # figsize (11, 2.6 rows) at dpi 110
    fig = plt.figures[0]
    assert plt.subplots_kwargs == {"figsize": (11, 2.6 * 3), "squeeze": False}
    axes = np.array(fig.axes).reshape(3, 2)
    for row, (c, factor, unit) in enumerate((("y", 1e3, "mm"), ("P1", 1e-6, "MPa"))):
        left, right = axes[row]
        meas = Y if c == "y" else P1
        m, s = _line(left, "measured"), _line(left, "simulated")
        np.testing.assert_array_equal(m.get_xdata(), T)
        np.testing.assert_allclose(m.get_ydata(), meas * factor, rtol=1e-12)
        np.testing.assert_allclose(s.get_ydata(), res.simulated[c] * factor, rtol=1e-12)
        assert m.get_linewidth() == 0.8 and s.get_linewidth() == 0.8
        assert left.get_ylabel() == f"{c} [{unit}]"
        assert left.get_title() == f"{c}: fit {res.fit_percent[c]:.1f} %" and left.title.get_fontsize() == 9
        legend = left.get_legend()
        assert [t.get_text() for t in legend.get_texts()] == ["measured", "simulated"]
        assert legend.get_texts()[0].get_fontsize() == 8 and legend._loc == 1  # "upper right"
        r = _line(right, index=0)
        np.testing.assert_allclose(r.get_ydata(), (meas - res.simulated[c]) * factor, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(r.get_xdata(), T)
        assert r.get_linewidth() == 0.6 and mcolors.same_color(r.get_color(), "C3")
        assert right.get_ylabel() == f"residual [{unit}]"
    assert [ax.get_xlabel() for ax in axes[1]] == ["t [s]", "t [s]"]
    assert axes[0, 0].get_xlabel() == ""
    # the last row: autocorrelation with its band, cross-covariance over its band, per record
    white, indep = axes[2]
    lines = white.get_lines()
    assert len(lines) == 6
    for k in range(2):
        w, up, down = lines[3 * k:3 * k + 3]
        assert w.get_label() == ("estimation est.csv", "validation val.csv")[k]
        np.testing.assert_array_equal(w.get_xdata(), [1, 2, 3])
        np.testing.assert_allclose(w.get_ydata(), [0.1 * (k + 1), -0.2, 0.05])
        assert w.get_marker() == "." and w.get_linewidth() == 0.8 and mcolors.same_color(w.get_color(), f"C{k}")
        np.testing.assert_array_equal(up.get_ydata(), [0.3] * 3)
        np.testing.assert_array_equal(down.get_ydata(), [-0.3] * 3)
        for band in (up, down):
            assert band.get_linestyle() == "--" and band.get_linewidth() == 0.6
            assert mcolors.same_color(band.get_color(), f"C{k}")
    ind = [l for l in indep.get_lines() if l.get_marker() == "."]
    assert len(ind) == 2 and len(indep.get_lines()) == 4
    for k, line in enumerate(ind):
        np.testing.assert_array_equal(line.get_xdata(), [-1, 0, 1])
        np.testing.assert_allclose(line.get_ydata(), [0.5, -4.0 / 1e-300, 0.0])  # a band of 0 floored at 1e-300
        assert line.get_label() == ("estimation est.csv", "validation val.csv")[k] + ": 12.3 / 21.7"
        assert line.get_linewidth() == 0.8 and mcolors.same_color(line.get_color(), f"C{k}")
    for line, level in zip(indep.get_lines()[2:], (1.0, -1.0)):
        np.testing.assert_array_equal(line.get_ydata(), [level, level])
        assert line.get_linestyle() == "--" and line.get_linewidth() == 0.6 and mcolors.same_color(line.get_color(), "k")
    assert white.get_title() == "residual autocorrelation, 99 % band (whiteness)"
    assert indep.get_title() == "residual-input cross-covariance / its 99 % band (independence)"
    assert white.title.get_fontsize() == 9 and indep.title.get_fontsize() == 9
    assert white.get_xlabel() == "lag [samples]" and indep.get_xlabel() == "lag [samples]"
    for ax in (white, indep):
        assert ax.get_legend().get_texts()[0].get_fontsize() == 7
    # without the tests: one row per channel, the time axis on the last
    plt.figures.clear()
    rp.plot_fit(_result(simulated={"y": Y * 0.5}, fit_percent={"y": 50.0}), tmp_path / "one.png")
    assert imread(tmp_path / "one.png").shape[:2] == (286, 1210)
    (ax0, ax1), = np.array(plt.figures[0].axes).reshape(1, 2)
    assert ax0.get_xlabel() == "t [s]" and ax1.get_xlabel() == "t [s]" and ax0.get_title() == "y: fit 50.0 %"


def test_write_fit_html_table_channels_and_page(tmp_path, monkeypatch):
    got = {}

    def fit_figure(title, t, channels):
        got.update(title=title, t=t, channels=channels)
        return "FIG"

    monkeypatch.setattr(interactive, "fit_figure", fit_figure)
    monkeypatch.setattr(interactive, "figure_html", lambda fig, div: f"<div id={div}>{fig}</div>")
    monkeypatch.setattr(interactive, "page", lambda title, body: got.update(page=title, body=body) or "PAGE")
    free = [FreeParameter("a<b", "plant", 1.0, 0.5, 2.0, "m&s"), FREE[1]]
    res = _result(free=free, estimate={"a<b": 1.25, "mt": 40.0}, ci_low={"a<b": 1.0, "mt": 39.0},
                  ci_high={"a<b": 1.5, "mt": 41.0}, data=_data("r<1>.csv"))
    path = rp.write_fit_html(res, tmp_path / "fit.html", command="identify --x '<y>'")
    assert path == tmp_path / "fit.html" and path.read_text(encoding="utf-8") == "PAGE"
    assert got["page"] == "ehservo identify: fit"
    assert got["title"] == "Measured vs simulated, and the residual (drag to zoom, double-click to reset)"
    np.testing.assert_array_equal(got["t"], T)
    (cy, cp) = got["channels"]
    assert (cy.name, cy.unit, cy.scale, cy.fit_percent) == ("y", "mm", 1e3, 91.25)
    assert (cp.name, cp.unit, cp.scale, cp.fit_percent) == ("P1", "MPa", 1e-6, 78.5)
    np.testing.assert_array_equal(cy.measured, Y)
    np.testing.assert_array_equal(cp.measured, P1)
    np.testing.assert_array_equal(cp.simulated, res.simulated["P1"])
    assert got["body"] == [
        "<h1>Identification of Linear3Plant from r&lt;1&gt;.csv</h1>",
        "<pre>identify --x &#x27;&lt;y&gt;&#x27;</pre>",
        "<table><thead><tr><th>parameter</th><th>estimate</th><th>95 % interval</th><th>unit</th></tr></thead>"
        "<tbody><tr><td>a&lt;b</td><td>1.25</td><td>1 .. 1.5</td><td>m&amp;s</td></tr>"
        "<tr><td>mt</td><td>40</td><td>39 .. 41</td><td>kg</td></tr></tbody></table>",
        "<div id=fit>FIG</div>",
        '<p class="note">fit.png holds the same with the residual tests; fit.json every number.</p>']
    rp.write_fit_html(_result(data=SimpleNamespace(t=T, y=Y, channels={"P1": P1})), tmp_path / "b.html")
    assert got["body"][0] == "<h1>Identification of Linear3Plant from ?</h1>" and len(got["body"]) == 4
    assert got["body"][1].startswith("<table>")


def test_summary_lines_estimates_fits_and_warnings():
    res = _result(estimate={"Ksv": 0.01 * (1 - 1e-7), "mt": 40.0}, std_error={"Ksv": 0.0005, "mt": 0.5},
                  flagged_pairs=[("Ksv", "mt", -0.97)], unidentifiable=["beta_e / Vt"])
    lines = rp.summary_lines(res, validation={"y": 80.04, "P1": 70.0})
    assert lines == [
        f"  {'Ksv':22s} {0.01 * (1 - 1e-7):12.6g} {'m^3/s/V':12s} +/- {100 * 0.0005 / (0.01 * (1 - 1e-7)):5.2f} %  "
        "95 % [0.0048, 0.0052]",
        f"  {'mt':22s} {40.0:12.6g} {'kg':12s} +/-  1.25 %  95 % [39, 41]",
        "  fit: y 91.2 %, P1 78.5 %",
        "  validation: y 80.0 %, P1 70.0 %",
        "  warning: Ksv ended at its bound (0.01 m^3/s/V): widen --bounds, or the record does not excite "
        "what separates it (see docs/identify.md)",
        "  warning: mt ended at its bound (40 kg): widen --bounds, or the record does not excite what separates it "
        "(see docs/identify.md)",
        "  warning: Ksv and mt correlated -0.970: the data hardly separate them",
        "  warning: not identifiable from these data: beta_e / Vt"]
    assert lines[0] == ("  " + "Ksv".ljust(22) + " " + "0.01".rjust(12) + " " + "m^3/s/V".ljust(12)
                        + " +/-  5.00 %  95 % [0.0048, 0.0052]")
    # inside the bounds (the low one too), no validation, an estimate of 0: no relative error
    free = [FreeParameter("Ksv", "plant", 0.004, 0.001, 0.01, "m^3/s/V"),
            FreeParameter("lap", "bench", 0.0, -0.05, 0.1, "1", 1.0)]
    res = _result(free=free, estimate={"Ksv": 0.001 * (1 + 1.5e-6), "lap": 0.0}, std_error={"Ksv": 1e-5, "lap": 0.01},
                  ci_low={"Ksv": 0.0009, "lap": -0.02}, ci_high={"Ksv": 0.0011, "lap": 0.02})
    lines = rp.summary_lines(res)
    assert lines[1] == f"  {'lap':22s} {0.0:12.6g} {'1':12s} +/-   nan %  95 % [-0.02, 0.02]"
    assert len(lines) == 3 and lines[2] == "  fit: y 91.2 %, P1 78.5 %"
    res = _result(estimate={"Ksv": 0.01 * (1 - 1.5e-6), "mt": 25.0})  # 1.5e-6 from the upper bound: inside
    assert rp.summary_lines(res)[2:] == ["  fit: y 91.2 %, P1 78.5 %"]
    res = _result(estimate={"Ksv": 0.001 * (1 + 5e-7), "mt": 25.0})
    assert rp.summary_lines(res)[2:] == ["  fit: y 91.2 %, P1 78.5 %",
                                         "  warning: Ksv ended at its bound (0.001 m^3/s/V): widen --bounds, or the "
                                         "record does not excite what separates it (see docs/identify.md)"]


def test_summary_bound_warning_is_relative_for_tiny_parameters():
    """Bug (issue 25): ``np.isclose``'s default ``atol=1e-8`` (SI) put a leakage coefficient at its bound."""
    free = [FreeParameter("Ctp", "plant", 5e-18, 1e-18, 2.5e-17, "m^3/s/Pa")]
    res = _result(free=free, estimate={"Ctp": 5e-18}, std_error={"Ctp": 1e-19}, ci_low={"Ctp": 4.8e-18},
                  ci_high={"Ctp": 5.2e-18})
    assert not [line for line in rp.summary_lines(res) if "ended at its bound" in line]
    res = _result(free=free, estimate={"Ctp": 2.5e-17 * (1 - 5e-7)}, std_error={"Ctp": 1e-19},
                  ci_low={"Ctp": 4.8e-18}, ci_high={"Ctp": 5.2e-18})
    assert rp.summary_lines(res)[-1].startswith("  warning: Ctp ended at its bound (2.5e-17 m^3/s/Pa)")


def test_finite_is_every_value_finite():
    assert rp.finite({"y": 1.0, "P1": -2.0}) and rp.finite({})
    assert not rp.finite({"y": 1.0, "P1": -math.inf}) and not rp.finite({"y": math.nan, "P1": 1.0})
