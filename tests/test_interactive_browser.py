"""The interactive HTML reports in a real browser: Debian's chromium driven by pytest-playwright.

Each test produces its page with a real (small) run of the command, in-process, then opens it
from file:// with every other request aborted and recorded, and checks: no request was
attempted, no console error, the expected number of plotly figures, the text a real mouse
hover on a trace shows (the units; for robustness the replay command, which is then run and
must reproduce the sample's metric), and a screenshot that is not blank. The browser is
launched by tests/conftest.py (``browser_type_launch_args``: /usr/bin/chromium, headless,
no network services). One test per page, each with its own folders: xdist-safe.
"""

from __future__ import annotations

import io
import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from test_cli_hardening import cli as run_cli

SMALL = Path(__file__).parent / "data" / "reproduce_small.toml"


def cli(*args: str) -> None:
    """``ehservo ARGS`` in-process (the hostile tests' runner); fails the test on a non-zero exit."""
    code, _, err = run_cli(*args)
    assert code == 0, err


class Opened:
    """A page opened offline: the requests it attempted beyond file:// and its console errors."""

    def __init__(self, page, path: Path) -> None:
        self.page, self.requests, self.errors = page, [], []

        def route(r):
            if r.request.url.startswith("file://"):
                r.continue_()
            else:
                self.requests.append(r.request.url)
                r.abort()

        page.route("**/*", route)
        page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: self.errors.append(str(e)))
        page.set_viewport_size({"width": 1200, "height": 900})
        page.goto(path.resolve().as_uri())
        page.wait_for_function("window.Plotly !== undefined && document.querySelectorAll('.js-plotly-plot')"
                               ".length > 0 && Array.from(document.querySelectorAll('.js-plotly-plot'))"
                               ".every(g => g._fullLayout !== undefined)")

    def figures(self) -> int:
        return self.page.evaluate("document.querySelectorAll('.js-plotly-plot').length")

    def hover(self, div: str, curve: int, point: int) -> list[str]:
        """Move the mouse onto point ``point`` of trace ``curve`` of figure ``div``; the hover label's lines."""
        self.page.locator(f"#{div}").scroll_into_view_if_needed()
        x, y = self.page.evaluate(_POINT_XY, [div, curve, point])
        self.page.mouse.move(x, y)
        sel = f"#{div} .hoverlayer .hovertext"
        self.page.wait_for_selector(sel)
        return self.page.evaluate(
            "s => Array.from(document.querySelector(s).querySelectorAll('text.nums tspan.line, text.nums'))"
            ".filter(e => e.tagName === 'tspan' || e.querySelector('tspan.line') === null)"
            ".map(e => e.textContent)", sel)

    def not_blank(self, div: str) -> None:
        from PIL import Image

        png = self.page.locator(f"#{div}").screenshot()
        img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
        assert img.shape[0] > 200 and img.shape[1] > 400
        assert img.std() > 8.0, f"{div}: the screenshot is blank (grey-level std {img.std():.2f})"
        assert np.unique(img).size > 20, f"{div}: the screenshot has hardly any shades"

    def clean(self) -> None:
        assert self.requests == [], f"the page tried the network: {self.requests}"
        assert self.errors == [], f"console errors: {self.errors}"


# the viewport position of a data point: the axes' data -> pixel maps plus the plot area's offsets
_POINT_XY = """([div, curve, k]) => {
  const gd = document.getElementById(div);
  const tr = gd._fullData[curve];
  const ax = (id, letter) => gd._fullLayout[letter + 'axis' + id.slice(1)];
  const xa = ax(tr.xaxis, 'x'), ya = ax(tr.yaxis, 'y');
  const box = gd.getBoundingClientRect();
  return [box.left + xa._offset + xa.l2p(tr.x[k]), box.top + ya._offset + ya.l2p(tr.y[k])];
}"""


def test_reproduce_report_in_the_browser(tmp_path, page):
    out = tmp_path / "R"
    cli("reproduce", "--scenarios", str(SMALL), "--cases", "step,b_step", "--out", str(out), "--quiet")
    html = (out / "report.html").read_text()
    # plotly.js once, then one script per figure; no script, style sheet or font from elsewhere
    assert html.count("<script") == 1 + 2 and not re.search(r"<(script|link)\b[^>]*\b(src|href)=", html)
    opened = Opened(page, out / "report.html")
    assert opened.figures() == 2  # one per case
    lines = opened.hover("case-step", 1, 400)  # trace 1: the first controller's position (after the step)
    from ehservo.sim.timeseries import read_timeseries_csv

    cols, units = read_timeseries_csv(out / "runs" / "step" / "smc" / "timeseries.csv")
    assert units["y"] == "m" and len(lines) == 2, lines
    t_hover = float(re.fullmatch(r"t = ([0-9.e+-]+) s", lines[0]).group(1))
    y_hover = float(re.fullmatch(r"smc: (-?[0-9.e+-]+) mm", lines[1]).group(1))
    i = int(np.argmin(np.abs(cols["t"] - t_hover)))
    assert abs(cols["t"][i] - t_hover) < 1e-6 and t_hover > 0.5  # a sample of the run, after the step at 0.5 s
    assert y_hover == pytest.approx(cols["y"][i] * 1e3, rel=1e-4)  # the CSV's value in mm, to 5 digits
    lines = opened.hover("case-step", 5, 550)  # the command panel (reference, 2 positions, 2 errors, then u)
    assert any(re.fullmatch(r"smc: -?[0-9.e+-]+ V", ln) for ln in lines), lines
    opened.not_blank("case-step")
    opened.clean()


class InProcess:
    """The executor interface of ``ehservo.robust.study.run_study``, running the chunks here (no cluster to
    start: the study's runs and outputs are those of ``ehservo robustness``, in seconds)."""

    numba_threads = None
    info = None

    @staticmethod
    def map_unordered(fn, jobs):
        return ((i, fn(job)) for i, job in enumerate(jobs))


def test_robustness_report_in_the_browser(tmp_path, page, monkeypatch):
    import pyarrow.parquet as pq

    from ehservo.control import PID
    from ehservo.model.linear import Linear3Plant
    from ehservo.model.parameters import SystemParameters
    from ehservo.robust.report import write_study
    from ehservo.robust.study import StudySpec, run_study
    from ehservo.robust.uncertainty import parse_vary
    from ehservo.sim.signals import Step

    spec = StudySpec(plant=Linear3Plant(), controller=PID(kp=4.0), reference=Step(0.01, at=0.1),
                     space=parse_vary("mt=20..60kg,Bp=±30%", SystemParameters()), samples=24, duration=0.6,
                     chunk_size=8, seed=3)
    monkeypatch.chdir(tmp_path)  # the replay command names the folder as it was given: relative here
    write_study(run_study(spec, InProcess()), "S", rank_metric="iae", worst=3)
    table = pq.read_table(tmp_path / "S" / "samples.parquet").to_pydict()
    opened = Opened(page, tmp_path / "S" / "report.html")
    assert opened.figures() == 2  # the samples' scatter and the metrics' histograms
    worst = int(np.argmax(table["iae"]))
    shown = sorted(int(p.stem.split("-")[1]) for p in (tmp_path / "S" / "replay").iterdir())
    assert shown == list(range(24))
    lines = opened.hover("samples", 0, worst)
    assert lines[0] == f"sample {worst}: iae = {table['iae'][worst] * 1e3:.6g} mm s", lines
    assert f"mt = {table['mt'][worst]:.6g} kg" in lines and f"Bp = {table['Bp'][worst]:.6g} N s/m" in lines
    command = lines[-1]
    assert command == f"ehservo simulate --config S/replay/sample-{worst}.json"
    # the command in the hover runs and reproduces that sample's metric
    argv = shlex.split(command)
    cli(*argv[1:], "--out", "replayed")
    assert json.loads((tmp_path / "replayed" / "metrics.json").read_text())["iae"] == table["iae"][worst]
    # a click puts the command where it can be copied
    opened.page.mouse.down()
    opened.page.mouse.up()
    opened.page.wait_for_function("document.getElementById('replay').textContent.startsWith('ehservo')")
    assert opened.page.text_content("#replay") == command
    opened.not_blank("samples")
    opened.clean()


def test_identify_fit_in_the_browser(tmp_path, page):
    rec = tmp_path / "rec"
    cli("simulate", "--duration", "1", "--gains", "kp=4", "--reference", "step:final=10mm,at=0.1s",
        "--out", str(rec))
    out = tmp_path / "I"
    cli("identify", "--data", str(rec / "timeseries.csv"), "--plant", "linear3", "--free", "mt",
        "--controller", "pid", "--gains", "kp=4", "--agents", "4", "--iterations", "2", "--max-evals", "5",
        "--seed", "1", "--quiet", "--out", str(out))
    opened = Opened(page, out / "fit.html")
    assert opened.figures() == 1
    lines = opened.hover("fit", 2, 150)  # trace 2: the residual of y
    assert any(re.fullmatch(r"residual: -?[0-9.e+-]+ mm", ln) for ln in lines), lines
    lines = opened.hover("fit", 0, 150)
    assert any(re.fullmatch(r"(measured|simulated): -?[0-9.e+-]+ mm", ln) for ln in lines), lines
    opened.not_blank("fit")
    opened.clean()
