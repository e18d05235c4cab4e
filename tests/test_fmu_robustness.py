"""``robustness --plant fmu:PATH``: Monte Carlo studies whose plant is an FMU, on Dask workers.

* an ehservo-exported bench FMU with a small ``--vary`` of ehservo's names gives the native
  bench study sample by sample: the same design (same seed, same parameter draws), the same
  metrics (the FMU integrates RK4 as the bench does, and ehservo's packing maps the draws onto
  its parameters, derived values included);
* a foreign FMU (the tests' hand-written C cylinder) with ``--vary`` naming its own parameters:
  every sample's metrics agree with an independent loop run with that sample's parameters;
* bad input is one ``error:`` line, exit 2, before any cluster starts.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from test_fmu_plant import CS, IO, ME, TOY_XML, _toy, _toy_loop, cli
from ehservo.export.fmu import plant_fmu_model, write_fmu
from ehservo.export.fmu_plant import FmuIO, FmuPlant
from ehservo.robust.fmu import fmu_space
from ehservo.model.bench import BenchPlant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.daq import Daq
from ehservo.sim.simulation import SimulationResult
from ehservo.sim.signals import Step


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmus_rob")
    junk = folder / "junk.fmu"
    junk.write_text("not a zip")
    broken = folder / "broken.fmu"  # a valid description over a binary that is no shared library
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("modelDescription.xml", TOY_XML.format(interface=CS))
        z.writestr("binaries/linux64/toy_cylinder.so", "not an ELF file")
    params = folder / "daq.toml"  # the bench's DAQ (12-bit, noise, delay) for both plants
    params.write_text("[daq]\n" + "".join(f"{k} = {v!r}\n" for k, v in Daq.bench().to_dict().items()))
    other = folder / "other.toml"
    other.write_text("[plant]\nmt = 40.0\n")
    return {"toy": _toy(folder, CS, "toy.fmu"), "me": _toy(folder, ME, "toy_me.fmu"), "junk": junk,
            "broken": broken, "bench": write_fmu(plant_fmu_model(BenchPlant(), 1e-3), folder / "bench.fmu"),
            "daq": params, "other": other}


STUDY = ["--samples", "6", "--chunk-size", "3", "--workers", "1", "--duration", "0.6", "--seed", "3",
         "--reference", "step:final=20mm,at=0.1s", "--noise-seeds", "2", "--quiet", "--worst", "1"]


def _table(folder):
    return pq.read_table(folder / "samples.parquet").to_pydict()


def test_bench_fmu_study_reproduces_the_native_bench_study(fmus, tmp_path, capsys):
    """Ps and mt move derived packed values (orifice coefficient, 1/mt, the RK4 bound); SMC with
    the observer and the bench's DAQ (noise, two noise seeds, one sample of delay)."""
    vary = "beta_e=±20%,mt=20..60kg,Ps=4..6MPa,coulomb_force=50..250N"
    common = ["--controller", "smc", "--vary", vary, "--params", str(fmus["daq"]), *STUDY]
    code, out, err = cli(capsys, "robustness", "--plant", "bench", "--integrator", "rk4", *common,  # the FMU's
                         "--out", str(tmp_path / "native"))
    assert code == 0, err
    code, out, err = cli(capsys, "robustness", "--plant", f"fmu:{fmus['bench']}", *common,
                         "--out", str(tmp_path / "fmu"))
    assert code == 0, err
    native, fmu = _table(tmp_path / "native"), _table(tmp_path / "fmu")
    for name in ("beta_e", "mt", "Ps", "coulomb_force", "noise_seed"):  # the same draws
        assert native[name] == fmu[name]
    assert not any(native["failed"]) and not any(fmu["failed"])
    assert len(set(native["Ps"])) == 6  # six distinct plants
    metrics = [k for k in native if k not in ("sample", "noise_seed", "failed", "reason", "fail_time_s", "beta_e",
                                              "mt", "Ps", "coulomb_force")]
    assert "iae" in metrics and "clamp_fraction" in metrics and list(fmu) == list(native)
    for k in metrics:
        a, b = np.array(native[k], dtype=float), np.array(fmu[k], dtype=float)
        assert np.allclose(a, b, rtol=1e-9, atol=1e-15, equal_nan=True), (k, a, b)
    assert np.ptp(np.array(native["iae"])) > 0  # the samples differ
    summary = json.loads((tmp_path / "fmu" / "summary.json").read_text())
    assert summary["plant"]["kind"] == "fmu" and summary["plant"]["mapping"].startswith("ehservo bench")
    worst = json.loads((tmp_path / "fmu" / summary["worst_cases"][0]["run_json"]).read_text())
    i = summary["worst_cases"][0]["sample"]
    assert worst["plant"]["starts"]["inv_mt"] == pytest.approx(1.0 / native["mt"][i], rel=1e-15)


def test_foreign_fmu_study_against_an_independent_loop(fmus, tmp_path, capsys):
    """The toy cylinder's own parameters kv [m/(s V)] and tau [s] vary; each sample's IAE is that of
    the loop of test_fmu_plant._toy_loop run here with the sample's kv and tau."""
    code, out, err = cli(capsys, "robustness", "--plant", f"fmu:{fmus['toy']}", "--fmu-io", IO,
                         "--controller", "pid", "--gains", "kp=2", "--estimator", "fd",
                         "--vary", "kv=0.05..0.15,tau=±30%", "--samples", "5", "--chunk-size", "2",
                         "--workers", "1", "--duration", "0.6", "--reference", "step:final=20mm,at=0.1s",
                         "--quiet", "--out", str(tmp_path / "toy"))
    assert code == 0, err
    table = _table(tmp_path / "toy")
    assert not any(table["failed"])
    assert min(table["tau"]) >= 0.007 - 1e-12 and max(table["tau"]) <= 0.013 + 1e-12
    m = SystemParameters()
    t = np.arange(601) * 1e-3
    r = np.where(t >= 0.1 - 1e-12, 0.02, 0.0)
    for j in range(5):
        y, u = _toy_loop(2.0, m.Kf, m.u0, 1e-3, t.size, 0.02, 100, kv=table["kv"][j], tau=table["tau"][j])
        iae = SimulationResult(t=t, r=r, y=y, u=u, e=r - y, signals={}, config={},
                               reference=Step(final=0.02, at=0.1)).metrics()["iae"]
        assert table["iae"][j] == pytest.approx(iae, rel=1e-9)
    assert np.ptp(table["iae"]) > 0


@pytest.mark.parametrize("case", ["not_fmu", "missing_vars", "model_exchange", "unknown_name", "no_binary",
                                  "other_bench", "load", "io_alone", "full_state", "bad_unit"])
def test_bad_fmu_robustness_input_is_one_error_line(fmus, tmp_path, capsys, case):
    plant, extra, words = {
        "not_fmu": (fmus["junk"], ["--vary", "kv=±10%"], "not an FMU"),
        "missing_vars": (fmus["toy"], ["--vary", "kv=±10%"], "has no real input 'u'"),
        "model_exchange": (fmus["me"], ["--fmu-io", IO, "--vary", "kv=±10%"], "model-exchange-only"),
        "unknown_name": (fmus["toy"], ["--fmu-io", IO, "--vary", "mass=±10%"],
                         "mass: not a parameter of toy.fmu; its tunable parameters: kv, tau"),
        "no_binary": (fmus["broken"], ["--fmu-io", IO, "--vary", "kv=±10%"], "does not run"),
        "other_bench": (fmus["bench"], ["--params", str(fmus["other"]), "--vary", "beta_e=±10%"],
                        "exported from another bench"),
        "load": (fmus["bench"], ["--vary", "beta_e=±10%", "--load", "500N"], "--load"),
        "io_alone": (None, ["--fmu-io", IO, "--vary", "beta_e=±10%"], "--fmu-io: only with --plant fmu:"),
        "full_state": (fmus["toy"], ["--fmu-io", IO, "--vary", "kv=±10%", "--estimator", "full"],
                       "gives only its position"),
        "bad_unit": (fmus["toy"], ["--fmu-io", IO, "--vary", "tau=5..20ms"], "tau: write the value"),
    }[case]
    where = ["--plant", f"fmu:{plant}"] if plant is not None else []
    code, out, err = cli(capsys, "robustness", *where, *extra, "--samples", "4", "--workers", "1",
                         "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: ") and words in err, err
    assert not (tmp_path / "o").exists()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lo=st.floats(1e-3, 1.0), width=st.floats(1e-3, 1.0), pct=st.integers(1, 99))
def test_fmu_space_grammar_on_the_fmus_own_parameters(fmus, lo, width, pct):
    """A..B is uniform on [A, B] in the FMU's unit; ±N% is around the FMU's start value
    (tau = 0.01 s in the toy's description); normal(N%) has sigma N % of it."""
    fmu = FmuPlant(fmus["toy"], FmuIO(u="valve_cmd", y="rod_pos"))
    hi = lo + width
    space = fmu_space(fmu, vary=f"kv={lo!r}..{hi!r},tau=±{pct}%", table={"kv": "±5%"})
    kv, tau = space.factors  # --vary's kv replaces the table's
    assert (kv.name, kv.dist, kv.a, kv.b, kv.target) == ("kv", "uniform", lo, hi, "fmu")
    assert tau.a == pytest.approx(0.01 * (1 - pct / 100), rel=1e-12)
    assert tau.b == pytest.approx(0.01 * (1 + pct / 100), rel=1e-12)
    normal = fmu_space(fmu, vary=f"tau=normal({pct}%)").factors[0]
    assert (normal.dist, normal.a) == ("normal", 0.01) and normal.b == pytest.approx(0.01 * pct / 100, rel=1e-12)
    values = space.ppf(np.array([[0.0, 1.0], [1.0, 0.0]]))
    assert values[0, 0] == lo and values[1, 0] == pytest.approx(hi, rel=1e-15)


def test_bench_fmu_failures_are_the_native_failures(fmus):
    """Light masses put RK4 beyond its step limit on some samples: the FMU's error status at the
    end of a step is the compiled loop's non-finite state there, same samples, same time, same
    reason; the other samples' metrics agree (run_chunk in this process)."""
    from ehservo.control import PID
    from ehservo.robust.design import sample_design
    from ehservo.robust.fmu import FmuStudyPlant
    from ehservo.robust.study import StudySpec, make_jobs, run_chunk

    bench = BenchPlant()
    fmu = FmuPlant(fmus["bench"], params=bench.params)
    space = fmu_space(fmu, bench, vary="mt=1..20kg")
    kw = dict(reference=Step(final=0.02, at=0.1), space=space, samples=8, duration=0.3, controller=PID(kp=20),
              chunk_size=8, daq=Daq.bench())  # the FMU's default DAQ is ideal, the bench's its own
    design = sample_design(space, 8, seed=1)
    native, other = (run_chunk(make_jobs(StudySpec(plant=p, **kw, **extra), design)[0])  # native: the FMU's RK4
                     for p, extra in ((bench, {"integrator": "rk4"}), (FmuStudyPlant.from_fmu(fmu, bench), {})))
    assert 0 < native.failed.sum() < 8
    assert list(native.failed) == list(other.failed) and native.reason == other.reason
    assert np.array_equal(native.fail_time, other.fail_time, equal_nan=True)
    for k, v in native.metrics.items():
        assert np.allclose(v, other.metrics[k], rtol=1e-9, atol=1e-15, equal_nan=True), k
