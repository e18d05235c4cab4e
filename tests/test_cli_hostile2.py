"""Issue 24, the second hostile round: no data loss, no lost work, no hang, no silent ignore.

* ``TABLE``: inputs, exit status and the start of stderr's first line (as in
  ``test_cli_hardening.py``): budgets, checks made before the work, clear messages;
* ``excite``'s file output follows the atomic-output rule (``core/atomic.py``), with a real
  concurrent pair of processes;
* RBD-FAST at every sample size from 39 to 61, and a failing sensitivity step keeps the study;
* SIGTERM at random moments during tune, identify, robustness and reproduce (subprocesses):
  no folder, no process, no stale partial folder left; children die with a killed parent.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from ehservo.cli import main
from ehservo.core.atomic import MARKER, file_mark, remove_stale

DATA = Path(__file__).parent / "data"
SMALL = DATA / "reproduce_small.toml"
EXE = [sys.executable, "-m", "ehservo.cli"]


def cli(*args: str) -> tuple[int, str, str]:
    """Run ``ehservo ARGS`` in-process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    lines = [ln for ln in err.getvalue().splitlines() if not ln.startswith("compiling ")]
    return code, out.getvalue(), "\n".join(lines)


def _write(path: Path, text: str, encoding: str = "utf-8") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding=encoding)
    return path


def _run_json(tmp: Path, **changes) -> Path:
    """A run.json of a short run, with some keys changed."""
    out = tmp / "base"
    if not out.exists():
        code, _, err = cli("simulate", "--duration", "1", "--out", str(out))
        assert code == 0, err
    data = json.loads((out / "run.json").read_text())
    data.update(changes)
    path = tmp / f"run-{len(list(tmp.glob('run-*.json')))}.json"
    path.write_text(json.dumps(data))
    return path


_EXCITE = ["excite", "--kind", "chirp", "--amp", "5mm", "--band", "0.5..5Hz", "--duration", "2s"]
_VARY = ["--vary", "mt=20..60kg"]
_LONG = "o" * 250  # a valid file name (255 bytes at most); the partial sibling's name must fit too

# (args, exit status, start of the first stderr line); a callable is given the test's folder;
# without --out the test adds one in its folder
TABLE = [
    # item 4 / deliverable 2: budgets, refused with the number and the limit before anything runs
    (["simulate", "--plant", "bench", "--substeps", "100000000"], 2,
     "error: Invalid value for '--substeps': 100000000 is not in the range 1<=x<=10000"),
    (["simulate", "--config", lambda t: _run_json(t, integrator="rk4", tol=None, substeps=100000000)], 2,
     "error: pid on linear3 (--config {tmp}/run-0.json): substeps: 100,000,000 RK4 sub-steps per period is above "
     "the limit of 10,000"),
    (["identify", "--data", "x.csv", "--free", "mt", "--agents", "100000000"], 2,
     "error: Invalid value for '--agents': 100000000 is not in the range 2<=x<=10000"),
    (["tune", "--controller", "smc", "--agents", "100000000"], 2,
     "error: Invalid value for '--agents': 100000000 is not in the range 1<=x<=10000"),
    (["tune", "--controller", "smc", "--iterations", "10000000"], 2,
     "error: Invalid value for '--iterations': 10000000 is not in the range 1<=x<=100000"),
    (["robustness", *_VARY, "--duration", "1e5"], 2,
     "error: duration 100000 s at ts 0.001 s is 100,000,001 samples x 250 runs: about"),
    (["robustness", *_VARY, "--duration", "1e5", "--chunk-size", "1"], 2,  # as simulate refuses it
     "error: duration 100000 s at ts 0.001 s is 100,000,001 samples: about"),
    (["reproduce", "--jobs", "1000"], 2, "error: Invalid value for '--jobs': 1000 is not in the range 0<=x<="),
    (["robustness", *_VARY, "--workers", "1000"], 2,
     "error: Invalid value for '--workers': 1000 is not in the range 1<=x<="),
    (["tune", "--controller", "smc", "--workers", "1000"], 2,
     "error: Invalid value for '--workers': 1000 is not in the range 1<=x<="),
    (["robustness", *_VARY, "--samples", "1000000000"], 2,
     "error: Invalid value for '--samples': 1000000000 is not in the range 1<=x<=1000000"),
    (["robustness", *_VARY, "--samples", "1e9"], 2, "error: Invalid value for '--samples': '1e9' is not a valid integer"),
    (["excite", "--kind", "chirp", "--amp", "5mm", "--band", "0.5..5Hz", "--duration", "1e9s"], 2,
     "error: duration 1e+09 s at ts 0.001 s is 1,000,000,000,001 samples: about"),
    # item 6: checked before the work
    (["robustness", *_VARY, "--rank-metric", "bogus"], 2,
     "error: --rank-metric: 'bogus' is not a metric of this study; known: rise_time_s"),
    (["tune", "--controller", "smc", "--out", "/proc/x/y"], 2, "error: --out: /proc/x/y: cannot create anything in /proc"),
    (["tune", "--controller", "smc", "--out", "/proc/y"], 2, "error: --out: /proc/y: cannot create anything in /proc"),
    (["excite", *_EXCITE[1:], "--out", "/proc/c.csv"], 2, "error: --out: /proc/c.csv: cannot create anything in /proc"),
    # item 8: output paths
    (["simulate", "--out", lambda t: _write(t / "afile", "x") / "sub"], 2,
     "error: --out: {tmp}/afile/sub: {tmp}/afile is a file, not a folder"),
    (["simulate", "--duration", "1.5", "--out", lambda t: t / _LONG], 0, ""),
    (["excite", *_EXCITE[1:], "--out", ""], 2, "error: --out: must name a file (got '')"),
    (["excite", *_EXCITE[1:], "--out", lambda t: f"{t}/"], 2, "error: --out: {tmp}/ is a folder; name a file"),
    (["excite", *_EXCITE[1:], "--out", lambda t: _write(t / "afile", "x") / "cmd.csv"], 2,
     "error: --out: {tmp}/afile/cmd.csv: {tmp}/afile is a file, not a folder"),
    (["excite", *_EXCITE[1:], "--out", lambda t: _write(t / "mine.csv", "t,r\n0,0\n")], 2,
     "error: --out: {tmp}/mine.csv exists and was not written by ehservo excite"),
    (["excite", *_EXCITE[1:], "--out", lambda t: t / "a" / "b" / "cmd.csv"], 0, ""),
    # item 3: wrong results
    (["reproduce", "--scenarios", lambda t: _write(t / "neg.toml", SMALL.read_text().replace(
        "[[case]]\n", "[[case]]\nseed = -1\n", 1))], 2, "error: {tmp}/neg.toml: case."),
    (["simulate", "--reference", "sine:amp=5mm,omega=2000Hz"], 2,
     "error: --reference: the sine of 2000 Hz lies at or above the Nyquist frequency 500 Hz of ts = 0.001 s"),
    (["simulate", "--reference", "sine:amp=5mm,omega=100Hz", "--ts", "5ms"], 2,
     "error: --reference: the sine of 100 Hz lies at or above the Nyquist frequency 100 Hz of ts = 0.005 s"),
    (["robustness", *_VARY, "--reference", "sine:amp=5mm,omega=2000Hz"], 2,
     "error: --reference: the sine of 2000 Hz lies at or above the Nyquist frequency 500 Hz"),
    (["identify", "--plant", "linear3", "--free", "mt", "--data", lambda t: _record(t / "zero.csv", u=0.0, y=0.0)], 2,
     "error: {tmp}/zero.csv, column y: constant (0 m over 400 samples): the record holds no information"),
    (["identify", "--plant", "linear3", "--free", "mt", "--data", lambda t: _record(t / "cy.csv", u=None, y=0.01)], 2,
     "error: {tmp}/cy.csv, column y: constant (0.01 m over 400 samples)"),
    (["identify", "--plant", "linear3", "--free", "mt", "--data", lambda t: _record(t / "cu.csv", u=1.0, y=None)], 2,
     "error: {tmp}/cu.csv, column u: constant (1 V over 400 samples) and no varying reference r"),
    # item 7: silently ignored
    (["simulate", "--duration", "1.5", "--params", lambda t: _write(t / "s.toml", "[plant]\nstroke = 100\n")], 0,
     "warning: plant: stroke = 100 m is 1e+03 times Table 1 (0.1 m): check its unit"),
    (["simulate", "--duration", "1.5", "--params", lambda t: _write(t / "a.toml", "[plant]\nAp = 1.0\n")], 0,
     "warning: plant: Ap = 1 m^2 is 1e+03 times Table 1 (0.001 m^2): check its unit"),
    (["simulate", "--duration", "1.5", "--params", lambda t: _write(t / "m.toml", "[plant]\nmt = 25000\n")], 0,
     "warning: plant: mt = 25000 kg is 1e+03 times Table 1 (25 kg): check its unit"),
    (["simulate", "--duration", "1.5", "--params",
      lambda t: _write(t / "u.toml", '[plant]\nmt = 30.0\n[uncertainty]\nmt = "20..40kg"\n')], 0,
     "warning: --params: {tmp}/u.toml [uncertainty] is ignored by simulate"),
    (["tune", "--controller", "smc", "--robust-stat", "p95"], 2,
     "error: --robust-stat: only for robust tuning; give --vary"),
    (["tune", "--controller", "smc", "--robust-samples", "8", "--robust-seed", "2"], 2,
     "error: --robust-samples/--robust-seed: only for robust tuning; give --vary"),
    (["tune", "--controller", "smc", "--noise-seeds", ""], 2, "error: --noise-seeds: empty;"),
    (["excite", *_EXCITE[1:], "--sines", "100000"], 2,
     "error: Invalid value for '--sines': 100000 is not in the range 1<=x<=10000"),
    (["excite", "--kind", "multisine", "--amp", "5mm", "--band", "0.5..20Hz", "--duration", "8s", "--sines", "1000"],
     2, "error: excite: sines: 1000 sines do not fit in 0.5..20 Hz over 8 s: at most 157 lines"),
    (["excite", "--kind", "chirp", "--amp", "5mm", "--band", "0.001..0.002Hz", "--duration", "1s"], 2,
     "error: excite: band: 0.001..0.002 Hz lies below the resolution 1/duration = 1 Hz of a 1 s record"),
    # item 8: messages that leak internals or mislead
    (["simulate", "--duration", "1.5", "--params", lambda t: _write(t / "bom.toml", "[plant]\nmt = 30.0\n",
                                                                     encoding="utf-8-sig")], 0, ""),
    (["simulate", "--duration", "2", "--reference", lambda t: "file:" + str(_write(
        t / "bom.csv", "t [s],r [m]\n" + "".join(f"{k * 0.25},0.01\n" for k in range(9)), encoding="utf-8-sig"))],
     0, ""),
    (["simulate", "--params", lambda t: _write(t / "e.toml", '[estimator]\nkind = "observer"\noptions = { foo = 1 }\n')],
     2, "error: {tmp}/e.toml [estimator]: estimator observer: unknown option(s) 'foo'; known: order"),
    (["robustness", *_VARY, "--scheduler", "inproc://x"], 2,
     "error: --scheduler: scheduler: inproc://x is a scheduler inside another process"),
    (["robustness", *_VARY, "--scheduler", "tcp://host"], 2, "error: --scheduler: scheduler: must be SCHEME://HOST:PORT"),
    (["tune", "--controller", "pid", "--gains", "kp=1,ki=0,kd=0"], 2,
     "error: --gains: kd, ki, kp fix every tuned gain of pid (kp, ki, kd); nothing is left to tune"),
    (["simulate", "--config", lambda t: _run_json(t, daq="garbage")], 2, "error: {tmp}/run-0.json daq: must be a table of"),
]


def _record(path: Path, *, u: float | None, y: float | None, n: int = 400) -> Path:
    """A rig record with constant ``u`` and/or ``y`` (``None``: a varying column)."""
    t = np.arange(n) * 1e-3
    uu = np.full(n, u) if u is not None else np.sin(2 * np.pi * 5 * t)
    yy = np.full(n, y) if y is not None else 0.01 * np.sin(2 * np.pi * 5 * t)
    lines = ["t [s],u [V],y [m]"] + [f"{a:.6g},{b:.6g},{c:.6g}" for a, b, c in zip(t, uu, yy)]
    return _write(path, "\n".join(lines) + "\n")


@pytest.mark.parametrize("args, status, first", TABLE, ids=[f"{i:02d}-{t[0][0]}" for i, t in enumerate(TABLE)])
def test_hostile_table(tmp_path, monkeypatch, args, status, first):
    monkeypatch.chdir(tmp_path)
    words = [str(a(tmp_path)) if callable(a) else a for a in args]
    if "--out" not in words:
        words += ["--out", str(tmp_path / "out")]
    before = sorted(p.name for p in tmp_path.iterdir())
    started = time.perf_counter()
    code, _, err = cli(*words)
    lines = err.splitlines()
    assert code == status, err
    assert "Traceback" not in err
    if status == 2:
        assert len(lines) == 1, err
        assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written on a refusal
    expected = first.format(tmp=tmp_path)
    if expected:
        assert lines and lines[0].startswith(expected), err
    else:
        assert lines == [], err
    if status == 0:  # no partial or probe folder left beside the output
        leftovers = [p.name for p in tmp_path.rglob(".*") if ".partial-" in p.name or ".ehservo-probe-" in p.name]
        assert leftovers == []
    del started


# ---------------------------------------------------------------- item 1: excite's output file
def test_excite_replaces_only_its_own_file_and_its_mark_is_read_by_simulate(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cmd.csv"
    code, _, err = cli(*_EXCITE, "--out", str(out))
    assert code == 0, err
    first = out.read_text().splitlines()[0]
    assert first.startswith(file_mark("ehservo excite") + ": chirp 0.5..5 Hz")
    data = np.loadtxt(out, delimiter=",", skiprows=2)  # mark and header
    code, _, err = cli(*_EXCITE[:-1], "3s", "--out", str(out))  # its own file: replaced
    assert code == 0, err
    assert np.loadtxt(out, delimiter=",", skiprows=2).shape[0] == 3001 != data.shape[0]
    # the file runs as a reference: the mark line is skipped by the reader
    code, _, err = cli("simulate", "--reference", f"file:{out}", "--duration", "3", "--out", str(tmp_path / "run"))
    assert code == 0, err
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["reference"]["kind"] == "file"
    # a user's file of the same name is refused and left as it was
    user = _write(tmp_path / "user.csv", "t [s],r [m]\n0,0\n")
    code, _, err = cli(*_EXCITE, "--out", str(user))
    assert code == 2 and user.read_text() == "t [s],r [m]\n0,0\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmd.csv", "run", "user.csv"]


def test_two_concurrent_excites_into_one_file_both_succeed(tmp_path):
    """Each builds its own partial file and moves it into place: the last wins, neither fails."""
    out = tmp_path / "cmd.csv"
    amps = {"4mm": 0.004, "6mm": 0.006}
    for round_ in range(3):
        procs = [subprocess.Popen(EXE + ["excite", "--kind", "multisine", "--amp", amp, "--band", "0.5..5Hz",
                                         "--duration", "4s", "--out", str(out)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for amp in amps]
        for proc in procs:
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, (round_, err)
        values = np.loadtxt(out, delimiter=",", skiprows=2)
        peak = np.max(np.abs(values[:, 1]))
        assert any(np.isclose(peak, a, rtol=1e-6) for a in amps.values()), peak  # one run's whole file
        assert [p.name for p in tmp_path.iterdir()] == ["cmd.csv"]


# ---------------------------------------------------------------- item 2: RBD-FAST sample sizes
class _HereExecutor:
    """Runs a study's tasks in this process, in order."""

    numba_threads = None
    info = None

    def map_unordered(self, fn, jobs):
        for i, job in enumerate(jobs):
            yield i, fn(job)


def _study(samples: int, **kw):
    from ehservo.control import PID
    from ehservo.model.linear import Linear3Plant
    from ehservo.model.parameters import SystemParameters
    from ehservo.robust.study import StudySpec, run_study
    from ehservo.robust.uncertainty import parse_vary
    from ehservo.sim.signals import Step

    spec = StudySpec(plant=Linear3Plant(), controller=PID(kp=3.0), reference=Step(0.02, at=0.1),
                     space=parse_vary("mt=15..60kg,beta_e=±40%", SystemParameters()), samples=samples,
                     duration=0.6, chunk_size=64, **kw)
    return run_study(spec, _HereExecutor())


def test_salib_rbd_fast_divides_by_zero_at_40_samples_with_m_10():
    """The cause, in SALib itself: the bootstrap halves of 40 values hold 20 = 2 M values."""
    from SALib.analyze import rbd_fast

    rng = np.random.default_rng(3)
    X = rng.random((40, 2))
    y = X[:, 0] + 0.1 * X[:, 1]
    problem = {"num_vars": 2, "names": ["a", "b"], "bounds": [[0, 1], [0, 1]]}
    with pytest.raises(ZeroDivisionError):
        rbd_fast.analyze(problem, X, y, M=10, num_resamples=5, seed=1)
    rbd_fast.analyze(problem, X, y, M=9, num_resamples=5, seed=1)  # 2 M = 18 < 20: fine


def test_sensitivity_at_every_sample_size_from_39_to_61():
    from ehservo.robust.report import sensitivity

    for n in range(39, 62):
        result = _study(n)
        sens = sensitivity(result)
        m = sens["M_used"]["iae"]
        assert 2 * m < n // 2 and (m == 10 or 2 * (m + 1) >= n // 2), (n, m)  # the largest valid M <= 10
        s1 = sens["indices"]["iae"]
        assert set(s1) == {"mt", "beta_e"} and all(np.isfinite(v) for v in s1.values()), (n, s1)


def test_a_failing_sensitivity_step_is_a_warning_and_the_study_is_written(tmp_path, monkeypatch, capsys):
    from ehservo.robust import report

    result = _study(24)

    def broken(*_a, **_k):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr("SALib.analyze.rbd_fast.analyze", broken)
    sens = report.sensitivity(result)
    assert sens["indices"] == {} and sens["skipped"]["iae"] == "RBD-FAST failed: ZeroDivisionError: float division by zero"
    monkeypatch.setattr(report, "sensitivity", broken)
    summary = report.write_study(result, tmp_path / "R")
    err = capsys.readouterr().err
    assert err.startswith("warning: sensitivity: not computed (ZeroDivisionError: float division by zero)")
    assert (tmp_path / "R" / "samples.parquet").is_file() and (tmp_path / "R" / "summary.json").is_file()
    assert summary["sensitivity"]["note"].startswith("not computed")


def test_robustness_with_40_samples_writes_its_study(tmp_path):
    code, out, err = cli("robustness", *_VARY, "--samples", "40", "--duration", "1.5", "--workers", "1", "--quiet",
                         "--out", str(tmp_path / "R"))
    assert code == 0, err
    summary = json.loads((tmp_path / "R" / "summary.json").read_text())
    assert summary["sensitivity"]["M_used"]["iae"] == 9


# ---------------------------------------------------------------- item 5: SIGTERM, stale partials, children
def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_partials_of_dead_processes_are_removed_and_live_ones_kept(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    dead, alive = _dead_pid(), os.getppid()
    stale = [tmp_path / f".out.partial-{dead}-abc", tmp_path / f".out.old-{dead}-def"]
    live = tmp_path / f".out.partial-{alive}-ghi"
    other = tmp_path / f".other.partial-{dead}-jkl"  # another output's: not this run's business
    for folder in (*stale, live, other):
        folder.mkdir()
        (folder / "x").write_text("1")
    code, _, err = cli("simulate", "--duration", "0.5", "--out", str(tmp_path / "out"))
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out", live.name, other.name])
    assert remove_stale(tmp_path / "other") == [other] and not other.exists()


def test_a_killed_runs_partial_folder_is_removed_by_the_next_run(tmp_path):
    """SIGKILL (nothing in the process runs) leaves the partial folder; the next run removes it."""
    out = tmp_path / "out"
    writer = textwrap.dedent(f"""
        import time
        from ehservo.core.atomic import atomic_output
        with atomic_output({str(out)!r}, generator="ehservo simulate") as tmp:
            (tmp / "timeseries.csv").write_text("t [s]\\n0\\n")
            print("writing", flush=True)
            time.sleep(600)  # a run writing its files, killed here
        """)
    proc = subprocess.Popen([sys.executable, "-c", writer], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    proc.kill()
    proc.wait()
    left = list(tmp_path.glob(".out.partial-*"))
    assert [p.name.split("-")[1] for p in left] == [str(proc.pid)]  # its owner's PID in the name
    code, _, err = cli("simulate", "--duration", "0.5", "--out", str(out))
    assert code == 0, err
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


_PARENT = {
    "report": textwrap.dedent("""
        import os, sys, time
        from ehservo.study.workers import report_workers
        with report_workers(2) as pool:
            print(" ".join(str(p.pid) for p in pool._procs), flush=True)
            time.sleep(600)
        """),
    "dask": textwrap.dedent("""
        import os, sys, time, psutil
        from ehservo.robust.executor import DaskExecutor
        with DaskExecutor(workers=2, warm=False) as ex:
            kids = [p.pid for p in psutil.Process().children(recursive=True)]
            print(" ".join(map(str, kids)), flush=True)
            time.sleep(600)
        """),
}


def _gone(pids: list[int], within: float) -> list[int]:
    deadline = time.monotonic() + within
    while True:
        alive = [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


@pytest.mark.parametrize("kind", sorted(_PARENT))
def test_worker_processes_die_with_a_killed_parent(kind):
    proc = subprocess.Popen([sys.executable, "-c", _PARENT[kind]], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    line = proc.stdout.readline()
    pids = [int(w) for w in line.split()]
    assert pids, proc.stderr.read() if proc.poll() is not None else "no child reported"
    assert _gone(pids, 0.5) == pids  # they are running
    proc.kill()  # SIGKILL: the parent runs no clean-up at all
    proc.wait()
    assert _gone(pids, 10.0) == [], f"{kind} workers outlived their killed parent"


def _identify_record(tmp: Path) -> Path:
    src = tmp / "rec"
    if not src.exists():
        code, _, err = cli("simulate", "--duration", "3", "--gains", "kp=4", "--out", str(src))
        assert code == 0, err
    return src / "timeseries.csv"


# command -> arguments of run k (the study sizes are small: the runs take seconds)
_TERM_RUNS = {
    "tune": lambda t, k: ["tune", "--controller", "pid", "--agents", "3", "--iterations", "3", "--duration", "2",
                          "--seed", str(k), "--quiet"],
    "identify": lambda t, k: ["identify", "--data", str(_identify_record(t)), "--plant", "linear3", "--free", "mt",
                              "--controller", "pid", "--gains", "kp=4", "--agents", "4", "--iterations", "2",
                              "--max-evals", "5", "--seed", str(k), "--quiet"],
    "robustness": lambda t, k: ["robustness", *_VARY, "--samples", "60", "--duration", "1.5", "--workers", "1",
                                "--seed", str(k + 1), "--quiet"],
    "reproduce": lambda t, k: ["reproduce", "--scenarios", str(SMALL), "--quiet", "--jobs", "1"],
}


def _descendants(pid: int) -> list[int]:
    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


@pytest.mark.parametrize("command", sorted(_TERM_RUNS))
def test_sigterm_at_random_moments_leaves_no_folder_no_process_no_partial(tmp_path, command):
    args = _TERM_RUNS[command]
    work = tmp_path / "work"
    work.mkdir()
    args(tmp_path, 0)  # the identify record, outside the output's folder
    out = work / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    started = time.perf_counter()  # one full run (it also warms the compiled-code cache)
    full = subprocess.run(EXE + args(tmp_path, 0) + ["--out", str(out)], capture_output=True, text=True, env=env,
                          timeout=900)
    assert full.returncode == 0, full.stderr
    length = time.perf_counter() - started
    assert (out / (MARKER if command != "reproduce" else ".ehservo-report")).is_file()
    import shutil

    shutil.rmtree(out)
    rng = np.random.default_rng(24)
    terminated = 0
    for k, moment in enumerate(rng.uniform(0.2, 0.9 * length, size=2), start=1):
        proc = subprocess.Popen(EXE + args(tmp_path, k) + ["--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
        time.sleep(moment)
        children = _descendants(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=600)
        # 143: terminated and said so in one line; 0: finished first; -SIGTERM: during the
        # interpreter's own start-up, before ehservo's handler (nothing written then)
        assert proc.returncode in (0, 143, -signal.SIGTERM), err
        assert "Traceback" not in err and "leaked" not in err and "resource_tracker" not in err, err
        assert _gone(children, 10.0) == [], f"children left after SIGTERM at {moment:.2f} s"
        if proc.returncode == 143:
            terminated += 1
            assert err.splitlines()[-1] == "error: terminated", err
            assert [p.name for p in work.iterdir()] == [], f"leftovers after SIGTERM at {moment:.2f} s"
        else:
            assert [p.name for p in work.iterdir()] in ([], ["out"]), sorted(p.name for p in work.iterdir())
        if out.exists():
            shutil.rmtree(out)
    assert terminated >= 1, "no run was terminated: the test did not test anything"
    # (a partial folder left by a killed run is removed by the next run:
    # test_a_killed_runs_partial_folder_is_removed_by_the_next_run)


# ---------------------------------------------------------------- deliverable 4: units in parameter files
def test_units_in_parameter_files_give_the_same_plant_as_si_numbers(tmp_path):
    from ehservo.sim.config import read_params_file

    with_units = _write(tmp_path / "u.toml", '[plant]\nmt = "30kg"\nPs = "5MPa"\nbeta_e = "0.7 GPa"\nstroke = "100mm"\n'
                                              'Ap = "0.001 m^2"\n[bench]\ncoulomb_force = "0.2kN"\n'
                                              'static_force = "260N"\nstribeck_velocity = 0.01\n')
    si = _write(tmp_path / "si.toml", "[plant]\nmt = 30.0\nPs = 5e6\nbeta_e = 7e8\nstroke = 0.1\nAp = 0.001\n"
                                      "[bench]\ncoulomb_force = 200.0\nstatic_force = 260.0\nstribeck_velocity = 0.01\n")
    a, b = read_params_file(with_units), read_params_file(si)
    assert a["params"] == b["params"] and a["bench"] == b["bench"]
    assert (a["params"].mt, a["params"].Ps, a["bench"].coulomb_force) == (30.0, 5e6, 200.0)


@pytest.mark.parametrize("text, message", [
    ('mt = "30"', "mt: '30' has no unit; write e.g. 25kg (or a bare number, in kg)"),
    ('mt = "30MPa"', "mt: unknown mass unit 'MPa'"),
    ('Ap = "1mm^2"', "Ap: write '1mm^2' as a number in m^2 (SI)"),
    ('xi_sv = "0.7 V"', "xi_sv: write '0.7 V' as a number in no unit (SI)"),
])
def test_a_unit_that_does_not_fit_the_field_is_refused(tmp_path, text, message):
    path = _write(tmp_path / "p.toml", f"[plant]\n{text}\n")
    code, _, err = cli("simulate", "--params", str(path), "--out", str(tmp_path / "o"))
    assert code == 2 and err.startswith(f"error: {path} [plant]: {message}"), err


@pytest.mark.parametrize("plant", ["linear3", "bench"])
def test_params_template_lists_every_field_and_parses_back_to_the_defaults(tmp_path, plant):
    import dataclasses
    import tomllib

    from ehservo.model.bench import BenchPlant
    from ehservo.model.parameters import SystemParameters
    from ehservo.sim.config import read_params_file

    code, out, err = cli("params", *(["--plant", plant] if plant != "linear3" else []))
    assert code == 0 and err == "", err
    path = _write(tmp_path / "t.toml", out)
    data = tomllib.loads(out)
    assert set(data["plant"]) == {f.name for f in dataclasses.fields(SystemParameters)}
    back = read_params_file(path)
    assert back["params"] == SystemParameters()
    lines = out.splitlines()
    for name in data["plant"]:  # every field has its comment line: meaning [unit], valid range
        above = lines[lines.index(next(ln for ln in lines if ln.startswith(f"{name} = "))) - 1]
        assert above.startswith("# ") and "valid" in above and "[" in above, above
    if plant == "bench":
        assert set(data["bench"]) == {f.name for f in dataclasses.fields(type(BenchPlant().bench))}
        assert back["bench"] == BenchPlant().bench
    else:
        assert "bench" not in data


def test_units_of_the_field_table_agree_with_the_robustness_units():
    from ehservo.model.fields import BENCH_UNITS, PLANT_UNITS
    from ehservo.robust.uncertainty import FIELD_UNITS

    assert {**PLANT_UNITS, **BENCH_UNITS} == {name: unit for name, (_, unit) in FIELD_UNITS.items()}


# ---------------------------------------------------------------- deliverable 6: to_pandas
def test_results_to_pandas_hold_the_same_numbers():
    from ehservo.control import PID
    from ehservo.model.linear import Linear3Plant
    from ehservo.sim.signals import Step
    from ehservo.sim.simulation import simulate, simulate_batch

    res = simulate(Linear3Plant(), PID(kp=4.0), Step(0.02, at=0.1), duration=0.5)
    frame = res.to_pandas()
    assert list(frame.columns) == list(res.columns)
    assert np.array_equal(frame["y"].to_numpy(), res.y) and np.array_equal(frame["t"].to_numpy(), res.t)
    assert frame.attrs["units"]["y"] == "m" and frame.attrs["units"]["u"] == "V"
    batch = simulate_batch(Linear3Plant(), [PID(kp=k) for k in (2.0, 5.0)], Step(0.02, at=0.1), duration=0.5)
    long = batch.to_pandas()
    n = batch.t.size
    assert len(long) == 2 * n and long["run"].tolist() == [0] * n + [1] * n
    assert np.array_equal(long.loc[long["run"] == 1, "y"].to_numpy(), batch.y[1])
    assert np.allclose(long["e"].to_numpy(), long["r"].to_numpy() - long["y"].to_numpy())
    study = _study(12)
    table = study.to_pandas()
    assert len(table) == 12 and np.array_equal(table["mt"].to_numpy(), study.design.values[:, 0])
    assert np.array_equal(table["iae"].to_numpy(), study.columns["iae"], equal_nan=True)


def test_to_pandas_without_pandas_names_the_extra(monkeypatch):
    from ehservo.core.frames import require_pandas

    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ImportError, match=r"SimulationResult.to_pandas\(\) needs pandas.*pip install 'ehservo\[pandas\]'"):
        require_pandas("SimulationResult")


# ---------------------------------------------------------------- hypothesis over the six commands
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

#: command -> (required arguments, optional valid options, invalid options); a callable is given the
#: test's folder. Each example adds some valid options and at least one invalid one (last: click
#: keeps the last value of an option), so every example must be refused in one line, before work.
_FUZZ = {
    "simulate": ([], {"--plant": ["linear3", "bench"], "--controller": ["pid", "smc"], "--duration": ["1", "0.5s"],
                      "--ts": ["1ms", "2ms"], "--seed": ["3"], "--reference": ["step:final=10mm,at=0.2s"]},
                 {"--duration": ["-1", "1e9", "ten", "nan"], "--ts": ["0", "1e-12"], "--substeps": ["0", "100000000"],
                  "--reference": ["sine:amp=5mm,omega=2000Hz", ""], "--out": [""], "--gains": ["kp=5,,ki=1"],
                  "--plant": ["linear9"], "--seed": ["-1"]}),
    "tune": (["--controller", "pid"], {"--agents": ["2"], "--iterations": ["1"], "--duration": ["2"], "--seed": ["1"],
                                       "--method": ["gwo", "random"]},
             {"--agents": ["0", "100000000"], "--iterations": ["0"], "--duration": ["0.5"],
              "--noise-seeds": ["", "1,1", "a"], "--robust-stat": ["p95"], "--workers": ["1000"],
              "--out": ["/proc/x/y", ""], "--controller": ["lqr"]}),
    "identify": (["--plant", "linear3", "--free", "mt", "--controller", "pid", "--gains", "kp=4",
                  "--data", lambda t: _record(t / "ok.csv", u=None, y=None)],
                 {"--agents": ["2"], "--iterations": ["1"], "--max-evals": ["2"], "--seed": ["2"]},
                 {"--data": [lambda t: _record(t / "zero.csv", u=0.0, y=0.0), lambda t: t / "missing.csv"],
                  "--agents": ["1", "100000000"], "--max-evals": ["0"], "--plant": ["linear9"]}),
    "robustness": (["--vary", "mt=20..60kg"], {"--samples": ["20"], "--duration": ["1"], "--workers": ["1"],
                                               "--seed": ["2"], "--design": ["lhs"]},
                   {"--samples": ["0", "1000000000"], "--workers": ["1000"], "--rank-metric": ["bogus"],
                    "--scheduler": ["inproc://x"], "--duration": ["1e5"], "--out": [""],
                    "--reference": ["sine:amp=5mm,omega=2000Hz"]}),
    "reproduce": (["--quiet"], {"--scenarios": [str(SMALL)]},
                  {"--jobs": ["1000"], "--cases": [","], "--out": [""],
                   "--scenarios": [lambda t: _write(t / "neg.toml", SMALL.read_text().replace(
                       "[[case]]\n", "[[case]]\nseed = -1\n", 1))]}),
    "excite": (["--kind", "chirp", "--amp", "5mm", "--band", "0.5..5Hz", "--duration", "2s"],
               {"--kind": ["chirp", "multisine", "prbs"], "--seed": ["3"], "--ts": ["1ms"]},
               {"--sines": ["100000", "0"], "--band": ["0.001..0.002Hz", "5..1Hz"], "--duration": ["1e9s"],
                "--amp": ["5", "500mm"], "--out": ["", lambda t: _write(t / "afile", "x") / "cmd.csv"]}),
}


@st.composite
def _command_line(draw):
    command = draw(st.sampled_from(sorted(_FUZZ)))
    base, valid, invalid = _FUZZ[command]
    words = [command, *base]
    for option in draw(st.lists(st.sampled_from(sorted(valid)), max_size=3, unique=True)):
        words += [option, draw(st.sampled_from(valid[option]))]
    for option in draw(st.lists(st.sampled_from(sorted(invalid)), min_size=1, max_size=2, unique=True)):
        words += [option, draw(st.sampled_from(invalid[option]))]
    return words


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(_command_line())
def test_every_command_refuses_bad_options_in_one_line_before_any_work(tmp_path_factory, words):
    tmp = tmp_path_factory.mktemp("fuzz")
    args = [str(w(tmp)) if callable(w) else w for w in words]
    if "--out" not in args:
        args += ["--out", str(tmp / ("out.csv" if args[0] == "excite" else "out"))]
    before = sorted(p.name for p in tmp.iterdir())
    code, _, err = cli(*args)
    assert "Traceback" not in err, (args, err)
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("error: "), (args, err)
    assert sorted(p.name for p in tmp.iterdir()) == before, args  # nothing written, nothing started


# --------------------------------------------------------------------------- simulate's early size check
def test_the_early_size_tables_match_the_classes():
    """cli/_common's state and signal counts (read before numba loads) are the classes' own."""
    from ehservo.cli._common import CONTROLLER_SIGNALS, PLANT_STATES
    from ehservo.control import CONTROLLERS
    from ehservo.model.registry import PLANTS

    assert PLANT_STATES == {name: len(cls.state_names) for name, cls in PLANTS.items()}
    assert CONTROLLER_SIGNALS == {name: len(cls.signal_names) for name, cls in CONTROLLERS.items()}


@pytest.mark.parametrize("controller", ["pid", "dsvsc"])
def test_simulate_counts_the_bench_states_before_numba(controller, tmp_path, monkeypatch):
    """A bench run (7 states, P_supply included) one byte over the memory limit is refused by the
    check made before the plant is built; at the limit it runs (the early check counted 6 states
    and 4 signals: too few for the DSVSC, too many for the PID)."""
    import ehservo.cli.simulate as sim_cli
    from ehservo.control import CONTROLLERS
    from ehservo.core.budget import estimate_run_size

    need = estimate_run_size(0.5, 1e-3, states=7, signals=len(CONTROLLERS[controller].signal_names)).memory_bytes
    args = ["simulate", "--plant", "bench", "--controller", controller, "--duration", "0.5"]

    def not_reached(*_a, **_k):
        raise AssertionError("the early check let the run through")

    with monkeypatch.context() as m:
        m.setenv("EHSERVO_MEMORY_LIMIT", str(need - 1))
        m.setattr(sim_cli, "_build_spec", not_reached)
        code, _, err = cli(*args, "--out", str(tmp_path / "over"))
    assert code == 2 and "above the limit" in err, err
    assert not (tmp_path / "over").exists()
    monkeypatch.setenv("EHSERVO_MEMORY_LIMIT", str(need))
    code, _, err = cli(*args, "--out", str(tmp_path / "at"))
    assert code == 0, err
    assert (tmp_path / "at" / "run.json").is_file()
