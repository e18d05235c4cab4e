"""``ehservo reproduce``: scenario files, the report folder, computed claims, one-line errors.

The end-to-end tests run the CLI on ``tests/data/reproduce_small.toml`` (four 3-s cases, the
paper's SMC against a PID in the DSVSC's role, no tuned gains), so they do not depend on the
tuning of the shipped controllers. Numbers in the report are checked against independent
computations from the written CSV files (not against the code's own metrics).
"""

from __future__ import annotations

import base64
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.cli import main
from ehservo.sim.timeseries import split_header
from ehservo.study.claims import check_claims
from ehservo.study.output import MARKER
from ehservo.study.run import Study, resolve_controllers, run_metrics
from ehservo.analysis.vocabulary import METRICS
from ehservo.study.scenarios import load_scenarios, load_tuned, parse_scenarios

DATA = Path(__file__).parent / "data"
SMALL = DATA / "reproduce_small.toml"
CASES = ("sine", "step", "step_late", "b_step")
LABELS = ("smc", "pid")
VERDICTS = {"supported", "partly", "not supported", "not checked"}


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def strict_json(path: Path):
    """Parse a JSON file, rejecting NaN / Infinity (not JSON)."""
    def bad(token):
        raise AssertionError(f"{path}: non-JSON constant {token}")

    return json.loads(path.read_text(), parse_constant=bad)


def md_tables(text: str) -> list[list[list[str]]]:
    """Every pipe table of a Markdown text: a list of rows (header first), separator checked."""
    tables, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
            continue
        if block:
            assert len(block) >= 3, f"table without data rows: {block}"
            assert re.fullmatch(r"\|(---\|)+", block[1]), f"bad separator row {block[1]!r}"
            rows = [[c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]] for row in [block[0], *block[2:]]]
            width = len(rows[0])
            assert block[1].count("---") == width
            for row in rows:
                assert len(row) == width, f"ragged table row {row}"
                assert all(cell for cell in row), f"empty cell in {row}"
            tables.append(rows)
            block = []
    return tables


def md_table_after(text: str, heading: str) -> list[list[str]]:
    part = re.split(rf"^#+ {re.escape(heading)}$", text, maxsplit=1, flags=re.M)[1]
    return md_tables(part)[0]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """The reduced study, reproduced once through the CLI."""
    out = tmp_path_factory.mktemp("rep") / "report"
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--scenarios", str(SMALL), "--out", str(out), "--quiet"])
    assert exc.value.code == 0
    return out


# --------------------------------------------------------------------------- end to end
def test_every_file_is_written(report):
    for name in ("report.md", "report.html", "report.json", "scenarios.toml", "tuned.toml", MARKER):
        assert (report / name).is_file(), name
    pngs = {p.name for p in (report / "figures").iterdir()}
    assert pngs == {f"{c}.png" for c in CASES} | {"overview-simulation.png", "overview-bench.png"}
    for png in (report / "figures").iterdir():
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    for case in CASES:
        for label in LABELS:
            d = report / "runs" / case / label
            assert {p.name for p in d.iterdir()} == {"timeseries.csv", "metrics.json", "run.json"}
    assert not list(report.parent.glob(".report.partial-*"))
    assert (report / "scenarios.toml").read_text() == SMALL.read_text()


def test_csv_and_json_are_well_formed(report):
    for case in CASES:
        for label in LABELS:
            d = report / "runs" / case / label
            header = [split_header(c)[0] for c in (d / "timeseries.csv").read_text().splitlines()[0].split(",")]
            assert header[:5] == ["t", "r", "y", "u", "e"]
            assert "clamped" in header and "x_pos" in header
            assert ("s" in header) == (label == "smc") and ("integral" in header) == (label == "pid")
            data = np.loadtxt(d / "timeseries.csv", delimiter=",", skiprows=1)
            assert data.shape == (3001, len(header))
            np.testing.assert_allclose(data[:, 0], np.arange(3001) * 1e-3, atol=1e-12)
            np.testing.assert_allclose(data[:, 4], data[:, 1] - data[:, 2], atol=1e-12)
            metrics = strict_json(d / "metrics.json")
            assert set(metrics) == set(METRICS)
            run = strict_json(d / "run.json")
            assert {"plant", "controller", "reference", "duration_s", "ts_s", "case", "label"} <= set(run)
            assert run["controller"]["kind"] == label and run["case"] == case and run["ts_s"] == 0.001
    rep = strict_json(report / "report.json")
    assert {"title", "created", "ehservo", "versions", "command", "scenarios", "tuned", "cases", "tables",
            "claims", "notes"} <= set(rep)
    assert [c["id"] for c in rep["cases"]] == list(CASES)
    for case in rep["cases"]:
        assert set(case["runs"]) == set(LABELS)
        for run in case["runs"].values():
            assert {"kind", "gains", "failed", "metrics", "paper", "files"} <= set(run)
            assert all((report / f).is_file() for f in run["files"].values())
    # the rise-time bound of the notes, from Table 1: Kv u0 / Kf = Ka Ksv u0 / Ap
    vmax = 0.004 * 0.00579 * 10.0 / 1e-3
    bound = 0.8 * 0.02 / vmax
    note = next(n for n in rep["notes"] if n.startswith("Fig. T(b)"))
    assert f"{bound:.4g} s" in note and "paper's rise times (SMC 0.015 s, PID 0.01 s) are below this bound" in note
    assert len(rep["claims"]) == 12
    for claim in rep["claims"]:
        assert {"id", "statement", "source", "method", "ours", "paper"} <= set(claim)
        assert claim["ours"]["verdict"] in VERDICTS and claim["paper"]["verdict"] in VERDICTS


def test_markdown_tables_and_values(report):
    text = (report / "report.md").read_text()
    tables = md_tables(text)
    assert len(tables) >= 6  # claims, 2 paper-layout tables, effort, controllers, metrics
    claims = md_table_after(text, "Claims of the paper: verdicts")
    assert claims[0] == ["Claim", "Our runs", "Excluded by construction", "The paper's own numbers",
                         "Refuted by", "Peak \\|u\\| (V)"] and len(claims) == 13
    for row in claims[1:]:
        for cell in (row[1], row[3]):
            assert re.fullmatch(r"(supported|partly|not supported|not checked) \(\d+/\d+\)", cell), cell
        assert row[2].isdigit() and row[4]
        # the peak command of the runs a claim counted; none counted: '-'
        assert (row[5] == "-") == row[1].endswith("(0/0)"), row
    numbers = md_table_after(text, "Section numbers")
    assert numbers[0] == ["Evaluating indicator", "Case", "PID paper", "PID ours", "SMC paper", "SMC ours"]
    rows = {r[0]: r for r in numbers[1:]}
    # the paper's values as typed in the scenario file
    assert rows["Phase lag (deg)"][2] == "0.005" and rows["Phase lag (deg)"][4] == "0.006"
    assert rows["Overshoot (%)"][4] == "40" and rows["Rise: t0 + rise time (s)"][4] == "0.515"
    # ours against an independent computation from the CSV: overshoot and the 10-90 % rise
    data = np.loadtxt(report / "runs" / "step" / "smc" / "timeseries.csv", delimiter=",", skiprows=1)
    t, y = data[:, 0], data[:, 2]
    overshoot = (y.max() - 0.02) / 0.02 * 100
    assert float(rows["Overshoot (%)"][5]) == pytest.approx(overshoot, rel=2e-3)
    after = t >= 0.5
    t10 = np.interp(0.002, y[after][: np.argmax(y[after] >= 0.002) + 1], t[after][: np.argmax(y[after] >= 0.002) + 1])
    t90 = np.interp(0.018, y[after][: np.argmax(y[after] >= 0.018) + 1], t[after][: np.argmax(y[after] >= 0.018) + 1])
    assert float(rows["Rise: t0 + rise time (s)"][5]) == pytest.approx(0.5 + (t90 - t10), abs=2e-4)
    effort = md_table_after(text, "Chattering and control effort")
    assert len(effort) == 1 + len(CASES) * len(LABELS)
    smc_step = next(r for r in effort if r[0] == "Fig. T(b)" and r[2] == "smc")
    u = data[:, 3]
    assert float(smc_step[3]) == pytest.approx(np.abs(np.diff(u)).sum(), rel=1e-3)


def test_every_table_shows_the_peak_command(report):
    """md, html and json: every table the report writes has a peak |u| column (or, paper layout, row)."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from report_tables import assert_every_table_shows_the_peak_command

    assert assert_every_table_shows_the_peak_command(report) >= 9


def test_html_is_self_contained(report):
    page = (report / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    images = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,([A-Za-z0-9+/=]+)">', page)
    assert len(images) == len(list((report / "figures").iterdir()))
    for data in images:
        assert base64.b64decode(data)[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'src="figures/' not in page and "<table>" in page
    assert page.count("<table>") == len(md_tables((report / "report.md").read_text()))


def test_html_has_one_interactive_figure_per_case_and_one_plotly_js(report):
    from plotly.offline import get_plotlyjs

    page = (report / "report.html").read_text()
    assert page.count(get_plotlyjs()) == 1
    ids = re.findall(r'<div id="case-([^"]+)" class="plotly-graph-div"', page)
    assert ids == list(CASES)
    md = (report / "report.md").read_text()
    assert f"*{len(CASES)} interactive figure(s) in report.html" in md and "<script" not in md


# --------------------------------------------------------------------------- claims are computed
def _reproduce_json(capsys, tmp_path, text, name):
    scen = tmp_path / f"{name}.toml"
    scen.write_text(text)
    out = tmp_path / name
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet")
    assert code == 0, err
    return json.loads((out / "report.json").read_text())


GAIN_STUDY = """format = 1
tuned = "none"
[defaults]
duration = "2s"
controllers = ["smc", "pid"]
[controllers.pid]
kind = "pid"
gains = { kp = 5.0 }
[claims]
smc = "smc"
dsvsc = "pid"
[[case]]
id = "step"
plant = "linear3"
reference = "step:final=20mm,at=0.5s"
[[case]]
id = "b_step"
study = "bench"
plant = "linear5"
reference = "step:final=20mm,at=0.5s"
"""


def test_changing_a_gain_changes_numbers_and_verdict(tmp_path, capsys):
    first = _reproduce_json(capsys, tmp_path, GAIN_STUDY, "before")
    changed = GAIN_STUDY.replace("gains = { kp = 5.0 }", "gains = { kp = 5.0, ki = 30.0 }")
    second = _reproduce_json(capsys, tmp_path, changed, "after")

    def metric(rep, case, label, key):
        return next(c for c in rep["cases"] if c["id"] == case)["runs"][label]["metrics"][key]

    def verdict(rep, cid):
        return next(c for c in rep["claims"] if c["id"] == cid)["ours"]

    for case in ("step", "b_step"):
        # a P loop on a type-1 plant does not overshoot; integral action does
        assert metric(first, case, "pid", "overshoot_pct") < 1e-3
        assert metric(second, case, "pid", "overshoot_pct") > 10.0
        assert metric(second, case, "smc", "overshoot_pct") == metric(first, case, "smc", "overshoot_pct")
    assert verdict(first, "overshoot")["verdict"] == "supported"
    assert verdict(second, "overshoot")["verdict"] == "not supported"
    assert verdict(second, "overshoot")["score"] == "0/2"
    run = next(c for c in second["cases"] if c["id"] == "step")["runs"]["pid"]
    assert run["gains"]["ki"] == 30.0


def test_case_gain_override_wins(tmp_path):
    text = SMALL.read_text().replace('reference = "step:final=20mm,at=1s"\n',
                                     'reference = "step:final=20mm,at=1s"\n[case.gains.pid]\nkp = 2.0\n')
    scen = tmp_path / "s.toml"
    scen.write_text(text)
    sc = load_scenarios(scen)
    tuned = {"smc": load_tuned(DATA / "reproduce_tuned_smc.toml")["smc"]}
    ctrls = resolve_controllers(sc, tuned)
    assert ctrls[("step_late", "pid")][0].kp == 2.0  # case override
    assert ctrls[("step", "pid")][0].kp == 5.0       # [controllers.pid] gains
    assert ctrls[("step", "smc")][0].c1 == 1234.0 and ctrls[("step", "smc")][0].eps == 7.0  # tuned
    from ehservo.control import SMC

    assert resolve_controllers(sc, {})[("step", "smc")][0].c1 == SMC().c1 != 1234.0  # defaults
    # [controllers.smc] gains win over the tuned ones, case gains over both
    text2 = text.replace("[claims]", "[controllers.smc]\ngains = { eps = 9.0 }\n[claims]").replace(
        'reference = "step:final=20mm,at=0.5s"\n',
        'reference = "step:final=20mm,at=0.5s"\n[case.gains.smc]\nk = 3.0\n', 1)
    scen.write_text(text2)
    ctrls = resolve_controllers(load_scenarios(scen), tuned)
    step, late = ctrls[("step", "smc")][0], ctrls[("step_late", "smc")][0]
    assert (step.c1, step.eps, step.k) == (1234.0, 9.0, 3.0) and (late.eps, late.k) == (9.0, 40.0)


def test_tuned_option_overrides_the_file(tmp_path, capsys):
    out = tmp_path / "r"
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(SMALL), "--cases", "step", "--tuned",
                           str(DATA / "reproduce_tuned_smc.toml"), "--out", str(out), "--quiet")
    assert code == 0, err
    rep = json.loads((out / "report.json").read_text())
    assert rep["cases"][0]["runs"]["smc"]["gains"]["c1"] == 1234.0
    assert rep["cases"][0]["runs"]["pid"]["gains"]["kp"] == 5.0


def test_paper_numbers_are_checked_as_printed():
    """The claims on the paper's own tables, worked out by hand from Tables 3 and 4."""
    sc = load_scenarios()
    study = Study(sc, (), {}, "", 0.0)
    claims = {c.id: c for c in check_claims(study)}
    assert all(c.ours.verdict == "not checked" for c in claims.values())
    # Table 3: DSVSC 1.5 -> 1.9 % (G1 -> G3) grows, SMC 3.0 -> 2.9 % does not
    amp = claims["sine_amplitude"].paper
    assert amp.verdict == "partly" and amp.score == "1/2"
    # frequency halved (G1 -> G2): DSVSC 1.5 -> 2.5 % grows, SMC 3.0 -> 3.0 % equal
    freq = claims["sine_frequency"].paper
    assert freq.verdict == "partly" and freq.score == "1/2"
    # overshoot: Fig. 8(b) 0.5 < 40, G1 0.179 < 2.2, G2 0.118 < 1.5, G3 2.85 < 2.91
    assert claims["overshoot"].paper.verdict == "supported" and claims["overshoot"].paper.score == "4/4"
    # simulation vs bench: amplitude error 0.1 / 0.43 % (Fig. 8 a) < 1.5 / 3.0 % (G1) holds; the
    # steady-state errors 0.1 / 0.25 mm (Fig. 8 b) are larger than the bench's 0 / 0.14 mm (G1, G2)
    sim = claims["sim_vs_bench"].paper
    assert sim.verdict == "partly" and sim.score == "2/6"
    holds = sorted(c.text for c in sim.comparisons if c.holds)
    assert len(holds) == 2 and all("Amplitude error" in t and "Fig. 8(a)" in t for t in holds)
    # phase lag in simulation: only Fig. 8 (a) has numbers, a spread needs two sines
    assert claims["phase_unchanged_sim"].paper.verdict == "not checked"


# --------------------------------------------------------------------------- bad files
BAD = [
    ("colour = 1\n", "colour", "unknown key"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nrefrence = "step:final=20mm"\n', "case.x.refrence", "unknown key"),
    ('[[case]]\nid = "x"\nplant = "linear3"\n', "case.x.reference", "missing"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\nduration = "10"\n',
     "case.x.duration", "no unit"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20"\n', "case.x.reference", "no unit"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\n[case.paper.smc]\n'
     'steady_state_value = 20.0\n', "case.x.paper.smc.steady_state_value", "needs a unit"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\nduration = 10\n',
     "case.x.duration", "with a unit"),
    ('[[case]]\nid = "x"\nplant = "linear9"\nreference = "step:final=20mm"\n', "case.x.plant", "unknown plant"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\ncontrollers = ["smc", "lqr"]\n',
     "case.x.controllers", "unknown controller"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\n[case.gains.pid]\nkp = -1.0\n',
     "case.x.gains.pid", "kp"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\n[case.gains.smc]\ncolour = 1\n',
     "case.x.gains.smc", "unknown gain"),
    ('[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\n[case.paper.smc]\nphase_lag = "1deg"\n',
     "case.x.paper.smc.phase_lag", "sine metric"),
    ('[[table]]\nid = "t"\ncases = ["nope"]\nmetrics = ["overshoot_pct"]\n', "table.t.cases[0]", "unknown case"),
    ('[[case]]\nid = "x"\nplant = "bench"\nreference = "step:final=20mm"\nintegrator = "euler"\n',
     "case.x.integrator", "must be one of rk4, dp54 (got 'euler')"),
]


@pytest.mark.parametrize("extra, key, problem", BAD)
def test_bad_scenario_files_give_one_line_errors(tmp_path, capsys, extra, key, problem):
    top = 'format = 1\ntuned = "none"\n' + ("" if extra.startswith("[") else extra)
    head = top + '[defaults]\ncontrollers = ["smc", "pid"]\n'
    good_case = '[[case]]\nid = "ok"\nplant = "linear3"\nreference = "step:final=20mm,at=0.5s"\nduration = "1s"\n'
    body = extra if extra.startswith("[[case]]") else good_case + (extra if extra.startswith("[[table]]") else "")
    scen = tmp_path / "bad-file.toml"
    scen.write_text(head + body)
    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet")
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "bad-file.toml" in err and key in err and problem in err, err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad-file.toml"]


def test_missing_format_and_invalid_toml(tmp_path, capsys):
    for text, problem in (("[[case]]\nid = 'x'\n", "format: missing"), ("format = = 1\n", "not valid TOML")):
        scen = tmp_path / "f.toml"
        scen.write_text(text)
        code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(tmp_path / "o"))
        assert code == 2 and problem in err and "f.toml" in err and err.count("\n") == 1
        assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- output folder safety
def _tiny(tmp_path: Path) -> Path:
    scen = tmp_path / "tiny.toml"
    scen.write_text('format = 1\ntuned = "none"\n[defaults]\ncontrollers = ["pid"]\n[claims]\ndsvsc = "pid"\n'
                    '[[case]]\nid = "s"\nplant = "linear3"\nreference = "step:final=20mm,at=0.1s"\n'
                    'duration = "0.5s"\n')
    return scen


def test_refuses_a_foreign_folder_and_replaces_a_previous_report(tmp_path, capsys):
    scen = _tiny(tmp_path)
    user = tmp_path / "mine"
    user.mkdir()
    (user / "thesis.tex").write_text("precious")
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(user), "--quiet")
    assert code == 2 and "was not written by ehservo reproduce" in err and err.count("\n") == 1
    assert [p.name for p in user.iterdir()] == ["thesis.tex"] and (user / "thesis.tex").read_text() == "precious"

    out = tmp_path / "rep"
    assert run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet")[0] == 0
    (out / "stale.txt").write_text("from an older report")
    assert run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet")[0] == 0
    assert (out / MARKER).is_file() and (out / "report.md").is_file() and not (out / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine", "rep", "tiny.toml"]


def test_failure_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch):
    import ehservo.study.output as rep

    scen = _tiny(tmp_path)
    out = tmp_path / "rep"
    assert run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet")[0] == 0
    before = (out / "report.md").read_text()

    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # a figure worker imports the drawer
    import failing_figures

    monkeypatch.setattr(rep, "draw_case", failing_figures.disk_full)
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet")
    assert code == 2 and "disk full" in err
    assert (out / "report.md").read_text() == before  # the previous report is intact
    fresh = tmp_path / "fresh"
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(fresh), "--quiet")
    assert code == 2 and not fresh.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep", "tiny.toml"]


# --------------------------------------------------------------------------- loader and metrics
def test_packaged_paper_designs_are_the_published_gains_and_the_fitted_surface():
    """dsvsc_paper: k = [-51, 1.38], l = [18.7, -51.4] on (e1 [m], e2 [m/s]) -> / Kf on the volt-scale state;
    smc_paper: surface roots omega_n = 128.8 rad/s, zeta = 0.31 (benchmarks/fit_smc_paper.py)."""
    from ehservo.control import DSVSC

    sc = load_scenarios()
    ctrls = resolve_controllers(sc, load_tuned(None))
    d = ctrls[("fig8b", "dsvsc_paper")][0]
    kf = sc.case("fig8b").plant.params.Kf
    np.testing.assert_allclose(d.k * kf, [-51.0, 1.38, 0.0], rtol=1e-12)
    np.testing.assert_allclose(d.l * kf, [18.7, -51.4, 0.0], rtol=1e-12)
    np.testing.assert_allclose(d.k, DSVSC.paper_preset().k, rtol=1e-12)
    s = ctrls[("fig8b", "smc_paper")][0]
    roots = np.roots([1.0, s.c2, s.c1])
    assert abs(roots[0]) == pytest.approx(128.8, rel=2e-3)
    assert -roots[0].real / abs(roots[0]) == pytest.approx(0.31, rel=1e-2)


def test_packaged_paper_study():
    sc = load_scenarios()
    assert [c.id for c in sc.cases] == ["fig8a", "fig8b", "fig8c", "fig8d", "fig8e", "fig8f",
                                        "fig8b_limited", "fig8d_limited",
                                        "g1_sine", "g1_step", "g2_sine", "g2_step", "g3_sine", "g3_step"]
    expected = {  # the paper's cases, typed from section 5 and Fig. 10 independently of paper.toml
        "fig8a": ("sine", 0.02, 0.4 * math.pi), "fig8b": ("step", 0.02, 1.0), "fig8c": ("sine", 0.03, 0.4 * math.pi),
        "fig8d": ("step", 0.03, 1.0), "fig8e": ("sine", 0.02, 0.2 * math.pi), "fig8f": ("step", 0.02, 2.0),
        "g1_sine": ("sine", 0.02, 0.4 * math.pi), "g1_step": ("step", 0.02, 2.0),
        "g2_sine": ("sine", 0.02, 0.2 * math.pi), "g2_step": ("step", 0.02, 3.5),
        "g3_sine": ("sine", 0.03, 0.4 * math.pi), "g3_step": ("step", 0.03, 2.0),
        "fig8b_limited": ("step", 0.02, 1.0), "fig8d_limited": ("step", 0.03, 1.0),
    }
    for c in sc.cases:
        kind, size, x = expected[c.id]
        assert c.kind == kind and c.duration == 10.0 and c.ts == 1e-3
        # the tuned controllers in the paper's roles, then the paper's own designs on every case (issue 21)
        assert c.controllers == ("smc", "dsvsc", "smc_paper", "dsvsc_paper")
        assert c.study == ("bench" if c.id.startswith("g") else "simulation")
        assert (c.plant.name == "bench") == (c.study == "bench")
        # the paper's simulation ran without an actuator limit; the limited steps are extra cases
        if c.study == "simulation":
            assert c.u_limit == (10.0 if c.id.endswith("_limited") else math.inf)
        else:
            assert c.u_limit is None and c.seeds == (0, 1, 2, 3, 4)
        if kind == "sine":
            assert c.reference.amplitude == pytest.approx(size) and c.reference.omega == pytest.approx(x)
        else:
            assert c.reference.final_value == pytest.approx(size) and c.reference.at == pytest.approx(x)
    p = sc.case("g3_step").paper
    assert p["dsvsc"]["rise_time_abs_s"] == pytest.approx(2.072) and p["smc"]["peak_time_abs_s"] == pytest.approx(2.091)
    assert p["smc"]["steady_state_value_m"] == pytest.approx(0.02986) and p["dsvsc"]["overshoot_pct"] == 2.85
    assert sc.case("fig8a").paper["smc"]["phase_lag_deg"] == pytest.approx(0.006)
    assert sc.case("g1_sine").paper["smc"]["phase_lag_deg"] == pytest.approx(-0.04)
    assert sc.case("fig8b").paper["smc"]["settling_time_abs_s"] == pytest.approx(1.1)
    assert [t.id for t in sc.tables] == ["fig8-numbers", "table3", "table4", "fig8-all"]


@settings(max_examples=40, deadline=None)
@given(value=st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False),
       unit=st.sampled_from([("mm", 1e-3), ("um", 1e-6), ("m", 1.0), ("cm", 1e-2)]))
def test_paper_values_with_units_become_si(value, unit):
    name, factor = unit
    text = (f'format = 1\n[[case]]\nid = "x"\nplant = "linear3"\nreference = "step:final=20mm"\n'
            f'[case.paper.smc]\nsteady_state_value = "{value!r}{name}"\n')
    sc = parse_scenarios(tomllib.loads(text), source="t")
    assert sc.case("x").paper["smc"]["steady_state_value_m"] == pytest.approx(value * factor, rel=1e-12, abs=1e-300)


def test_the_integrator_of_a_case_its_defaults_and_the_packaged_study():
    """[defaults] integrator reaches every case unless the case names its own; the packaged study
    runs its bench with RK4 x10 (the report's established numbers), the library default otherwise."""
    text = ('format = 1\n[defaults]\nintegrator = "rk4"\n[[case]]\nid = "a"\nplant = "bench"\n'
            'reference = "step:final=20mm"\n[[case]]\nid = "b"\nplant = "bench"\nreference = "step:final=20mm"\n'
            'integrator = "dp54"\n')
    sc = parse_scenarios(tomllib.loads(text), source="t")
    assert (sc.case("a").integrator, sc.case("b").integrator) == ("rk4", "dp54")
    plain = parse_scenarios(tomllib.loads('format = 1\n[[case]]\nid = "c"\nplant = "bench"\n'
                                          'reference = "step:final=20mm"\n'), source="t")
    assert plain.case("c").integrator is None  # the library's default (dp54)
    packaged = load_scenarios()
    assert {c.integrator for c in packaged.cases} == {"rk4"}
    assert {c.integrator for c in packaged.robust} == {"rk4"}


def test_sine_metrics_over_a_single_period_match_a_scipy_fit():
    """0.2 pi rad/s in 10 s is one period: the fit covers the whole record (scipy curve_fit here)."""
    from scipy.optimize import curve_fit

    from ehservo.control import PID
    from ehservo.sim.simulation import simulate

    text = ('format = 1\n[[case]]\nid = "e"\nplant = "linear3"\nreference = "sine:amp=20mm,omega=0.2pi"\n'
            'duration = "10s"\ncontrollers = ["pid"]\n')
    case = parse_scenarios(tomllib.loads(text), source="t").case("e")
    res = simulate(case.plant, PID(kp=5.0), case.reference, duration=10.0)
    got = run_metrics(res, case)
    w = 0.2 * math.pi
    window = res.t < 10.0
    (a, b, c), _ = curve_fit(lambda t, a, b, c: a * np.sin(w * t) + b * np.cos(w * t) + c,
                             res.t[window], res.y[window], p0=(0.02, 0.0, 0.0))
    assert got["amplitude_attenuation_pct"] == pytest.approx((math.hypot(a, b) - 0.02) / 0.02 * 100, rel=1e-6)
    assert got["phase_lag_deg"] == pytest.approx(-math.degrees(math.atan2(b, a)), rel=1e-6)
    assert got["amplitude_error_pct"] == pytest.approx(abs(got["amplitude_attenuation_pct"]))


def test_tuned_files_both_layouts(tmp_path):
    entry = load_tuned(DATA / "reproduce_tuned_smc.toml")["smc"]
    assert entry.gains["c1"] == 1234.0 and entry.tuning["seed"] == 3
    assert entry.tuning["command"].startswith("ehservo tune --controller smc")
    multi = tmp_path / "multi.toml"
    from ehservo.study.scenarios import write_tuned

    write_tuned({"smc": entry}, multi, header="test")
    again = load_tuned(multi)["smc"]
    assert dict(again.gains) == dict(entry.gains) and dict(again.tuning) == dict(entry.tuning)
    assert multi.read_text().startswith("# test\n")
    bad = tmp_path / "bad.toml"
    bad.write_text('[smc]\nkind = "nope"\n')
    with pytest.raises(ValueError, match=r"bad.toml: smc.kind: unknown controller"):
        load_tuned(bad)


def test_packaged_tuned_gains_build_valid_controllers():
    tuned = load_tuned(None)
    assert {"smc", "dsvsc"} <= set(tuned)
    for kind in ("smc", "dsvsc"):
        entry = tuned[kind]
        assert entry.tuning["command"].startswith(f"ehservo tune --controller {kind} ")
        assert isinstance(entry.tuning["seed"], int)
    ctrls = resolve_controllers(load_scenarios(), tuned)
    assert {k for _, k in ctrls} == {"smc", "dsvsc", "smc_paper", "dsvsc_paper"} and len(ctrls) == 14 * 4  # every case runs the four


def test_cases_option_and_unknown_case(tmp_path, capsys):
    out = tmp_path / "r"
    code, stdout, err = run_cli(capsys, "reproduce", "--scenarios", str(SMALL), "--cases", "step,step_late",
                                "--out", str(out), "--quiet")
    assert code == 0, err
    rep = json.loads((out / "report.json").read_text())
    assert [c["id"] for c in rep["cases"]] == ["step", "step_late"]
    assert [t["id"] for t in rep["tables"]][:1] == ["numbers"]  # the table keeps its remaining case
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(SMALL), "--cases", "nope",
                           "--out", str(tmp_path / "r2"))
    assert code == 2 and "--cases: unknown case(s) nope" in err and not (tmp_path / "r2").exists()


# --------------------------------------------------------------------------- --retune
def test_retune_reruns_the_recorded_command(tmp_path, capsys):
    scen = tmp_path / "s.toml"
    scen.write_text(f'format = 1\ntuned = "{DATA / "reproduce_tuned_smc.toml"}"\n[defaults]\n'
                    'controllers = ["smc"]\nduration = "1s"\n[[case]]\nid = "s"\nplant = "linear3"\n'
                    'reference = "step:final=20mm,at=0.2s"\n')
    out = tmp_path / "rep"
    code, stdout, err = run_cli(capsys, "reproduce", "--scenarios", str(scen), "--retune", "--out", str(out),
                                "--quiet")
    assert code == 0, err
    assert "retuning smc: ehservo tune --controller smc" in stdout
    for name in ("tuned.toml", "convergence.csv", "convergence.png"):
        assert (out / "tuning" / "smc" / name).is_file()
    # the same command run directly gives the same gains (seeded, reproducible)
    direct = tmp_path / "direct"
    command = load_tuned(DATA / "reproduce_tuned_smc.toml")["smc"].tuning["command"].split()[2:]
    assert run_cli(capsys, "tune", *command, "--out", str(direct), "--quiet")[0] == 0
    expected = load_tuned(direct / "tuned.toml")["smc"].gains
    used = load_tuned(out / "tuned.toml")["smc"].gains
    assert dict(used) == dict(expected) and used["c1"] != 1234.0
    rep = json.loads((out / "report.json").read_text())
    assert rep["tuned"].startswith("retuned now (smc)")
    assert rep["cases"][0]["runs"]["smc"]["gains"] == dict(expected)


def test_retune_needs_a_recorded_command(tmp_path, capsys):
    out = tmp_path / "rep"
    code, _, err = run_cli(capsys, "reproduce", "--scenarios", str(_tiny(tmp_path)), "--retune", "--out", str(out))
    assert code == 2 and "--retune: no recorded 'ehservo tune' command for 'pid'" in err and not out.exists()


def test_a_diverged_run_is_reported_not_hidden(tmp_path, capsys, monkeypatch):
    """A run whose state becomes non-finite is marked failed: no metrics, no claims, a warning."""
    import dataclasses

    import ehservo.sim.simulation as simulation

    real = simulation.simulate_batch

    def diverging(plant, controller, *args, **kwargs):
        batch = real(plant, controller, *args, **kwargs)
        if controller.name != "smc":
            return batch
        k = 300  # NaN from sample 300 on, as the loop writes them after a failure
        run = batch.runs[0]
        y, u = run.y.copy(), run.u.copy()
        y[k:] = np.nan
        u[k:] = np.nan
        run = dataclasses.replace(run, y=y, u=u, e=run.r - y)
        return dataclasses.replace(batch, y=y[None], u=u[None], failed=np.array([True]),
                                   fail_time=np.array([run.t[k]]), runs=(run,))

    monkeypatch.setattr(simulation, "simulate_batch", diverging)
    out = tmp_path / "rep"
    code, stdout, err = run_cli(capsys, "reproduce", "--scenarios", str(SMALL), "--cases", "step,step_late",
                                "--out", str(out), "--quiet")
    assert code == 0
    assert err.startswith("warning: 2 run(s) became non-finite: step/smc, step_late/smc")
    rep = strict_json(out / "report.json")
    run = rep["cases"][0]["runs"]["smc"]
    assert run["failed"] and run["fail_time_s"] == pytest.approx(0.3)
    assert all(v is None for v in run["metrics"].values())
    overshoot = next(c for c in rep["claims"] if c["id"] == "overshoot")
    assert overshoot["ours"]["verdict"] == "not checked"
    assert "smc (failed)" in (out / "report.md").read_text()


def test_the_documented_format_example_is_a_valid_scenario_file():
    doc = (Path(__file__).parents[1] / "docs" / "reproduce.md").read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.S).group(1)
    sc = parse_scenarios(tomllib.loads(block), source="docs/reproduce.md")
    case = sc.case("fig8a")
    assert case.paper["dsvsc"]["phase_lag_deg"] == pytest.approx(0.005) and case.gains["smc"]["eps"] == 50.0
    assert [t.id for t in sc.tables] == ["table3"] and sc.tables[0].metrics == (
        "amplitude_attenuation_pct", "phase_lag_deg")


# --------------------------------------------------------------------------- the regime of the shipped gains
def test_shipped_dsvsc_guarantee_on_every_step_case():
    """The 20 mm steps start inside the guaranteed ellipsoid, the 30 mm ones outside (issue 21: c_max from
    ub = u0/(1+mu), 27.4 mm); no clamping (linear), < 0.5 % (bench)."""
    from ehservo.sim.simulation import default_daq, default_estimator, simulate_batch
    from ehservo.study.regime import run_regime

    sc = load_scenarios()
    tuned = load_tuned(None)
    record = tuned["dsvsc"].tuning
    assert all(c["satisfied"] for c in record["constraints"]), record["constraints"]
    ctrls = resolve_controllers(sc, tuned)
    for case in (c for c in sc.cases if c.kind == "step"):
        ctrl = ctrls[(case.id, "dsvsc")][0]
        model = case.plant.params
        step = abs(case.reference.final_value - case.reference.initial)
        design = ctrl.design(model)
        x0 = np.array([model.Kf * step, 0.0, 0.0])  # the error state at the step, from rest
        inside = step <= 0.025
        assert (design.level(x0) <= 1.0) == inside and (ctrl.max_step(model) >= step) == inside
        batch = simulate_batch(case.plant, ctrl, case.reference, duration=case.duration, ts=case.ts,
                               estimator=default_estimator(case.plant), daq=default_daq(case.plant),
                               rng=case.seed, log=True, u_limit=case.u_limit)
        res = batch[0]
        clamp = float(np.mean(res.signals["clamped"]))
        if case.study == "simulation":
            assert clamp == 0.0, case.id
        else:
            assert clamp < 0.005, case.id
        regime = run_regime(ctrl, case, res, metrics={"clamp_share_pct": 100 * clamp})
        assert regime["level_max"] is not None and (regime["max_step_m"] >= step) == inside
        lo, hi = regime["hurwitz_p"]
        assert regime["p_bound"] == pytest.approx(ctrl.P) and hi < ctrl.P  # P reaches beyond the Hurwitz range


def test_shipped_smc_switching_dominates_the_bench_disturbance():
    from ehservo.model.registry import make_plant
    from ehservo.optimize.tuning.constraints import bench_disturbance
    from ehservo.optimize.tuning.problem import holdout_scenarios

    entry = load_tuned(None)["smc"]
    bound = bench_disturbance(make_plant("bench"), holdout_scenarios()).total_v
    model = make_plant("bench").params
    assert entry.gains["switching"] == "sign"  # the paper's law
    assert entry.gains["eps"] / model.b >= bound
    (con,) = entry.tuning["constraints"]
    assert con["name"] == "switching_bound" and con["satisfied"]
    assert con["limit_v"] == pytest.approx(bound)


def test_shipped_gains_are_tuned_out_of_sample():
    """The tuning scenarios are none of the paper's cases, over several noise seeds, none equal to a case's."""
    sc = load_scenarios()
    refs = {c.reference_text for c in sc.cases}
    seeds = {s for c in sc.cases for s in c.seeds}
    for kind in ("smc", "dsvsc"):
        record = load_tuned(None)[kind].tuning
        assert "--scenarios holdout" in record["command"]
        assert set(record["scenarios"]) == {"step 25 mm", "sine 25 mm 0.5pi rad/s"}
        assert len(record["noise_seeds"]) >= 3 and not set(record["noise_seeds"]) & seeds
        assert "on_bound" in record and isinstance(record["on_bound"], dict)
    assert not any("25mm" in r for r in refs)


# --------------------------------------------------------------------------- claims that can fail
_FLIP_FILE = """
format = 1
[defaults]
duration = "10s"
[[case]]
id = "s1"
plant = "linear3"
reference = "sine:amp=20mm,omega=0.4pi"
[[case]]
id = "s2"
plant = "linear3"
reference = "sine:amp=30mm,omega=0.4pi"
[[case]]
id = "s3"
plant = "linear3"
reference = "sine:amp=20mm,omega=0.2pi"
[[case]]
id = "t1"
plant = "linear3"
reference = "step:final=20mm,at=1s"
[[case]]
id = "t2"
plant = "linear3"
reference = "step:final=30mm,at=1s"
[[case]]
id = "b1"
plant = "bench"
reference = "sine:amp=20mm,omega=0.4pi"
[[case]]
id = "b2"
plant = "bench"
reference = "sine:amp=30mm,omega=0.4pi"
[[case]]
id = "b3"
plant = "bench"
reference = "sine:amp=20mm,omega=0.2pi"
[[case]]
id = "c1"
plant = "bench"
reference = "step:final=20mm,at=2s"
[[case]]
id = "c2"
plant = "bench"
reference = "step:final=20mm,at=3.5s"
[[case]]
id = "c3"
plant = "bench"
reference = "step:final=30mm,at=2s"
"""


def _flip_metrics(override=None):
    """Metrics for which every claim holds; ``override`` maps (case, label, key) to a changed value."""
    base = {}
    for cid in ("s1", "s2", "s3", "b1", "b2", "b3"):
        bench = cid.startswith("b")
        amp_err = {"1": 1.0, "2": 2.0, "3": 1.5}[cid[1]]  # grows with amplitude and as the frequency falls
        phase = {"1": 0.1, "2": 0.2, "3": 0.05}[cid[1]] if bench else 0.005
        for label, f in (("dsvsc", 1.0), ("smc", 2.0)):
            base[(cid, label)] = {"amplitude_error_pct": amp_err * f * (3 if bench else 1), "phase_lag_deg": phase,
                                  "iae": 1e-3 * f * (3 if bench else 1), "rmse_m": 1e-3 * f * (3 if bench else 1)}
    for cid in ("t1", "t2", "c1", "c2", "c3"):
        bench = cid.startswith("c")
        big = cid in ("t2", "c3")
        for label, f in (("dsvsc", 1.0), ("smc", 2.0)):
            base[(cid, label)] = {
                "overshoot_pct": (1.0 + big) * f, "steady_state_abs_error_m": (1e-4 + big * 1e-4) * f * (3 if bench else 1),
                "rise_time_s": 0.1, "settling_time_s": 0.2, "iae": 1e-3 * f, "rmse_m": 1e-3 * f * (3 if bench else 1),
                "output_steady_variation_m": 1e-4 * f ** 4}
    for key in list(base):
        if key[0].startswith(("b", "c")):
            smc = key[1] == "smc"
            base[key].update({"chattering_index": 0.5 if smc else 0.001, "steady_total_variation_v": 400.0 if smc
                              else 1.0, "control_total_variation_v": 1000.0 if smc else 50.0})
    for (cid, label, key), value in (override or {}).items():
        base[(cid, label)][key] = value
    return base


# claim -> a change of one number that flips its verdict to "partly" / "not supported"
_FLIPS = {
    "overshoot": {("t1", "dsvsc", "overshoot_pct"): 5.0},
    "chattering": {("c1", "smc", "steady_total_variation_v"): 1.0},
    "smooth": {("c1", "dsvsc", "output_steady_variation_m"): 1.0},
    "sine_amplitude": {("s2", "smc", "amplitude_error_pct"): 0.1},
    "sine_frequency": {("s3", "dsvsc", "amplitude_error_pct"): 0.1},
    "phase_unchanged_sim": {("s2", "dsvsc", "phase_lag_deg"): 0.01},
    "phase_grows_bench": {("b2", "smc", "phase_lag_deg"): 0.0},
    "step_amplitude": {("c3", "smc", "overshoot_pct"): 0.1},
    "step_time": {("c2", "dsvsc", "rise_time_s"): 0.2},
    "step_times_unchanged": {("c3", "dsvsc", "settling_time_s"): 0.3},
    "sim_vs_bench": {("b1", "smc", "rmse_m"): 1e-9},
    "tracking": {("t1", "dsvsc", "iae"): 1.0},
}


@pytest.mark.parametrize("claim_id", sorted(_FLIPS))
def test_every_claim_has_a_change_that_flips_its_verdict(claim_id):
    """Each claim holds on one set of numbers and fails when one of them changes (docs/reproduce.md)."""
    from ehservo.study.claims import CLAIMS, ClaimContext, switching_threshold

    sc = parse_scenarios(tomllib.loads(_FLIP_FILE), source="flip.toml")
    spec = next(c for c in CLAIMS if c.id == claim_id)
    ctx = ClaimContext(sc.cases, "smc", "dsvsc", sc.claims, switching_v=switching_threshold(sc.cases))

    def getter(metrics):
        return lambda case, label: metrics.get((case.id, label), {})

    good = spec.check(ctx, getter(_flip_metrics()), getter({}))
    bad = spec.check(ctx, getter(_flip_metrics(_FLIPS[claim_id])), getter({}))
    assert good.ours.verdict == "supported", [c.text for c in good.ours.comparisons if not c.holds]
    assert bad.ours.verdict in ("partly", "not supported")


def test_step_time_on_a_noise_free_lti_model_is_not_evidence():
    """fig8b vs fig8f are identical by construction: no comparison; with sensor noise they count."""
    from ehservo.study.claims import CLAIMS, ClaimContext

    text = ('format = 1\n[[case]]\nid = "a"\nplant = "linear3"\nreference = "step:final=20mm,at=1s"\n'
            '[[case]]\nid = "b"\nplant = "linear3"\nreference = "step:final=20mm,at=2s"\n')
    spec = next(c for c in CLAIMS if c.id == "step_time")
    metrics = {"rise_time_s": 0.1, "overshoot_pct": 1.0, "settling_time_s": 0.2, "steady_state_abs_error_m": 0.0}
    for extra, expected in (("", "not checked"), ('daq = { noise_rms = 0.001 }\n', "supported")):
        src = text.replace('at=1s"\n', 'at=1s"\n' + extra).replace('at=2s"\n', 'at=2s"\n' + extra)
        sc = parse_scenarios(tomllib.loads(src), source="t.toml")
        ctx = ClaimContext(sc.cases, "smc", "dsvsc", sc.claims)
        verdict = spec.check(ctx, lambda c, l: metrics, lambda c, l: {}).ours.verdict
        assert verdict == expected


def test_a_claim_on_noisy_cases_must_hold_for_every_seed():
    from ehservo.study.claims import Comparison, merge_seeds

    a = [Comparison("x 1.0", True, {}), Comparison("y", True, {})]
    b = [Comparison("x 2.0", False, {}), Comparison("y", True, {})]
    merged = merge_seeds([a, a, b])
    assert [c.holds for c in merged] == [False, True]
    assert "holds for 2/3 noise seeds" in merged[0].text and merged[1].text == "y"


def test_limited_and_unlimited_cases_are_not_paired():
    """A 20 mm step without limit and a 30 mm step with the 10 V limit differ in two things: no pair."""
    from ehservo.study.claims import _pairs

    text = ('format = 1\n[[case]]\nid = "a"\nplant = "linear3"\nreference = "step:final=20mm,at=1s"\n'
            'u_limit = "none"\n[[case]]\nid = "b"\nplant = "linear3"\nreference = "step:final=30mm,at=1s"\n'
            'u_limit = "10V"\n')
    sc = parse_scenarios(tomllib.loads(text), source="t.toml")
    assert _pairs(list(sc.cases), "final") == []
    same = parse_scenarios(tomllib.loads(text.replace('"10V"', '"none"')), source="t.toml")
    assert len(_pairs(list(same.cases), "final")) == 1
    with pytest.raises(ValueError, match=r"t.toml: case.a.u_limit: must be 'none' or a voltage"):
        parse_scenarios(tomllib.loads(text.replace('u_limit = "none"', "u_limit = 10")), source="t.toml")


def test_the_bench_selects_a_dsvsc_designed_for_it(tmp_path, capsys):
    """`ehservo simulate --plant bench --controller dsvsc` (no gains): the bench's default, no chattering."""
    from ehservo.control import DSVSC
    from ehservo.control.defaults import plant_defaults
    from ehservo.model.registry import make_plant

    gains = plant_defaults("bench", "dsvsc")
    assert gains and plant_defaults("linear3", "dsvsc") == {}
    ctrl = DSVSC(**gains)
    params = make_plant("bench").params
    assert ctrl.max_step(params) >= 0.027  # 27.4 mm with the level the law enforces (tuned to 30 mm with u0)
    out = tmp_path / "run"
    code, stdout, err = run_cli(capsys, "simulate", "--plant", "bench", "--controller", "dsvsc",
                                "--reference", "step:final=20mm,at=0.5s", "--duration", "3", "--out", str(out))
    assert code == 0, err
    run = json.loads((out / "run.json").read_text())
    assert run["controller"]["gains"]["k1"] == pytest.approx(gains["k1"])
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    rows = {name.split(" [")[0]: data[:, j] for j, name in enumerate(header)}
    du = np.abs(np.diff(rows["u"]))
    assert du.sum() < 500.0  # the class defaults: about 12,600 V over 3 s
    assert du[int(0.8 * du.size):].mean() < 0.0236  # below the switching bound of docs/smc.md
    assert np.mean(rows["clamped"]) < 0.005


def test_chattering_verdict_flips_with_a_boundary_layer_on_the_bench():
    """A scenario change, simulated: the shipped SMC with a tanh boundary layer no longer switches."""
    from ehservo.study.run import run_study

    text = ('format = 1\n[defaults]\nduration = "3s"\nseeds = [0, 1]\n[[case]]\nid = "b"\nplant = "bench"\n'
            'reference = "step:final=20mm,at=0.5s"\n')
    layer = text + '[controllers.smc]\nkind = "smc"\ngains = { switching = "tanh", phi = 1e5 }\n'
    verdicts = []
    for src in (text, layer):
        sc = parse_scenarios(tomllib.loads(src), source="t.toml")
        claims = {c.id: c for c in check_claims(run_study(sc))}
        verdicts.append(claims["chattering"].ours.verdict)
    assert verdicts == ["supported", "partly"] or verdicts == ["supported", "not supported"], verdicts
