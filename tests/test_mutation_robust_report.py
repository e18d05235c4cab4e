"""robust/report.py pinned (issue 25): the summary's counts, quantiles (numpy), reasons and
cases, the ranking's ties, RBD-FAST's harmonics and skip reasons, the fallback of the most
influential parameter (a rank correlation by hand), the labels, the strict JSON, the figures'
axes (the figure caught at ``savefig``), and the files of a study; all on hand-built results."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ehservo.control import PID
from ehservo.core.atomic import MARKER
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.robust import report
from ehservo.robust.design import Design
from ehservo.robust.report import (
    GENERATOR, KEY_METRICS, metric_label, rbd_harmonics, run_config, sensitivity, summarize, worst_samples,
    write_study,
)
from ehservo.robust.study import StudyResult, StudySpec, sample_plant
from ehservo.robust.uncertainty import UncertaintySpace, parse_vary
from ehservo.sim.daq import Daq
from ehservo.sim.signals import Step

P0 = SystemParameters()
SPACE = parse_vary("mt=15..60kg,beta_e=±40%", P0)


def _result(n=6, *, failed=None, reasons=None, metrics=None, space=SPACE, values=None, seeds=None, **kw):
    spec = StudySpec(plant=Linear3Plant(), controller=PID(kp=2.0), reference=Step(0.01, at=0.01), space=space,
                     samples=n, duration=0.05, chunk_size=n)
    if values is None:
        values = np.column_stack([np.linspace(20.0, 55.0, n), np.linspace(5e8, 9e8, n)])[:, :space.dim]
    seeds = np.arange(n, dtype=np.int64) + 3 if seeds is None else seeds
    design = Design(space=space, unit=np.zeros_like(values), values=values, noise_seeds=seeds, method="sobol",
                    seed=1)
    failed = np.zeros(n, bool) if failed is None else np.asarray(failed)
    reasons = np.array(reasons if reasons is not None else [""] * n, dtype=str)
    metrics = metrics if metrics is not None else {"iae": np.arange(n, dtype=float)}
    cols = {"sample": np.arange(n), "noise_seed": seeds, **{k: values[:, j] for j, k in enumerate(space.names)},
            "failed": failed, "reason": reasons, "fail_time_s": np.full(n, np.nan), **metrics}
    return StudyResult(spec=spec, design=design, columns=cols, metric_names=tuple(metrics), wall_time=2.0, **kw)


# --------------------------------------------------------------------------- small pieces
def test_finite_makes_strict_json_recursively():
    obj = {"a": np.float64(1.5), "b": float("nan"), "c": [np.inf, -np.inf, np.int64(3)], "d": (np.bool_(True),),
           "e": "x", "f": 2, "g": None, "h": {"i": np.float32(0.25)}}
    got = report._finite(obj)
    assert got == {"a": 1.5, "b": None, "c": [None, None, 3], "d": [True], "e": "x", "f": 2, "g": None,
                   "h": {"i": 0.25}}
    assert type(got["a"]) is float and type(got["c"][2]) is int and type(got["d"][0]) is bool
    assert type(got["h"]["i"]) is float and type(got["d"]) is list


def test_key_metrics_in_their_order_with_a_finite_value():
    res = _result(metrics={"clamp_fraction": np.ones(6), "other": np.ones(6), "iae": np.r_[np.nan, np.ones(5)],
                           "overshoot_pct": np.full(6, np.nan)})
    assert report.key_metrics(res) == ["iae", "clamp_fraction"]
    assert KEY_METRICS == ("iae", "max_abs_error_m", "overshoot_pct", "settling_time_s", "amplitude_attenuation_pct",
                           "phase_lag_deg", "control_total_variation_v", "chattering_index", "clamp_fraction")
    assert GENERATOR == "ehservo robustness"


def test_worst_samples_skip_failed_and_nan_and_break_ties_by_index():
    res = _result(7, failed=[False, True, False, False, False, False, False],
                  metrics={"iae": np.array([1.0, 9.0, 3.0, np.nan, 3.0, 2.0, 3.0]), "x": np.zeros(7)})
    assert worst_samples(res, "iae", 3) == [2, 4, 6]
    assert worst_samples(res, "iae", 10) == [2, 4, 6, 5, 0]
    assert worst_samples(res, "iae", 0) == []
    assert all(type(i) is int for i in worst_samples(res, "iae", 2))
    with pytest.raises(ValueError) as exc:
        worst_samples(res, "ise", 1)
    assert str(exc.value) == "rank metric: 'ise' is not a metric of this study; known: iae, x"


@pytest.mark.parametrize("n, m", [(0, 0), (5, 0), (9, 1), (10, 2), (13, 2), (14, 3), (41, 9), (42, 10), (43, 10),
                                  (2000, 10)])
def test_rbd_harmonics_keep_twice_m_below_half_of_n(n, m):
    assert rbd_harmonics(n) == m
    # the largest M <= 10 with 2 M < n // 2, by search
    assert m == max([k for k in range(0, 11) if 2 * k < n // 2] or [0])


def test_rbd_harmonics_with_another_cap():
    assert rbd_harmonics(1000, 4) == 4 and rbd_harmonics(21, 8) == 4


@pytest.mark.parametrize("name, label, scale", [
    ("iae", "IAE (mm s)", 1e3), ("final_error_m", "final error (mm)", 1e3), ("lag_s", "lag (s)", 1.0),
    ("peak_v", "peak (V)", 1.0), ("share_pct", "share (%)", 1.0), ("angle_deg", "angle (deg)", 1.0),
    ("clamp_fraction", "clamp fraction", 1.0), ("plain", "plain", 1.0)])
def test_metric_labels(name, label, scale):
    assert metric_label(name) == (label, scale) and type(metric_label(name)[1]) is float


# --------------------------------------------------------------------------- the summary
def test_summary_counts_reasons_quantiles_failures_and_cases():
    n = 8
    iae = np.array([0.5, 2.0, np.nan, 1.0, 4.0, 3.0, 8.0, 0.25])
    failed = np.array([False, False, True, False, False, True, True, False])
    reasons = ["", "", "invalid parameters: mt: must be > 0", "", "", "non-finite state at t = 0.1 s",
               "task error: KilledWorker: x", ""]
    res = _result(n, failed=failed, reasons=reasons, metrics={"iae": iae, "gone": np.full(n, np.nan)},
                  task_times=np.array([1.0, 3.0]), sim_times=np.array([0.5, 1.5]))
    s = summarize(res, rank_metric="iae", worst=2)
    assert (s["samples"], s["failed"], s["failure_rate"]) == (8, 3, 3 / 8)
    assert s["failure_reasons"] == {"invalid parameters": 1, "non-finite state": 1, "task error": 1}
    ok = np.array([0.5, 2.0, 1.0, 4.0, 0.25])
    q = s["quantiles"]["iae"]
    assert q == {"n": 5, "mean": ok.mean(), "min": 0.25, "max": 4.0, "p5": np.quantile(ok, 0.05),
                 "p50": 1.0, "p95": np.quantile(ok, 0.95), "p99": np.quantile(ok, 0.99)}
    assert q["p95"] == pytest.approx(2.0 + 0.8 * 2.0) and q["p5"] == pytest.approx(0.25 + 0.2 * 0.25)
    assert s["quantiles"]["gone"] == {"n": 0}
    assert s["first_failures"] == [
        {"sample": i, "reason": reasons[i], "parameters": {"mt": res.design.values[i, 0],
                                                           "beta_e": res.design.values[i, 1]}} for i in (2, 5, 6)]
    assert s["worst_cases"] == [{"sample": 4, "iae": 4.0, "noise_seed": 7, "parameters": {
        "mt": res.design.values[4, 0], "beta_e": res.design.values[4, 1]}}, {"sample": 1, "iae": 2.0, "noise_seed": 4,
        "parameters": {"mt": res.design.values[1, 0], "beta_e": res.design.values[1, 1]}}]
    assert s["rank_metric"] == "iae" and s["duration_s"] == 0.05 and s["ts_s"] == 1e-3
    assert s["design"] == {"method": "sobol", "seed": 1, "noise_seeds": 1, "chunk_size": 8}
    assert s["timing"] == {"wall_s": 2.0, "runs_per_s": 4.0, "chunks": 2, "task_s_mean": 2.0, "sim_s_mean": 1.0}
    assert s["executor"] is None and s["plant"] == res.spec.plant.to_dict()
    assert s["controller"] == res.spec.controller.to_dict() and s["nominal_model"] == P0.to_dict()
    assert s["reference"] == res.spec.reference.to_dict() and s["uncertainty"] == SPACE.to_dict()
    assert type(s["failed"]) is int and type(s["worst_cases"][0]["noise_seed"]) is int


def test_summary_default_worst_count_and_timing_without_chunks():
    res = _result(8, metrics={"iae": np.arange(8.0)})
    s = summarize(res)
    assert [c["sample"] for c in s["worst_cases"]] == [7, 6, 5, 4, 3] and s["rank_metric"] == "iae"
    assert s["timing"]["chunks"] == 0 and s["timing"]["task_s_mean"] is None and s["timing"]["sim_s_mean"] is None
    assert s["failure_reasons"] == {} and s["first_failures"] == []


def test_summary_lists_the_first_twenty_failures_and_the_executor():
    class Info:
        def to_dict(self):
            return {"kind": "fake"}

    n = 25
    res = _result(n, failed=np.ones(n, bool), reasons=["error: ValueError: x"] * n, executor=Info(),
                  metrics={"iae": np.full(n, np.nan)})
    s = summarize(res, worst=3)
    assert [f["sample"] for f in s["first_failures"]] == list(range(20)) and s["failure_reasons"] == {"error": 25}
    assert s["executor"] == {"kind": "fake"} and s["worst_cases"] == []


# --------------------------------------------------------------------------- sensitivity
def _sens_result(n, y, failed=None, space=SPACE):
    rng = np.random.default_rng(3)
    values = np.column_stack([rng.uniform(15.0, 60.0, n), rng.uniform(4.2e8, 9.8e8, n)])[:, :space.dim]
    return _result(n, values=values, failed=failed, metrics={"iae": y(values)}, space=space)


def test_sensitivity_is_salibs_rbd_fast_with_the_harmonics_used():
    from SALib.analyze import rbd_fast

    res = _sens_result(41, lambda v: (v[:, 1] / 7e8) ** 2)
    s = sensitivity(res, ["iae"])
    problem = {"num_vars": 2, "names": ["mt", "beta_e"], "bounds": [list(f.bounds) for f in SPACE.factors]}
    want = rbd_fast.analyze(problem, res.design.values, res.columns["iae"], M=9, num_resamples=20, seed=1)["S1"]
    assert s["method"] == "rbd_fast" and s["M"] == 10 and s["M_used"] == {"iae": 9} and s["skipped"] == {}
    assert s["indices"] == {"iae": {"mt": float(want[0]), "beta_e": float(want[1])}}
    assert s["indices"]["iae"]["beta_e"] > 0.8


def test_sensitivity_of_the_failures_and_the_skip_reasons():
    n = 40
    failed = np.zeros(n, bool)
    failed[:31] = True  # 9 successful samples: too few for the metric, the failures over all 40
    res = _sens_result(n, lambda v: v[:, 0], failed=failed)
    s = sensitivity(res, ["iae"])
    assert s["skipped"] == {"iae": "needs >= 10 finite values (has 9)"}
    assert list(s["indices"]) == ["failed"] and s["M_used"] == {"failed": 9}
    const = sensitivity(_sens_result(20, lambda v: np.ones(len(v))), ["iae"])
    assert const["skipped"] == {"iae": "constant over the 20 samples"} and const["indices"] == {}
    # no failure, or every sample failed: no failure indicator
    assert "failed" not in sensitivity(_sens_result(30, lambda v: v[:, 0]), ["iae"])["indices"]
    every = sensitivity(_sens_result(30, lambda v: v[:, 0], failed=np.ones(30, bool)), ["iae"])
    assert every["indices"] == {} and every["skipped"] == {"iae": "needs >= 10 finite values (has 0)"}


def test_sensitivity_exactly_ten_values_and_nan_left_out():
    y = lambda v: np.r_[v[:10, 0], np.full(len(v) - 10, np.nan)]  # noqa: E731
    s = sensitivity(_sens_result(14, y), ["iae"])
    assert s["M_used"] == {"iae": 2} and "iae" in s["indices"]


def test_sensitivity_defaults_to_the_key_metrics_and_no_space():
    res = _sens_result(30, lambda v: v[:, 0])
    assert list(sensitivity(res)["indices"]) == ["iae"]
    none = _result(4, space=UncertaintySpace(()), values=np.zeros((4, 0)))
    assert sensitivity(none) == {"method": "rbd_fast", "note": "no varied parameter"}


def test_a_failing_analysis_skips_the_metric_with_the_reason(monkeypatch):
    from SALib.analyze import rbd_fast

    def boom(*args, **kw):
        raise ZeroDivisionError("float   division\n by zero")

    monkeypatch.setattr(rbd_fast, "analyze", boom)
    s = sensitivity(_sens_result(30, lambda v: v[:, 0]), ["iae"])
    assert s["skipped"] == {"iae": "RBD-FAST failed: ZeroDivisionError: float division by zero"}
    assert s["indices"] == {} and s["M_used"] == {}


def _ranks(x):
    return np.argsort(np.argsort(x))


def test_most_influential_from_the_indices_or_by_rank_correlation():
    res = _sens_result(12, lambda v: -v[:, 1] + 0.0 * v[:, 0])
    assert report._most_influential(res, {"indices": {"iae": {"mt": 0.2, "beta_e": 0.7}}}, "iae") == "beta_e"
    assert report._most_influential(res, {"indices": {"iae": {"mt": 0.9, "beta_e": 0.7}}}, "iae") == "mt"
    # no index: the largest |Spearman correlation| (here -1 for beta_e)
    assert report._most_influential(res, {}, "iae") == "beta_e"
    x = res.design.values
    y = res.columns["iae"].copy()
    y[:3] = np.nan
    res.columns["iae"] = y
    rho = {k: abs(np.corrcoef(_ranks(x[3:, j]), _ranks(y[3:]))[0, 1]) for j, k in enumerate(("mt", "beta_e"))}
    assert report._most_influential(res, {"indices": {}}, "iae") == max(rho, key=rho.get)


def test_most_influential_with_two_values_only_takes_the_first_parameter():
    y = np.full(6, np.nan)
    y[[1, 4]] = [1.0, 2.0]
    res = _result(6, metrics={"iae": y})
    assert report._most_influential(res, {}, "iae") == "mt"
    y3 = np.full(6, np.nan)
    y3[[0, 2, 5]] = [3.0, 2.0, 1.0]
    values = np.column_stack([[1.0, 0, 2.0, 0, 0, 3.0], [1.0, 0, 3.0, 0, 0, 2.0]])
    res3 = _result(6, values=values, metrics={"iae": y3})
    assert report._most_influential(res3, {}, "iae") == "mt"  # |rho| 1 for mt, 0.5 for beta_e


# --------------------------------------------------------------------------- run.json
def test_run_config_is_the_samples_plant_on_the_nominal_model_with_its_seed():
    res = _result(4)
    cfg = run_config(res, 2)
    assert (cfg["seed"], cfg["duration_s"], cfg["ts_s"], cfg["load_n"]) == (5, 0.05, 1e-3, None)
    assert cfg["plant"]["kind"] == "linear3" and cfg["plant"]["parameters"]["mt"] == res.design.values[2, 0]
    assert cfg["plant"]["parameters"]["beta_e"] == res.design.values[2, 1] != P0.beta_e
    assert cfg["model"]["mt"] == P0.mt and cfg["model"]["beta_e"] == P0.beta_e
    assert (cfg["integrator"], cfg["substeps"], cfg["tol"]) == ("dp54", None, 1e-7)  # the default (issue 23)
    assert cfg["estimator"] == {"kind": "full", "options": {}} and cfg["daq"]["delay_samples"] == 0
    assert cfg["controller"] == {"kind": "pid", "gains": {"kp": 2.0, "ki": 0.0, "kd": 0.0}}
    assert cfg["reference"] == {"kind": "step", "final": 0.01, "at": 0.01, "initial": 0.0}
    other = StudyResult(spec=StudySpec(**{**{f: getattr(res.spec, f) for f in res.spec.__dataclass_fields__},
                                          "integrator": "dp54", "tol": 1e-7, "daq": Daq(delay_samples=2),
                                          "model": SystemParameters(mt=30.0), "load": 50.0}),
                        design=res.design, columns=res.columns, metric_names=res.metric_names, wall_time=1.0)
    cfg = run_config(other, 0)
    assert (cfg["integrator"], cfg["substeps"], cfg["tol"], cfg["load_n"]) == ("dp54", None, 1e-7, 50.0)
    assert cfg["daq"]["delay_samples"] == 2 and cfg["model"]["mt"] == 30.0 and cfg["seed"] == 3
    rk = StudyResult(spec=StudySpec(**{**{f: getattr(res.spec, f) for f in res.spec.__dataclass_fields__},
                                       "integrator": "rk4", "substeps": 3}),
                     design=res.design, columns=res.columns, metric_names=res.metric_names, wall_time=1.0)
    assert run_config(rk, 0)["substeps"] == 3


def test_run_config_of_a_plant_factory_is_its_own():
    class Factory(Linear3Plant):
        def run_config(self, spec, values, seed):
            return {"values": list(values), "seed": seed, "type": type(seed).__name__}

    res = _result(3)
    res = StudyResult(spec=StudySpec(**{**{f: getattr(res.spec, f) for f in res.spec.__dataclass_fields__},
                                        "plant": Factory()}), design=res.design, columns=res.columns,
                      metric_names=res.metric_names, wall_time=1.0)
    assert run_config(res, 1) == {"values": list(res.design.values[1]), "seed": 4, "type": "int"}


# --------------------------------------------------------------------------- figures
class Caught:
    def __init__(self, monkeypatch):
        import matplotlib.figure

        self.figs, self.paths = [], []

        def savefig(fig, path, **kw):  # the figure is read, not rendered (a few tenths of a second each)
            self.figs.append(fig)
            self.paths.append((path, kw))
            Path(path).write_bytes(b"png")

        monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)


def test_metrics_figure_panels_labels_and_ecdf(tmp_path, monkeypatch):
    caught = Caught(monkeypatch)
    iae = np.array([3e-3, 1e-3, np.nan, 2e-3, 5e-3, 4e-3])
    res = _result(6, failed=[False, False, False, False, False, True],
                  metrics={"iae": iae, "clamp_fraction": np.linspace(0, 1, 6)})
    path = report.plot_metrics(res, tmp_path / "m.png", ["iae", "clamp_fraction"])
    assert path == tmp_path / "m.png" and path.read_bytes() == b"png"
    (fig,) = caught.figs
    assert caught.paths[0][1] == {"dpi": 100}
    axes = fig.axes
    assert len(axes) == 4  # two columns, histogram above ECDF
    hist, hist2, ecdf, ecdf2 = axes[0], axes[1], axes[2], axes[3]
    assert hist.get_title() == "IAE (mm s)" and ecdf.get_xlabel() == "IAE (mm s)"
    assert hist2.get_title() == "clamp fraction" and hist.get_ylabel() == "samples" and ecdf.get_ylabel() == "ECDF"
    assert hist2.get_ylabel() == "" and ecdf.get_ylim() == (0.0, 1.0)
    (line,) = ecdf.get_lines()
    np.testing.assert_allclose(line.get_xdata(), [1.0, 2.0, 3.0, 5.0])  # mm s, the failed and NaN left out
    np.testing.assert_allclose(line.get_ydata(), [0.25, 0.5, 0.75, 1.0])
    assert line.get_drawstyle() == "steps-post"
    assert len(hist.patches) == 5  # min(50, max(5, 4 // 10)) bins
    assert fig._suptitle.get_text() == "pid on linear3: 6 samples, 1 failed"
    assert hist.xaxis.get_major_formatter().get_useOffset() is False
    np.testing.assert_allclose(fig.get_size_inches(), [3.6 * 2, 2.9 * 2])


def test_metrics_figure_rows_blank_panels_and_many_bins(tmp_path, monkeypatch):
    caught = Caught(monkeypatch)
    n = 800
    res = _result(n, metrics={k: np.linspace(0, 1, n) for k in ("a", "b", "c")})
    report.plot_metrics(res, tmp_path / "m.png", ["a", "b", "c"], per_row=2)
    (fig,) = caught.figs
    assert len(fig.axes) == 8  # 2 columns, 2 rows of histogram + ECDF
    assert [ax.axison for ax in fig.axes] == [True] * 5 + [False, True, False]
    assert len(fig.axes[0].patches) == 50 and fig.axes[4].get_title() == "c" and fig.axes[4].get_ylabel() == "samples"
    np.testing.assert_allclose(fig.get_size_inches(), [3.6 * 2, 2.9 * 4])
    caught.figs.clear()
    report.plot_metrics(_result(120, metrics={"a": np.arange(120.0)}), tmp_path / "j.png", ["a"])
    assert len(caught.figs[0].axes) == 2 and len(caught.figs[0].axes[0].patches) == 12
    caught.figs.clear()
    one = np.full(3, np.nan)
    one[1] = 2.0
    report.plot_metrics(_result(3, metrics={"a": one}), tmp_path / "k.png", ["a"])
    (line,) = caught.figs[0].axes[1].get_lines()
    assert line.get_xdata().tolist() == [2.0] and line.get_ydata().tolist() == [1.0]


def test_influence_figure_marks_the_failures_at_the_top(tmp_path, monkeypatch):
    caught = Caught(monkeypatch)
    iae = np.array([1e-3, 4e-3, np.nan, 2e-3, 9.0, 3e-3])
    res = _result(6, failed=[False, False, True, False, True, False], metrics={"iae": iae})
    path = report.plot_influence(res, tmp_path / "i.png", "beta_e", "iae")
    assert path == tmp_path / "i.png"
    (fig,) = caught.figs
    (ax,) = fig.axes
    runs, fails = ax.collections
    np.testing.assert_allclose(runs.get_offsets(), np.column_stack([res.design.values[[0, 1, 3, 5], 1],
                                                                    [1.0, 4.0, 2.0, 3.0]]))
    np.testing.assert_allclose(fails.get_offsets(), [[res.design.values[2, 1], 4.0], [res.design.values[4, 1], 4.0]])
    assert ax.get_xlabel() == "beta_e [Pa]" and ax.get_ylabel() == "IAE (mm s)"
    assert ax.get_title() == "most influential parameter on IAE (mm s)"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["runs", "failed"]
    assert fig.get_size_inches().tolist() == [6.0, 4.0] and caught.paths[0][1] == {"dpi": 100}
    caught.figs.clear()
    every = _result(3, failed=[True] * 3, metrics={"iae": np.full(3, np.nan)})
    report.plot_influence(every, tmp_path / "j.png", "mt", "iae")
    np.testing.assert_allclose(caught.figs[0].axes[0].collections[1].get_offsets()[:, 1], [1.0, 1.0, 1.0])
    caught.figs.clear()
    report.plot_influence(_result(3), tmp_path / "k.png", "mt", "iae")
    assert caught.figs[0].axes[0].get_legend() is None and caught.figs[0].axes[0].get_xlabel() == "mt [kg]"


# --------------------------------------------------------------------------- the folder
@pytest.fixture
def light_page(monkeypatch):
    """report.html without plotly.js inline (5 MB per page) and the figures not rendered: the
    page is robust/interactive.py's tests', the figures the tests above."""
    import matplotlib.figure

    from ehservo.robust import interactive

    monkeypatch.setattr(interactive, "page", lambda title, body: "\n".join(body))
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, path, **kw: Path(path).write_bytes(b"png"))


def test_write_study_files_cases_and_summary(tmp_path, light_page):
    n = 12
    iae = np.linspace(1e-3, 2e-3, n)
    iae[3] = 9e-3
    res = _result(n, metrics={"iae": iae, "rmse_m": iae / 2})
    out = tmp_path / "s"
    summary = write_study(res, out, worst=2, command="ehservo robustness ...")
    assert [c["sample"] for c in summary["worst_cases"]] == [3, 11]
    assert [c["run_json"] for c in summary["worst_cases"]] == ["worst/01-sample-3/run.json",
                                                              "worst/02-sample-11/run.json"]
    on_disk = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert on_disk == json.loads(json.dumps(report._finite(summary)))
    assert on_disk["command"] == "ehservo robustness ..." and on_disk["sensitivity"]["method"] == "rbd_fast"
    assert on_disk["files"][:4] == ["samples.parquet", "summary.json", "metrics.png", "influence.png"]
    assert on_disk["files"][-2:] == ["worst/01-sample-3/run.json", "worst/02-sample-11/run.json"]
    assert "report.html" in on_disk["files"]
    assert on_disk["most_influential"] == {"metric": "iae", "parameter": report._most_influential(
        res, summary["sensitivity"], "iae")}
    run = json.loads((out / "worst" / "01-sample-3" / "run.json").read_text(encoding="utf-8"))
    assert run == json.loads(json.dumps(report._finite(run_config(res, 3))))
    assert (out / "worst" / "01-sample-3" / "run.json").read_text(encoding="utf-8").endswith("}\n")
    import pyarrow.parquet as pq

    assert pq.read_table(out / "samples.parquet").column("iae").to_pylist() == iae.tolist()
    assert {"samples.parquet", "summary.json", "metrics.png", "influence.png", "report.html", MARKER} == {
        p.name for p in out.iterdir() if p.is_file()}


def test_write_study_without_key_metrics_or_rank_metric_figures(tmp_path, light_page):
    res = _result(4, metrics={"rmse_x": np.ones(4)})
    summary = write_study(res, tmp_path / "s", rank_metric="rmse_x", worst=1)
    assert summary["files"][:2] == ["samples.parquet", "summary.json"]
    assert "metrics.png" not in summary["files"] and "influence.png" not in summary["files"]
    assert "most_influential" not in summary and not (tmp_path / "s" / "metrics.png").exists()
    assert summary["files"][-1] == "worst/01-sample-0/run.json"


def test_a_failed_sensitivity_warns_and_the_files_are_written(tmp_path, monkeypatch, light_page):
    warned = []

    def boom(result, metrics=None):
        raise RuntimeError("no\n  luck")

    monkeypatch.setattr(report, "sensitivity", boom)
    import ehservo.core.warn as w

    monkeypatch.setattr(w, "warn", lambda text, *a, **k: warned.append(text))
    summary = write_study(_result(6), tmp_path / "s", worst=1)
    assert summary["sensitivity"] == {"method": "rbd_fast", "note": "not computed: RuntimeError: no luck"}
    assert warned == ["sensitivity: not computed (RuntimeError: no luck); the study's other files are written"]
    assert (tmp_path / "s" / "summary.json").is_file() and math.isfinite(summary["failure_rate"])
