"""Issue 14: every bad input is one line, no output folder is left mixed, first contact says what it does.

* ``test_bad_input_table``: the table of inputs, expected exit status and first line of stderr;
* ``test_simulate_random_options``: hypothesis drives ``simulate`` with random option strings;
* ``test_sigint_leaves_folder_untouched_or_complete``: Ctrl-C at random moments, as subprocesses.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ehservo.cli import main
from ehservo.cli._common import CONTROLLER_NAMES, ESTIMATOR_NAMES, PLANT_NAMES
from ehservo.core.atomic import MARKER, atomic_output
from ehservo.core.budget import RunTooLarge, check_run_size, estimate_run_size

DATA = Path(__file__).parent / "data"
SMALL = DATA / "reproduce_small.toml"


def cli(*args: str) -> tuple[int, str, str]:
    """Run ``ehservo ARGS`` in-process: (exit status, stdout, stderr without progress lines)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    lines = [ln for ln in err.getvalue().splitlines() if not ln.startswith("compiling the simulation loop")]
    return code, out.getvalue(), "\n".join(lines)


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


def _scenario_file(tmp: Path, old: str, new: str) -> Path:
    path = tmp / "scen.toml"
    path.write_text(SMALL.read_text().replace(old, new, 1))
    return path


#: a scenario file whose plant the DSVSC cannot be designed on (an error raised inside the run)
_LIGHT_CASE = ('format = 1\ntuned = "none"\n[defaults]\ncontrollers = ["dsvsc"]\n[controllers.dsvsc]\n'
               'kind = "dsvsc"\n[claims]\nsmc = "dsvsc"\n[[case]]\nid = "s"\n'
               'plant = { kind = "linear3", parameters = { mt = 1e-300 } }\n'
               'reference = "step:final=20mm,at=0.1s"\nduration = "0.5s"\n')

# (args builder, exit status, start of the first stderr line); {tmp} is the test's folder
TABLE = [
    # broken features
    (["simulate", "--ts", "10ms", "--duration", "1.5"], 0, ""),
    # memory: refused with the number and the limit
    (["simulate", "--duration", "1e5"], 2, "error: duration 100000 s at ts 0.001 s is 100,000,001 samples: about"),
    (["simulate", "--ts", "1e-9"], 2, "error: duration 10 s at ts 1e-09 s is 10,000,000,001 samples: about"),
    (["simulate", "--config", lambda t: _run_json(t, duration_s=1e6)], 2,
     "error: duration 1e+06 s at ts 0.001 s is 1,000,000,001 samples: about"),
    (["reproduce", "--scenarios", lambda t: _scenario_file(t, 'duration = "3s"', 'duration = "100000s"')], 2,
     "error: duration 100000 s at ts 0.001 s is 100,000,001 samples: about"),
    (["tune", "--controller", "smc", "--agents", "10000", "--duration", "1e4"], 2,
     "error: duration 10000 s at ts 0.001 s is 10,000,001 samples x 10000 runs: about"),
    # tracebacks before
    (["simulate", "--config", lambda t: _run_json(t, seed="zero")], 2, "error: {run}: seed: must be null or an integer"),
    (["simulate", "--config", lambda t: _run_json(t, seed=-1)], 2, "error: {run}: seed: must be null or an integer"),
    (["simulate", "--config", lambda t: _run_json(t, duration_s="10s")], 2,
     "error: {run}: duration_s: must be a finite number of seconds (got '10s')"),
    (["simulate", "--config", lambda t: _run_json(t, load_n=float("nan"))], 2,
     "error: {run}: load_n: must be null, a finite number"),
    # silently ignored or meaningless input
    (["simulate", "--load", "500N", "--duration", "1"], 2, "error: --load: the linear3 plant has no load input"),
    (["simulate", "--reference", ""], 2, "error: --reference: reference '': kind: unknown reference kind"),
    (["simulate", "--gains", "kp=5,,ki=1"], 2, "error: --gains: empty item in 'kp=5,,ki=1'"),
    (["reproduce", "--cases", ","], 2, "error: --cases: no case ids in ','"),
    (["simulate", "--reference", "step:final=20mm,at=5s", "--duration", "2"], 0,
     "warning: --reference: the step at 5 s comes at or after the end of the run (2 s)"),
    (["tune", "--controller", "smc", "--duration", "0.5"], 2,
     "error: --duration: 0.5 s ends before the step of the 'step 20 mm' scenario at 1 s"),
    (["simulate", "--params", lambda t: _write(t / "ap.toml", "[plant]\nAp = 1000.0\n"), "--duration", "0.5"], 0,
     "warning: plant: Ap = 1000 m^2 is 1e+06 times Table 1 (0.001 m^2): check its unit"),
    (["simulate", "--reference", "step:final=300mm", "--duration", "0.5"], 0,
     "warning: --reference: step target 300 mm lies beyond the half stroke 100 mm"),
    # errors that name what is wrong
    (["simulate", "--duration", "ten"], 2, "error: --duration:"),
    (["simulate", "--substeps", "-1"], 2, "error: Invalid value for '--substeps'"),
    (["simulate", "--seed", "-1"], 2, "error: Invalid value for '--seed'"),
    (["simulate", "--controller", "dsvsc", "--duration", "0.5",
      "--params", lambda t: _write(t / "light.toml", "[plant]\nmt = 1e-300\n")], 2,
     "error: dsvsc on linear3 (--params {tmp}/light.toml): "),
    (["reproduce", "--scenarios", lambda t: _write(t / "light.toml", _LIGHT_CASE)], 2,
     "error: {tmp}/light.toml [case s] dsvsc (dsvsc): "),
    # output folders
    (["simulate", "--out", ""], 2, "error: --out: must name a folder (got '')"),
    (["simulate", "--out", "."], 2, "error: --out: . is the current directory or one of its parents"),
    (["simulate", "--out", lambda t: _write(t / "user" / "metrics.json", "{}").parent], 2,
     "error: --out: {tmp}/user exists and was not written by ehservo simulate (no .ehservo-output marker)"),
    (["tune", "--controller", "smc", "--out", lambda t: _write(t / "user2" / "tuned.toml", "").parent], 2,
     "error: --out: {tmp}/user2 exists and was not written by ehservo tune"),
    (["simulate", "--out", lambda t: _write(t / "afile", "x")], 2, "error: --out: {tmp}/afile exists and is not a folder"),
    (["reproduce", "--out", lambda t: _write(t / "user3" / "notes.txt", "mine").parent], 2,
     "error: --out: {tmp}/user3 exists and was not written by ehservo reproduce (no .ehservo-report marker)"),
]


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


@pytest.mark.parametrize("args, status, first", TABLE, ids=[f"{i:02d}-{t[0][0]}" for i, t in enumerate(TABLE)])
def test_bad_input_table(tmp_path, monkeypatch, args, status, first):
    monkeypatch.chdir(tmp_path)
    words = [str(a(tmp_path)) if callable(a) else a for a in args]
    if "--out" not in words:
        words += ["--out", str(tmp_path / "out")]
    run = next((w for w in words if w.endswith(".json")), "")
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = cli(*words)
    lines = err.splitlines()
    assert code == status, err
    assert "Traceback" not in err
    if status == 2:
        assert len(lines) == 1, err
        assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written on a refusal
    expected = first.format(tmp=tmp_path, run=run)
    if expected:
        assert lines and lines[0].startswith(expected), err
    else:
        assert lines == [], err


def test_cli_name_lists_match_the_registries():
    from ehservo.control import CONTROLLERS
    from ehservo.model.registry import PLANTS
    from ehservo.sim.estimators import ESTIMATORS

    assert PLANT_NAMES == tuple(sorted(PLANTS))
    assert CONTROLLER_NAMES == tuple(sorted(CONTROLLERS))
    assert ESTIMATOR_NAMES == tuple(sorted(ESTIMATORS))
    from ehservo.cli import reproduce
    from ehservo.study import output

    assert (reproduce.REPORT_MARKER, reproduce.GENERATOR) == (output.MARKER, output.GENERATOR)


@pytest.mark.parametrize("args", [["--help"], ["simulate", "--plant", "linear9"], ["simulate", "--ts", "x"], ["simulate", "--duration", "1e5"],
                                  ["tune", "--controller", "lqr"], ["reproduce", "--cases", ","]])
def test_help_and_option_errors_do_not_load_numpy(args):
    code = ("import sys\nfrom ehservo.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numpy', 'numba', 'scipy') if m in sys.modules))" % args)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout + proc.stderr


# ---------------------------------------------------------------- per-defect checks beyond the table
def test_report_run_json_replays_the_same_trajectory(tmp_path):
    report = tmp_path / "rep"
    code, _, err = cli("reproduce", "--scenarios", str(SMALL), "--cases", "step", "--quiet", "--out", str(report))
    assert code == 0, err
    run = report / "runs" / "step" / "smc"
    assert {"case", "label"} <= set(json.loads((run / "run.json").read_text()))
    # the HTML aligns each header like its column (the Claim column is left-aligned text)
    assert "th:first-child,th:nth-child(2),td:first-child,td:nth-child(2){text-align:left}" in \
        (report / "report.html").read_text()
    code, _, err = cli("simulate", "--config", str(run / "run.json"), "--out", str(tmp_path / "again"))
    assert code == 0, err
    from ehservo.sim.timeseries import read_timeseries_csv

    ours, units = read_timeseries_csv(tmp_path / "again" / "timeseries.csv")
    theirs, _ = read_timeseries_csv(run / "timeseries.csv")  # the report's unit-less header reads too
    assert units["y"] == "m"
    for name in ("t", "r", "y", "u"):
        np.testing.assert_array_equal(ours[name], theirs[name])
    # and the same metrics (both go through ehservo.analysis.select.reference_metrics)
    mine = json.loads((tmp_path / "again" / "metrics.json").read_text())
    report_metrics = json.loads((run / "metrics.json").read_text())
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s", "iae", "chattering_index"):
        assert mine[key] == report_metrics[key], key


def test_partial_daq_table_in_a_scenario_file_keeps_the_bench_daq(tmp_path):
    from ehservo.model.bench import BenchPlant
    from ehservo.sim.simulation import default_daq
    from ehservo.study.scenarios import load_scenarios

    path = _scenario_file(tmp_path, 'plant = "linear5"', 'plant = "bench"\ndaq = { noise_rms = 0.0 }')
    case = next(c for c in load_scenarios(path).cases if c.id == "b_step")
    assert case.daq.to_dict() == {**default_daq(BenchPlant()).to_dict(), "noise_rms": 0.0}


def test_u0_in_run_json_is_used(tmp_path):
    path = _run_json(tmp_path, u0_v=2.0)
    code, _, err = cli("simulate", "--config", str(path), "--out", str(tmp_path / "o"))
    assert code == 0, err
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["u0_v"] == 2.0
    from ehservo.sim.timeseries import read_timeseries_csv

    cols, _ = read_timeseries_csv(tmp_path / "o" / "timeseries.csv")
    assert np.max(np.abs(cols["u"])) <= 2.0 + 1e-12 and np.max(np.abs(cols["u"])) > 1.9


def test_partial_daq_table_keeps_the_bench_daq(tmp_path):
    from ehservo.model.bench import BenchPlant
    from ehservo.sim.simulation import default_daq

    params = _write(tmp_path / "p.toml", "[daq]\nnoise_rms = 0.0\n")
    code, _, err = cli("simulate", "--plant", "bench", "--params", str(params), "--duration", "0.3",
                       "--reference", "step:final=5mm,at=0.1s", "--out", str(tmp_path / "o"))
    assert code == 0, err
    daq = json.loads((tmp_path / "o" / "run.json").read_text())["daq"]
    expected = {**default_daq(BenchPlant()).to_dict(), "noise_rms": 0.0}
    assert daq == expected and expected["adc_bits"] != 0


def test_tuned_toml_runs_on_the_plant_it_was_tuned_on(tmp_path):
    tuned = _write(tmp_path / "tuned.toml", '[controller]\nkind = "pid"\ngains = { kp = 4.0 }\n'
                                            '[tuning]\nplant = "bench"\n')
    code, _, err = cli("simulate", "--params", str(tuned), "--duration", "0.3",
                       "--reference", "step:final=5mm,at=0.1s", "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert json.loads((tmp_path / "o" / "run.json").read_text())["plant"]["kind"] == "bench"
    code, _, err = cli("simulate", "--params", str(tuned), "--plant", "linear3", "--duration", "0.3",
                       "--out", str(tmp_path / "o2"))
    assert code == 0 and err.startswith("warning: --params: ") and "tuned on the bench plant" in err


def test_tune_warns_when_tuned_gains_are_worse_and_records_the_plant(tmp_path):
    out = tmp_path / "t"
    code, stdout, err = cli("tune", "--controller", "smc", "--agents", "3", "--iterations", "2",
                            "--duration", "2", "--quiet", "--out", str(out))
    assert code == 0, err
    tuned_cost = float(stdout.split(" cost ")[1].split()[0])
    default_cost = float(stdout.split("hand-set defaults ")[1].split(")")[0])
    if tuned_cost > default_cost:
        assert err.startswith("warning: the tuned gains cost more than the hand-set defaults")
    else:
        assert err == ""
    assert 'plant = "linear3"' in (out / "tuned.toml").read_text()
    assert (out / MARKER).is_file()


def test_atomic_output_cleans_up_on_error_and_keeps_the_old_folder(tmp_path):
    dest = tmp_path / "o"
    with atomic_output(dest, generator="t") as tmp:
        (tmp / "a").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(dest, generator="t") as tmp:
            (tmp / "a").write_text("new, half")
            raise RuntimeError("write error half-way")
    assert (dest / "a").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no partial folder left


def test_metrics_refuse_a_bad_band():
    from ehservo.model.linear import Linear3Plant
    from ehservo.control import PID
    from ehservo.sim.signals import Step
    from ehservo.sim.simulation import simulate

    res = simulate(Linear3Plant(), PID(kp=5.0), Step(final=0.02, at=0.1), duration=0.5)
    with pytest.raises(ValueError, match=r"band must lie in \(0, 1\), got -1"):
        res.metrics(band=-1)
    assert res.metrics(band=0.2)["settling_time_s"] is not None


def test_concurrent_outputs_never_mix(tmp_path):
    """Two runs on one folder, interleaved: the folder holds one run's files, never a mix."""
    dest = tmp_path / "o"
    first = atomic_output(dest, generator="t")
    second = atomic_output(dest, generator="t")
    a, b = first.__enter__(), second.__enter__()
    (a / "timeseries.csv").write_text("A")
    (b / "timeseries.csv").write_text("B")
    (b / "response.png").write_text("B")
    second.__exit__(None, None, None)
    (a / "response.png").write_text("A")
    first.__exit__(None, None, None)
    assert {p.name: p.read_text() for p in dest.iterdir() if p.name != MARKER} == \
        {"timeseries.csv": "A", "response.png": "A"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_size_estimate_scales_and_refuses():
    small, big = estimate_run_size(1.0, 1e-3), estimate_run_size(10.0, 1e-3, batch=4)
    assert big.samples == 10 * (small.samples - 1) + 1
    assert big.memory_bytes > 10 * small.memory_bytes
    assert check_run_size(1.0, 1e-3, limit=10**9).samples == 1001
    with pytest.raises(RunTooLarge, match="above the limit of 1 MB"):
        check_run_size(100.0, 1e-3, limit=10**6)
    assert check_run_size(float("nan"), 1e-3) is None  # left to the caller's own validation


def test_compile_notice_when_cache_is_cold(tmp_path, monkeypatch):
    from ehservo.cli import _common
    from ehservo.core import cache

    monkeypatch.setattr(cache, "cache_dir", lambda: tmp_path)
    monkeypatch.setenv("EHSERVO_COMPILE_NOTICE", "1")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert _common.compiling_notice([("one", "linear", "pid"), ("one", "bench", "smc")]) is True
    assert err.getvalue().startswith("compiling 2 variants of the simulation loop once (about ")
    import hashlib

    import ehservo.sim

    folder = os.path.dirname(os.path.abspath(ehservo.sim.__file__))
    sub = f"sim_{hashlib.sha1(folder.encode()).hexdigest()}"
    _write(tmp_path / "sim_0123" / "_kernels.run_one__linear__pid-19.py311.nbi", "")  # another checkout's
    assert _common.compiling_notice([("one", "linear", "pid")]) is True
    for name in ("linear__pid", "bench__smc"):  # numba's index files, as numba names them
        _write(tmp_path / sub / f"_kernels.run_one__{name}-19.py311.nbi", "")
    assert _common.compiling_notice([("one", "linear", "pid"), ("one", "bench", "smc")]) is False
    assert _common.loop_cache_warm("one", "linear", "pid") and not _common.loop_cache_warm("batch", "linear", "pid")
    assert _common.loop_cache_warm("one", "bench", "smc", cache=tmp_path)
    assert not _common.loop_cache_warm("one", "bench", "smc", cache=tmp_path / "elsewhere")
    calls = []  # the notice hashes the kernel sources once, not once per entry (20 ms each)
    monkeypatch.setattr(cache, "cache_dir", lambda: calls.append(1) or tmp_path)
    assert _common.compiling_notice([("one", "linear", "pid"), ("one", "bench", "smc"), ("batch", "bench", "smc")])
    assert len(calls) == 1
    monkeypatch.setenv("EHSERVO_COMPILE_NOTICE", "0")
    assert _common.compiling_notice([("one", "linear5", "smc")]) is False  # cold, but turned off


def test_warm_cache_is_found_where_numba_writes_it(tmp_path):
    from ehservo.cli._common import loop_cache_warm

    code, _, err = cli("simulate", "--duration", "0.2", "--out", str(tmp_path / "o"))
    assert code == 0, err
    from ehservo.model.linear import Linear3Plant

    assert loop_cache_warm("one", Linear3Plant.family, "pid")


# ---------------------------------------------------------------- hypothesis: random option strings
_VALUES = {
    "--plant": st.sampled_from(["linear3", "linear5", "bench", "linear9", "", "BENCH"]),
    "--controller": st.sampled_from(["pid", "smc", "dsvsc", "stsmc", "lqr", ""]),
    "--gains": st.one_of(st.sampled_from(["kp=5", "kp=-1", "kp=5,,ki=1", "c1=3", "kp=nan", "=", ""]),
                         st.text(max_size=10)),
    "--reference": st.one_of(st.sampled_from(["step:final=5mm,at=0.05s", "sine:amp=2mm,omega=2pi", "step:final=5",
                                              "smoothstep:final=1mm", "ramp:x=1", ""]), st.text(max_size=12)),
    "--duration": st.sampled_from(["0.1", "0.2s", "100ms", "0", "-1", "ten", "1e5", "nan", ""]),
    "--ts": st.sampled_from(["1ms", "10ms", "0.05", "3ms", "1e-9", "0", "x", ""]),
    "--estimator": st.sampled_from(["full", "fd", "observer", "levant", "kalman", ""]),
    "--substeps": st.sampled_from(["1", "4", "0", "-3", "x"]),
    "--seed": st.sampled_from(["0", "7", "-1", "zero"]),
    "--load": st.one_of(st.sampled_from(["500N", "nanN", "step:final=1kN,at=0.05s", "5", ""]), st.text(max_size=8)),
}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(sorted(_VALUES)), max_size=5, unique=True).flatmap(
    lambda names: st.tuples(*[st.tuples(st.just(n), _VALUES[n]) for n in names])))
def test_simulate_random_options(options):
    words = [w for pair in options for w in pair]
    if "--duration" not in words:
        words += ["--duration", "0.1"]  # keep every example short
    with tempfile.TemporaryDirectory() as tmp:
        code, _, err = cli("simulate", *words, "--out", str(Path(tmp) / "o"))
    lines = err.splitlines()
    assert "Traceback" not in err
    assert code in (0, 2), (words, err)
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), (words, err)
    else:
        assert all(ln.startswith("warning: ") for ln in lines), (words, err)


# ---------------------------------------------------------------- SIGINT at random moments
def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# command -> (arguments of run k, files of a complete output, "the output is run k's")
_RUNS = {
    "simulate": (lambda k: ["simulate", "--duration", "3", "--gains", f"kp={4 + k}"],
                 ["timeseries.csv", "metrics.json", "run.json", "response.png", MARKER],
                 lambda out, k: json.loads((out / "run.json").read_text())["controller"]["gains"]["kp"] == 4 + k),
    "tune": (lambda k: ["tune", "--controller", "pid", "--agents", "2", "--iterations", "2", "--duration", "2",
                        "--seed", str(k), "--quiet"],
             ["tuned.toml", "convergence.csv", "convergence.png", MARKER],
             lambda out, k: f"--seed {k} " in (out / "tuned.toml").read_text()),
    "reproduce": (lambda k: ["reproduce", "--scenarios", str(SMALL), "--quiet"] + (["--cases", "sine,step"] if k % 2 else []),
                  ["report.md", "report.html", "report.json", ".ehservo-report"],
                  lambda out, k: (out / "runs" / "b_step").exists() == (k % 2 == 0)),
}


@pytest.mark.parametrize("command", sorted(_RUNS))
def test_sigint_leaves_folder_untouched_or_complete(tmp_path, command):
    args, expected, is_run = _RUNS[command]
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    exe = [sys.executable, "-m", "ehservo.cli"]
    # the first run may compile the loop (cold cache): time the second, which loads it as the
    # interrupted runs will, so that the moments below fall inside a run
    for _ in range(2):
        started = time.perf_counter()
        first = subprocess.run(exe + args(0) + ["--out", str(out)], capture_output=True, text=True, env=env,
                               timeout=600)
        full = time.perf_counter() - started
        assert first.returncode == 0, first.stderr
    rng = np.random.default_rng(14)
    # one moment in the first half of a run (it is interrupted), the others anywhere in it or after
    moments = [rng.uniform(0.3, 0.5 * full), *rng.uniform(0.3, 1.1 * full, size=2 if command == "simulate" else 1)]
    interrupted = 0
    for k, moment in enumerate(moments, start=1):
        before = _snapshot(out)
        # a shell's background job ignores SIGINT and its children inherit that: restore the default
        proc = subprocess.Popen(exe + args(k) + ["--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        time.sleep(moment)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=600)
        # 130: interrupted and said so in one line; 0: finished first; -SIGINT: the signal came
        # during the interpreter's own start-up or shutdown, outside ehservo's code (no output then)
        assert proc.returncode in (0, 130, -signal.SIGINT), err
        assert "Traceback" not in err, err
        if proc.returncode == 130:
            interrupted += 1
            assert err.splitlines()[-1] == "error: interrupted" and err.count("\n") == 1, err
        after = _snapshot(out)
        complete = all((out / name).is_file() for name in expected) and is_run(out, k)
        assert after == before or complete, (moment, sorted(after))
        assert [p.name for p in tmp_path.iterdir()] == ["out"], f"leftovers after SIGINT at {moment:.2f} s"
    assert interrupted >= 1, "no run was interrupted: the test did not test anything"


_FINALISER_INTERRUPT = """
import signal, sys, time
from ehservo import cli

signal.signal(signal.SIGINT, cli._on_sigint)
sys.unraisablehook = cli._unraisable(sys.unraisablehook)


class Finalised:
    def __del__(self):
        signal.raise_signal(signal.SIGINT)  # Ctrl-C while a finaliser runs


try:
    obj = Finalised()
    del obj  # the handler's exception inside __del__ is unraisable: the hook gets it
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:  # ordinary code: the interrupt must arrive here
        time.sleep(0.001)
except cli._Interrupted:
    print("delivered")
    sys.exit(0)
print("lost")
sys.exit(1)
"""


def test_an_interrupt_inside_a_finaliser_is_delivered_after_it_without_a_traceback():
    """Ctrl-C that lands in a ``__del__`` reaches the command as the ordinary interrupt (one line,
    exit 130 in the CLI), not as "Exception ignored ..." with a traceback and a lost interrupt."""
    proc = subprocess.run([sys.executable, "-c", _FINALISER_INTERRUPT], capture_output=True, text=True,
                          timeout=60)
    assert proc.stdout.strip() == "delivered", proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
    assert proc.returncode == 0


def test_error_raised_while_unwinding_from_an_interrupt_ends_as_the_interrupt(monkeypatch, capsys):
    """A signal can cut an import short; a ``finally`` that then needs the module raises an
    ImportError whose context is the interrupt: the command must still exit 130 with one
    line, not with the ImportError's traceback (seen once in the SIGINT test above)."""
    import ehservo.cli as cli

    def interrupted_then_import_error(*args, **kwargs):
        try:
            raise cli._Interrupted
        finally:
            raise ImportError("cannot import name 'pyplot' from partially initialized module 'matplotlib'")

    monkeypatch.setattr(cli.app, "main", interrupted_then_import_error)
    with pytest.raises(SystemExit) as exc:
        cli._main(["simulate"])
    assert exc.value.code == 130
    assert capsys.readouterr().err == "error: interrupted\n"

    def terminated_then_error(*args, **kwargs):
        try:
            raise cli._Terminated
        except cli._Terminated as term:
            raise RuntimeError("cleanup failed") from term

    monkeypatch.setattr(cli.app, "main", terminated_then_error)
    with pytest.raises(SystemExit) as exc:
        cli._main(["simulate"])
    assert exc.value.code == 143
    assert capsys.readouterr().err == "error: terminated\n"

    def plain_error(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli.app, "main", plain_error)
    with pytest.raises(RuntimeError, match="a bug"):
        cli._main(["simulate"])


def test_an_option_error_names_the_option_once(capsys):
    """``--duration 20mm``: the time parser already names the option; the message must not
    repeat it ("--duration: --duration: unknown time unit")."""
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--duration", "20mm", "--out", "unused-out"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --duration: unknown time unit 'mm'") and err.count("--duration") == 1, err
