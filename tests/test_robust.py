"""Robustness studies without a cluster: uncertainty grammar, design, chunks, failures, outputs."""

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm, qmc, truncnorm

from ehservo.control import DSVSC, PID, SMC
from ehservo.core.units import parse_quantity
from ehservo.model.bench import BenchPlant
from ehservo.model.bench_parameters import BENCH_FLAGS, BenchParameters
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.robust.design import sample_design
from ehservo.core.atomic import MARKER
from ehservo.robust.report import sensitivity, worst_samples, write_study
from ehservo.robust.study import StudyResult, StudySpec, make_jobs, run_chunk, sample_plant
from ehservo.robust.uncertainty import (
    BENCH_UNITS, Factor, UncertaintySpace, parse_vary, uncertainty_table,
)
from ehservo.sim.config import read_params_file, read_run_json
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate

P0 = SystemParameters()
B0 = BenchParameters()


# --------------------------------------------------------------------------- units and grammar
def test_pressure_and_mass_units():
    assert parse_quantity("4MPa", "pressure") == 4e6
    assert parse_quantity("50 bar", "pressure") == 5e6
    assert parse_quantity("0.7GPa", "pressure") == 7e8
    assert parse_quantity("250g", "mass") == 0.25
    with pytest.raises(ValueError, match="no unit"):
        parse_quantity("5", "pressure")


def test_vary_forms_give_the_stated_distributions():
    space = parse_vary("beta_e=±30%,mt=20..60kg,Ps=4MPa..6MPa,Kc=normal(20%),"
                       "Bp=normal(400N s/m, 10%),Ap=0.9e-3..1.1e-3m^2,xi_sv=+-10%,"
                       "coulomb_force=normal(150N, 30N)", P0, B0)
    f = {x.name: x for x in space.factors}
    assert (f["beta_e"].dist, f["beta_e"].a, f["beta_e"].b) == ("uniform", 7e8 * 0.7, 7e8 * 1.3)
    assert (f["mt"].a, f["mt"].b) == (20.0, 60.0)
    assert (f["Ps"].a, f["Ps"].b) == (4e6, 6e6)
    assert (f["Kc"].dist, f["Kc"].a, f["Kc"].b) == ("normal", P0.Kc, 0.2 * P0.Kc)
    assert (f["Bp"].a, f["Bp"].b) == (400.0, 40.0)
    assert (f["Ap"].a, f["Ap"].b) == (0.9e-3, 1.1e-3)
    assert f["xi_sv"].a == pytest.approx(0.45) and f["xi_sv"].b == pytest.approx(0.55)
    assert (f["coulomb_force"].target, f["coulomb_force"].a, f["coulomb_force"].b) == ("bench", 150.0, 30.0)
    # the inverse CDFs, checked against scipy.stats
    u = np.array([0.1, 0.5, 0.9])
    assert np.allclose(f["mt"].ppf(u), [24.0, 40.0, 56.0])
    # a normal is truncated at mean +/- 3 sigma: scipy's truncated normal
    assert np.allclose(f["Bp"].ppf(u), truncnorm.ppf(u, -3.0, 3.0, loc=400.0, scale=40.0))
    assert np.allclose(f["Bp"].ppf(np.array([0.0, 1.0])), [280.0, 520.0], rtol=1e-9)


@pytest.mark.parametrize("text, fragment", [
    ("mt=20..60", "no unit"),
    ("mt=20..60m", "unknown mass unit"),
    ("Ps=4..6N", "unknown pressure unit"),
    ("Ap=1..2mm", "m^2"),
    ("mt=60..20kg", "a < b"),
    ("mt=±0%", "> 0"),
    ("mt=±150%", "below 100"),
    ("friction=0..1", "a switch"),
    ("nonsense=1..2kg", "not a variable parameter"),
    ("mt", "malformed"),
    ("mt=20..60kg,mt=±5%", "given twice"),
    ("mt=normal(25kg)", "normal(MEAN, SIGMA)"),
    ("mt=normal(25kg, -1kg)", "sigma"),
    ("mt=uniform", "not a range"),
])
def test_vary_errors_name_the_parameter(text, fragment):
    with pytest.raises(ValueError, match="--vary") as exc:
        parse_vary(text, P0, B0)
    assert fragment in str(exc.value)


def test_bench_parameter_needs_the_bench():
    with pytest.raises(ValueError, match="coulomb_force: is a bench parameter"):
        parse_vary("coulomb_force=50..250N", P0, None)


def test_bench_units_cover_every_numeric_bench_field():
    numeric = {f.name for f in dataclasses.fields(BenchParameters)} - set(BENCH_FLAGS)
    assert set(BENCH_UNITS) == numeric


@settings(max_examples=40, deadline=None)
@given(lo=st.floats(1.0, 100.0), width=st.floats(0.01, 100.0), u=st.floats(0.0, 1.0))
def test_uniform_range_round_trips(lo, width, u):
    hi = lo + width
    space = parse_vary(f"mt={lo!r}kg..{hi!r}kg", P0)
    factor = space.factors[0]
    assert (factor.a, factor.b) == (lo, hi)
    value = float(factor.ppf(np.array([u]))[0])
    assert lo - 1e-9 * hi <= value <= hi + 1e-9 * hi


def test_uncertainty_table_and_vary_override(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[plant]\nmt = 30.0\n[uncertainty]\nmt = "±10%"\nPs = "4..6MPa"\n')
    file = read_params_file(path)  # the table is a known one for every command
    assert file["params"].mt == 30.0
    space = uncertainty_table(file["uncertainty"], file["params"])
    assert space.names == ("mt", "Ps") and space.factors[0].a == pytest.approx(27.0)
    merged = space.merged(parse_vary("mt=20..60kg", file["params"]))
    assert merged.names == ("mt", "Ps") and merged.factors[0].a == 20.0
    path.write_text('[uncertainty]\nmt = 3\n')
    with pytest.raises(ValueError, match=r"\[uncertainty\]: mt: must be a string"):
        uncertainty_table(read_params_file(path)["uncertainty"], P0, source="p.toml [uncertainty]")
    assert uncertainty_table(None, P0).dim == 0


def test_static_force_follows_coulomb_force():
    space = parse_vary("coulomb_force=50..250N", P0, B0)
    plant = space.apply(BenchPlant(), [200.0])
    assert plant.bench.coulomb_force == 200.0
    assert plant.bench.static_force == pytest.approx(200.0 * B0.static_force / B0.coulomb_force)
    both = parse_vary("coulomb_force=50..150N,static_force=150..300N", P0, B0)
    assert both.apply(BenchPlant(), [100.0, 200.0]).bench.static_force == 200.0
    with pytest.raises(ValueError, match="static_force"):  # a value outside the checked box
        both.apply(BenchPlant(), [200.0, 150.0])


# --------------------------------------------------------------------------- design
def test_design_is_the_scipy_sobol_sample_and_repeatable():
    space = parse_vary("mt=20..60kg,beta_e=±30%", P0)
    d = sample_design(space, 16, seed=7)
    ref = qmc.Sobol(2, scramble=True, rng=np.random.default_rng(7)).random(16)
    assert np.array_equal(d.unit, ref)
    assert np.allclose(d.values[:, 0], 20.0 + 40.0 * ref[:, 0])
    assert np.array_equal(sample_design(space, 16, seed=7).values, d.values)
    assert not np.array_equal(sample_design(space, 16, seed=8).values, d.values)
    lhs = sample_design(space, 10, seed=7, method="lhs")
    # Latin hypercube: one point in each of the 10 strata of every axis
    assert all(sorted((lhs.unit[:, j] * 10).astype(int)) == list(range(10)) for j in range(2))


def test_noise_seeds_are_a_design_factor():
    space = parse_vary("mt=20..60kg", P0)
    one = sample_design(space, 32, seed=3)
    assert len(set(one.noise_seeds.tolist())) == 1
    four = sample_design(space, 32, seed=3, noise_seeds=4)
    seeds, counts = np.unique(four.noise_seeds, return_counts=True)
    assert seeds.size == 4 and counts.min() >= 6  # Sobol' spreads them evenly
    with pytest.raises(ValueError, match="nothing varies"):
        sample_design(UncertaintySpace(()), 8, seed=1)


# --------------------------------------------------------------------------- chunks
def _spec(**kw):
    base = dict(plant=Linear3Plant(), controller=SMC(), reference=Step(0.02, at=0.2),
                space=parse_vary("mt=15..60kg,beta_e=±40%", P0), samples=6, duration=1.0, chunk_size=6)
    base.update(kw)
    return StudySpec(**base)


def test_controller_is_designed_on_the_nominal_model():
    spec = _spec()
    design = sample_design(spec.space, spec.samples, seed=spec.seed)
    res = run_chunk(make_jobs(spec, design)[0])
    assert not res.failed.any() and res.failed.size == 6
    for i in (0, 3):
        plant = sample_plant(spec, design.values[i])
        assert plant.params != P0
        nominal = simulate(plant, spec.controller, spec.reference, duration=1.0, model=P0,
                           rng=int(design.noise_seeds[i])).metrics()
        own = simulate(plant, spec.controller, spec.reference, duration=1.0,
                       rng=int(design.noise_seeds[i])).metrics()
        assert res.metrics["iae"][i] == nominal["iae"]
        assert res.metrics["iae"][i] != own["iae"]  # SMC packs a2, a3, b of its design model


def test_failed_samples_keep_their_parameters_and_reason():
    # beta_e above ~1.1 GPa makes the bench's RK4 sub-step unstable (h lambda > 2.78; RK4 chosen);
    # a normal mass can be drawn negative (invalid parameters: parse_vary refuses such a
    # space, check_support; a space built from Factor objects is not checked, and the
    # worker still reports such draws row by row)
    plant = BenchPlant()
    space = UncertaintySpace((parse_vary("beta_e=0.5..2GPa", plant.params).factors[0],
                              Factor("mt", "plant", "normal", 25.0, 20.0)))
    spec = StudySpec(plant=plant, controller=PID(kp=5.0), reference=Step(0.02, at=0.1),
                     space=space, integrator="rk4",  # RK4 x10 refuses the stiff draws (dp54 runs them)
                     samples=24, duration=0.3, chunk_size=24)
    design = sample_design(spec.space, 24, seed=1)
    res = run_chunk(make_jobs(spec, design)[0])
    beta, mt = design.values[:, 0], design.values[:, 1]
    invalid = mt <= 0
    stiff = (beta > 1.2e9) & ~invalid
    assert invalid.any() and stiff.any() and (~invalid & ~stiff).any()
    assert np.array_equal(res.failed[invalid | stiff], np.ones((invalid | stiff).sum(), bool))
    for i in np.flatnonzero(invalid):
        assert res.reason[i].startswith("invalid parameters: mt: must be > 0")
    for i in np.flatnonzero(stiff):
        assert res.reason[i].startswith("non-finite state at t =") and res.fail_time[i] > 0
        assert np.isnan(res.metrics["iae"][i])
    ok = ~res.failed
    assert np.all(np.isfinite(res.metrics["iae"][ok])) and all(r == "" for r in np.array(res.reason)[ok])


# --------------------------------------------------------------------------- outputs
def _result(spec, columns=None):
    design = sample_design(spec.space, spec.samples, seed=spec.seed)
    res = run_chunk(make_jobs(spec, design)[0])
    cols = {"sample": np.arange(spec.samples), "noise_seed": design.noise_seeds}
    cols.update({n: design.values[:, j] for j, n in enumerate(spec.space.names)})
    cols.update({"failed": res.failed, "reason": np.array(res.reason, dtype=str), "fail_time_s": res.fail_time})
    cols.update(columns if columns is not None else res.metrics)
    names = tuple(columns if columns is not None else res.metrics)
    return StudyResult(spec=spec, design=design, columns=cols, metric_names=names, wall_time=1.0)


def test_rbd_fast_finds_the_parameter_a_metric_depends_on():
    spec = _spec(space=parse_vary("mt=15..60kg,beta_e=±40%,Bp=±20%", P0), samples=256, chunk_size=256,
                 controller=PID(kp=2.0), duration=0.01)
    design = sample_design(spec.space, 256, seed=1)
    # a synthetic metric that depends on beta_e only: its index is ~1, the others ~0
    y = (design.values[:, 1] / 7e8) ** 2
    result = StudyResult(spec=spec, design=design,
                         columns={"failed": np.zeros(256, bool), "iae": y, "reason": np.full(256, "")},
                         metric_names=("iae",), wall_time=1.0)
    s1 = sensitivity(result, ["iae"])["indices"]["iae"]
    assert s1["beta_e"] > 0.9 and abs(s1["mt"]) < 0.1 and abs(s1["Bp"]) < 0.1


def test_write_study_files_and_worst_case_replays_exactly(tmp_path):
    spec = _spec(samples=8, chunk_size=8, controller=DSVSC())
    result = _result(spec)
    out = tmp_path / "study"
    summary = write_study(result, out, rank_metric="iae", worst=2)
    import pyarrow.parquet as pq

    table = pq.read_table(out / "samples.parquet")
    assert table.num_rows == 8 and table.column("sample").to_pylist() == list(range(8))
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    iae = result.columns["iae"]
    worst = worst_samples(result, "iae", 2)
    assert worst == list(np.argsort(-iae)[:2])
    assert [c["sample"] for c in summary["worst_cases"]] == worst
    for case in summary["worst_cases"]:
        run = read_run_json(out / case["run_json"])
        assert run.model == P0 and run.plant.params != P0
        assert run.run().metrics()["iae"] == iae[case["sample"]]
    assert (out / "metrics.png").stat().st_size > 5000 and (out / "influence.png").is_file()
    assert (out / MARKER).is_file()
    write_study(result, out, worst=1)  # an earlier study is replaced
    assert len(list((out / "worst").iterdir())) == 1
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    with pytest.raises(ValueError, match="was not written by ehservo robustness"):
        write_study(result, foreign)
    assert (foreign / "notes.txt").read_text() == "keep"
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]
    assert math.isfinite(summary["quantiles"]["iae"]["p95"])


# --------------------------------------------------------------------------- command line
@pytest.mark.parametrize("args, fragment", [
    (["--vary", "mt=20..60"], "--vary: mt: '20' has no unit"),
    (["--vary", "mt=20..60kg", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
    (["--vary", "mt=20..60kg", "--scheduler", "127.0.0.1:8786"], "--scheduler: scheduler: must be an address"),
    ([], "--vary: nothing varies"),
    (["--vary", "coulomb_force=50..250N"], "needs --plant bench"),
    (["--vary", "mt=20..60kg", "--controller", "nope"], "--controller: unknown controller"),
])
def test_robustness_cli_errors_are_one_line(tmp_path, capsys, args, fragment):
    from ehservo.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["robustness", "--out", str(tmp_path / "o"), *args])
    _, err = capsys.readouterr()
    assert exc.value.code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and fragment in err, err
    assert not (tmp_path / "o").exists()


def test_robustness_cli_refuses_a_foreign_folder(tmp_path, capsys):
    from ehservo.cli import main

    (tmp_path / "keep.txt").write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["robustness", "--vary", "mt=20..60kg", "--out", str(tmp_path)])
    assert exc.value.code == 2 and "was not written by ehservo robustness" in capsys.readouterr().err


class _OneTaskLost:
    """An executor whose second task dies (as a KilledWorker would); the others run here."""

    numba_threads = None
    info = None

    def map_unordered(self, fn, jobs):
        for i, job in reversed(list(enumerate(jobs))):  # out of order, as Dask delivers
            yield i, (RuntimeError("worker died") if i == 1 else fn(job))


def test_a_lost_task_fails_its_samples_and_nothing_else():
    from ehservo.robust.study import run_study

    spec = _spec(samples=7, chunk_size=3, controller=PID(kp=2.0), duration=0.2)
    result = run_study(spec, _OneTaskLost())
    cols = result.columns
    assert cols["sample"].tolist() == list(range(7)) and result.n_failed == 3
    assert cols["failed"].tolist() == [False] * 3 + [True] * 3 + [False]
    assert all(r == "task error: RuntimeError: worker died" for r in cols["reason"][3:6])
    assert np.all(np.isnan(cols["iae"][3:6])) and np.all(np.isfinite(cols["iae"][[0, 1, 2, 6]]))
    assert np.array_equal(cols["mt"], sample_design(spec.space, 7, seed=spec.seed).values[:, 0])
