"""Writing the report fast without changing it: the CSV text, the figure workers, atomicity.

* ``csv_text`` (``ehservo.sim.timeseries``) must give byte for byte what
  ``np.savetxt(fmt="%.12g", delimiter=",", comments="")`` writes, for any array;
* ``ehservo reproduce`` writes the same files with report workers (``--jobs``,
  figures and CSVs) as without, and twice the same;
* a failing or dying worker, or a failure in the main process while workers draw,
  ends the command with one line and exit 2, leaves no folder and no process.
"""

from __future__ import annotations

import io
import multiprocessing
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ehservo.cli import main
from ehservo.sim.timeseries import csv_text, read_timeseries_csv
from ehservo.study.workers import ReportWorkers, report_workers

#: values %.12g treats specially: signed zeros and infinities, NaN, subnormals, the range ends,
#: integers (exact and beyond 2**53), the %g switch points (1e-5 / 1e-4, 1e11 / 1e12) and ties
_SPECIAL = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -5e-324, 2.2250738585072014e-308,
            1.7976931348623157e308, -1.7976931348623157e308, 1.0, -1.0, 3.0, 1e15, 2.0**53 + 2, 1e22,
            1e-5, 9.99999999999e-5, 1e-4, 0.0001000000000005, 99999999999.5, 999999999999.5, 1e12,
            123456789012.5, 0.5, 1.5, 2.5, 0.125, 1e-300, 123456789012345678.0]


def _savetxt(data: np.ndarray, header: str = "") -> str:
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.12g", delimiter=",", header=header, comments="")
    return buf.getvalue()


_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                    st.sampled_from(_SPECIAL),
                    st.integers(-10**18, 10**18).map(float),
                    st.floats(min_value=-1e6, max_value=1e6).map(lambda v: round(v, 3)))


@settings(max_examples=300, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=12),
                  elements=_floats),
       st.sampled_from(["", "t [s],y [m]", "a"]))
def test_csv_text_is_what_savetxt_writes(data, header):
    assert csv_text(data, header) == _savetxt(data, header)


@settings(max_examples=50, deadline=None)
@given(hnp.arrays(st.sampled_from([np.int64, np.int32, np.bool_, np.float32, np.uint8]),
                  hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=6)))
def test_csv_text_other_dtypes(data):
    assert csv_text(data, "h") == _savetxt(data, "h")


def test_csv_text_long_arrays_cross_blocks():
    """More rows than one formatting block (the block size is an implementation detail)."""
    rng = np.random.default_rng(7)
    data = rng.standard_normal((10_001, 5)) * np.logspace(-12, 12, 5)
    data[::97, 1] = np.nan
    data[::89, 2] = -0.0
    data[5000:5003, 3] = [np.inf, -np.inf, 5e-324]
    assert csv_text(data, "a,b,c,d,e") == _savetxt(data, "a,b,c,d,e")


def test_csv_text_falls_back_for_other_shapes():
    one = np.array([1.5, np.nan])
    assert csv_text(one) == _savetxt(one)
    cplx = np.array([[1 + 2j, -0.5j]])
    assert csv_text(cplx) == _savetxt(cplx)


def test_written_timeseries_reads_back(tmp_path):
    from ehservo.sim.timeseries import write_timeseries_csv

    class Result:
        columns = {"t": np.array([0.0, 0.001]), "y": np.array([1e-7, -0.0]), "u": np.array([np.nan, 10.0])}
        config = {"controller": {"kind": "smc"}, "plant": {"kind": "linear3"}}

    path = write_timeseries_csv(Result(), tmp_path / "timeseries.csv")
    assert path.read_bytes() == _savetxt(np.column_stack(list(Result.columns.values())),
                                         "t [s],y [m],u [V]").encode()
    cols, units = read_timeseries_csv(path)
    assert units == {"t": "s", "y": "m", "u": "V"}
    np.testing.assert_array_equal(cols["u"], Result.columns["u"])


# --------------------------------------------------------------------------- figure workers
def _run_cli(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _scenarios(tmp_path: Path) -> Path:
    """Two short cases (a step and a sine), two controllers: four figures, four CSVs."""
    scen = tmp_path / "cases.toml"
    scen.write_text('format = 1\ntuned = "none"\n[defaults]\ncontrollers = ["pid", "smc"]\n'
                    '[claims]\ndsvsc = "pid"\n'
                    '[[case]]\nid = "step"\nplant = "linear3"\nreference = "step:final=20mm,at=0.1s"\n'
                    'duration = "0.5s"\n'
                    '[[case]]\nid = "sine"\nplant = "linear3"\nreference = "sine:amp=20mm,omega=4pi"\n'
                    'duration = "1s"\n')
    return scen


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a report, with what changes from run to run (time, folder, duration) blanked."""
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        data = path.read_bytes()
        if path.suffix in (".md", ".html", ".json") or path.name.startswith("."):
            text = data.decode().replace(str(root), "OUT")
            text = re.sub(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", "DATE", text)
            text = re.sub(r'("elapsed_s": )[0-9.e+-]+', r"\1T", text)
            text = re.sub(r"simulated in [0-9.]+ s", "simulated in T s", text)
            data = text.encode()
        out[path.relative_to(root).as_posix()] = data
    return out


def test_workers_write_the_same_files(tmp_path, capsys):
    scen = _scenarios(tmp_path)
    reports = {}
    for name, jobs in (("serial", "0"), ("one", "1"), ("two", "2"), ("two-again", "2")):
        out = tmp_path / name
        code, _, err = _run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet",
                                "--jobs", jobs)
        assert code == 0, err
        reports[name] = _files(out)
    assert len([k for k in reports["serial"] if k.endswith(".png")]) == 3  # two cases and their overview
    for name in ("one", "two", "two-again"):
        assert reports[name].keys() == reports["serial"].keys()
        for rel, data in reports["serial"].items():
            assert reports[name][rel] == data, f"{name}: {rel} differs"
    assert multiprocessing.active_children() == []


def test_the_workers_alone_write_the_same_files(tmp_path, capsys, monkeypatch):
    """Every CSV and figure written by a worker (this process takes no task back), as without workers."""
    import ehservo.study.output as rep

    scen = _scenarios(tmp_path)
    code, _, err = _run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(tmp_path / "serial"),
                            "--quiet", "--jobs", "0")
    assert code == 0, err
    handed = []
    submit = ReportWorkers.submit

    def counted(self, key, fn, args, **kw):
        handed.append(key)
        return submit(self, key, fn, args, **kw)

    monkeypatch.setattr(ReportWorkers, "take", lambda self: None)
    monkeypatch.setattr(ReportWorkers, "submit", counted)
    idle = ReportWorkers.idle
    monkeypatch.setattr(ReportWorkers, "idle", lambda self: idle(self) + 100)  # always a worker waiting
    monkeypatch.setattr(rep, "write_timeseries_csv", None)  # this process must not write a CSV
    code, _, err = _run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(tmp_path / "workers"),
                            "--quiet", "--jobs", "1")
    assert code == 0, err
    serial, workers = _files(tmp_path / "serial"), _files(tmp_path / "workers")
    csvs = sorted(k for k in serial if k.endswith("timeseries.csv"))
    assert csvs and sorted(k for k in handed if k.endswith(".csv")) == csvs
    assert workers.keys() == serial.keys()
    for rel, data in serial.items():
        assert workers[rel] == data, f"{rel} differs"
    assert multiprocessing.active_children() == []


def test_a_worker_failing_to_write_a_csv_fails_the_command_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    import ehservo.study.output as rep

    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    import failing_figures

    scen = _scenarios(tmp_path)
    monkeypatch.setattr(rep, "write_csv", failing_figures.disk_full)
    monkeypatch.setattr(ReportWorkers, "take", lambda self: None)
    idle = ReportWorkers.idle
    monkeypatch.setattr(ReportWorkers, "idle", lambda self: idle(self) + 100)  # the CSVs go to the worker
    code, _, err = _run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(tmp_path / "rep"),
                            "--quiet", "--jobs", "1")
    assert code == 2 and err.startswith("error: runs/") and "disk full" in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.toml"]
    assert multiprocessing.active_children() == []


@pytest.mark.parametrize("jobs", ["1", "2"])
@pytest.mark.parametrize("drawer, message", [("disk_full", "disk full (simulated)"),
                                             ("worker_dies", "worker process stopped unexpectedly")])
def test_a_failing_worker_fails_the_command_and_leaves_nothing(tmp_path, capsys, monkeypatch, jobs, drawer,
                                                              message):
    import ehservo.study.output as rep

    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # the workers import the drawer by name
    import failing_figures

    scen = _scenarios(tmp_path)
    monkeypatch.setattr(rep, "draw_case", getattr(failing_figures, drawer))
    # this process takes no task from the workers' queue: the workers draw (and fail) every figure
    monkeypatch.setattr(ReportWorkers, "take", lambda self: None)
    out = tmp_path / "rep"
    code, _, err = _run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet",
                            "--jobs", jobs)
    assert code == 2 and message in err and err.startswith("error: figures") and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.toml"]  # no report, no partial folder
    assert multiprocessing.active_children() == []


def test_a_failure_here_while_workers_draw_leaves_nothing(tmp_path, capsys, monkeypatch):
    import ehservo.study.output as rep

    def full(study, root, extra):  # the CSVs go to the workers; the inputs are written here
        raise OSError(28, "No space left on device", str(root / "scenarios.toml"))

    scen = _scenarios(tmp_path)
    monkeypatch.setattr(rep, "_write_inputs", full)
    out = tmp_path / "rep"
    code, _, err = _run_cli(capsys, "reproduce", "--scenarios", str(scen), "--out", str(out), "--quiet",
                            "--jobs", "1")
    assert code == 2 and "No space left on device" in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.toml"]
    assert multiprocessing.active_children() == []


def test_report_workers_are_stopped_when_the_block_fails(monkeypatch):
    """A task still running when the block fails does not keep the block (or a process) waiting."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    import failing_figures

    with pytest.raises(KeyError):
        with report_workers(1) as pool:
            pool.submit("sleeps", failing_figures.sleeps, ())
            raise KeyError("stop")
    assert multiprocessing.active_children() == []
    with report_workers(0) as pool:
        assert pool is None


def test_a_reused_canvas_draws_the_same_png_as_a_new_figure(tmp_path):
    """Figures of alternating layouts and kinds drawn on reused canvases, byte for byte as new ones."""
    from ehservo.study.figures import case_figure, draw_case, draw_overview, overview_figure
    from ehservo.study.run import run_study
    from ehservo.study.scenarios import load_scenarios

    scen = _scenarios(tmp_path)
    scen.write_text(scen.read_text() + '[[case]]\nid = "pid_only"\nplant = "linear3"\ncontrollers = ["pid"]\n'
                                       'reference = "step:final=10mm,at=0.2s,initial=5mm"\nduration = "0.4s"\n')
    study = run_study(load_scenarios(scen))
    tasks = []
    for case in study.scenarios.cases:
        data = case_figure(case, [study.run(case.id, label) for label in case.controllers])
        tasks.append((case.id, draw_case, data))
    tasks.append(("overview", draw_overview, (overview_figure(study.scenarios.cases, study),)))
    order = [0, 2, 1, 3, 0, 2, 1, 3]  # step, pid-only (2 rows), sine, overview, and again
    from ehservo.study.figures import warm_up

    reuse: dict = {}
    warm_up(reuse)  # a worker's canvases made before any figure (case: 3 rows; overviews of 8, 6)
    assert set(reuse) == {("case", 3), ("overview", 4, 2), ("overview", 3, 2)}
    for n, i in enumerate(order):
        name, fn, data = tasks[i]
        extra = ("title",) if fn is draw_overview else ()
        fresh, reused = tmp_path / f"{name}-new.png", tmp_path / f"{name}-{n}.png"
        fn(*data, fresh, *extra)
        fn(*data, reused, *extra, reuse=reuse)
        assert reused.read_bytes() == fresh.read_bytes(), f"{name} (drawing {n + 1})"
    assert len(reuse) == 5  # the three made ahead, the pid-only case's (2 rows), this overview's (2 x 2)


def test_an_idle_worker_says_so_once_per_idle_spell(tmp_path):
    """A worker announces that it found the queue empty once until its next task; results skip it."""
    import time

    from ehservo.study.workers import write_csv

    def wait_idle(pool) -> int:
        seen, deadline = 0, time.monotonic() + 120
        while not seen and time.monotonic() < deadline:
            seen = pool.idle()
            time.sleep(0.02)
        return seen

    with report_workers(1) as pool:
        assert wait_idle(pool) == 1
        time.sleep(0.3)
        assert pool.idle() == 0  # still the same idle spell
        pool.submit("a.csv", write_csv, (np.eye(2), "x,y", tmp_path / "a.csv"))
        assert wait_idle(pool) == 1  # idle again after the task (its result is kept for results())
        assert list(pool.results({"a.csv"})) == [("a.csv", None)]
    assert (tmp_path / "a.csv").read_text() == "x,y\n1,0\n0,1\n"
    assert multiprocessing.active_children() == []


def test_a_documents_images_are_read_when_the_html_is_rendered(tmp_path):
    """The Markdown is complete before the figure exists (the report writes it while the workers
    draw); the HTML embeds the bytes the file holds when it is rendered."""
    import base64

    from ehservo.study.document import Document

    doc = Document(tmp_path)
    doc.para("before")
    doc.image("figures/a.png", "a <caption>")
    assert doc.render_md() == "before\n\n![a <caption>](figures/a.png)\n"
    (tmp_path / "figures").mkdir()
    png = b"\x89PNG drawn later"
    (tmp_path / "figures" / "a.png").write_bytes(png)
    page = doc.render_html("t")
    assert (f'<p>before</p>\n<figure><img alt="a &lt;caption&gt;" src="data:image/png;base64,'
            f'{base64.b64encode(png).decode()}"><figcaption>a &lt;caption&gt;</figcaption></figure>') in page


def test_a_worker_loads_the_csv_kernel_at_its_start(monkeypatch):
    """A worker is idle while the parent imports the simulation: it loads the compiled CSV
    kernel then, not with the first CSV it is handed (that held up the first figure by ~1 s)."""
    import gc
    import signal

    import ehservo.core.lifeline as lifeline
    import ehservo.study.figures as figures
    import ehservo.study.workers as workers

    calls = []
    monkeypatch.setattr(signal, "signal", lambda *a: None)
    monkeypatch.setattr(lifeline, "die_with_parent", lambda pid: None)
    monkeypatch.setattr(gc, "freeze", lambda: None)
    monkeypatch.setattr(figures, "warm_up", lambda reuse: calls.append("figures"))
    monkeypatch.setattr(workers, "warm_csv", lambda: calls.append("csv"))
    workers._worker_start({})
    assert calls == ["figures", "csv"]


def test_warm_csv_compiles_or_loads_the_kernel_the_csvs_use():
    import subprocess
    import sys

    code = ("from ehservo.study.workers import warm_csv; from ehservo.sim import gtext; "
            "before = len(gtext._table_text.signatures); warm_csv(); "
            "print(before, len(gtext._table_text.signatures), gtext.g12_table(__import__('numpy').array([[0.1, 2.0]])))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[:2] == ["0", "1"] and out[2] == "0.1,2"
