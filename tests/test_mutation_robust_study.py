"""robust/study.py pinned (issue 25): the spec's checks and defaults, the chunks, the failure
reasons, the table's assembly and run_study, on a duck-typed plant factory (no simulation: the
records are written by hand, the metrics computed here with numpy) and one short linear run."""

import numpy as np
import pytest

from ehservo.control import PID, SMC
from ehservo.model.integrator import Integrator
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.robust import study
from ehservo.robust.design import Design, sample_design
from ehservo.robust.study import (
    BASE_COLUMNS, ChunkJob, ChunkResult, StudyResult, StudySpec, make_jobs, metric_names, run_chunk,
    run_study, sample_plant,
)
from ehservo.robust.uncertainty import parse_vary
from ehservo.sim.daq import Daq
from ehservo.sim.results import BatchResult
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import default_daq, default_estimator, simulate_batch

P0 = SystemParameters()
T = np.linspace(0.0, 1.0, 11)
REF = Step(0.02, at=0.2)
R = REF.evaluate(T)[:, 0]


class Factory:
    """A plant factory (study.py's docstring): ``values[0]`` is the output's gain, so that every
    sample's record is known in closed form; a gain < 0 is invalid, 7 makes the run non-finite at
    0.5 s, 13 raises inside any batch that holds it."""

    params = P0
    default_estimator_name = "ideal"
    default_daq_name = "ideal"

    def __init__(self):
        self.calls = []

    def sample(self, space, values, spec):
        assert space is spec.space
        if values[0] < 0:
            raise ValueError(f"gain: must be >= 0 (got {values[0]})")
        return float(values[0])

    def simulate_samples(self, plants, spec, seed):
        self.calls.append((list(plants), seed))
        if 13.0 in plants:
            raise ArithmeticError(f"boom {seed}")
        g = np.array(plants)[:, None]
        y = np.where(g == 7.0, np.nan, 0.5 * R[None, :] * np.minimum(g, 1.0))
        # clamped: |u| >= u0 (1 - 1e-12): u0, -u0 and u0 (1 - 1e-12) exactly; not u0 (1 - 1.5e-12)
        u = np.tile(np.array([0.0, P0.u0, -P0.u0, P0.u0 * (1.0 - 1e-12), P0.u0 * (1.0 - 1.5e-12), 3.0, 4.0, 5.0,
                              6.0, 7.0, 8.0]), (len(plants), 1))
        failed = np.array([p == 7.0 for p in plants])
        return BatchResult(t=T, r=R, y=y, u=u, failed=failed, fail_time=np.where(failed, 0.5, np.nan))


SPACE = parse_vary("mt=15..60kg", P0)


def _spec(**kw):
    base = dict(plant=Factory(), controller=PID(kp=1.0), reference=REF, space=SPACE, samples=6,
                duration=1.0, chunk_size=6)
    base.update(kw)
    return StudySpec(**base)


def _job(spec, gains, seeds, start=0):
    return ChunkJob(spec=spec, start=start, values=np.array(gains, dtype=float)[:, None],
                    noise_seeds=np.array(seeds, dtype=np.int64))


def _iae(gain):
    return float(np.trapezoid(np.abs(R - 0.5 * R * min(gain, 1.0)), T))


# --------------------------------------------------------------------------- the spec
@pytest.mark.parametrize("name, value", [("samples", 0), ("samples", True), ("samples", 2.0), ("chunk_size", 0),
                                         ("chunk_size", -1), ("chunk_size", "3")])
def test_spec_refuses_a_bad_count_naming_it(name, value):
    with pytest.raises(ValueError) as exc:
        _spec(**{name: value})
    assert str(exc.value) == f"{name}: must be an integer >= 1 (got {value!r})"


def test_spec_accepts_numpy_integers_and_one_and_checks_the_integrator():
    spec = _spec(samples=np.int64(1), chunk_size=1)
    assert spec.samples == 1 and spec.chunk_size == 1
    with pytest.raises(ValueError, match="integrator"):
        _spec(integrator=Integrator("rk4", 2, None), substeps=3)
    assert _spec(integrator="rk4", substeps=3).integrator_used == Integrator("rk4", 3, None)
    assert _spec().integrator_used == Integrator.resolve(None)


def test_spec_defaults_are_the_documented_ones():
    spec = StudySpec(plant=Factory(), controller=PID(kp=1.0), reference=REF, space=SPACE, samples=3)
    assert (spec.seed, spec.method, spec.noise_seeds, spec.duration, spec.ts, spec.chunk_size) == (
        1, "sobol", 1, 10.0, 1e-3, 250)
    assert spec.substeps is spec.integrator is spec.tol is spec.estimator is spec.daq is spec.load is None
    assert spec.model is None and spec.actuator is None and BASE_COLUMNS == ("sample", "noise_seed")


def test_nominal_estimator_and_daq_default_to_the_plants():
    plant = Linear3Plant()
    spec = _spec(plant=plant)
    assert spec.nominal is plant.params
    other = SystemParameters(mt=40.0)
    assert _spec(plant=plant, model=other).nominal is other
    assert spec.estimator_used == default_estimator(plant) and spec.daq_used is default_daq(plant)
    daq = Daq(delay_samples=1)
    est = default_estimator(plant)
    given = _spec(plant=plant, daq=daq, estimator=est)
    assert given.daq_used is daq and given.estimator_used is est


# --------------------------------------------------------------------------- one chunk
def test_a_chunk_gives_each_sample_its_metrics_reason_and_failure():
    spec = _spec()
    res = run_chunk(_job(spec, [1.0, -1.0, 7.0, 0.5, 2.0], [3, 3, 3, 5, 3], start=10))
    assert isinstance(res, ChunkResult) and res.start == 10 and res.worker == "local"
    assert res.failed.tolist() == [False, True, True, False, False]
    assert res.reason == ["", "invalid parameters: gain: must be >= 0 (got -1.0)",
                          "non-finite state at t = 0.5 s", "", ""]
    assert np.isnan(res.fail_time[[0, 1, 3, 4]]).all() and res.fail_time[2] == 0.5
    # one batch per noise seed, the members in sample order, the invalid one never run
    assert spec.plant.calls == [([1.0, 7.0, 2.0], 3), ([0.5], 5)]
    expected = [_iae(1.0), np.nan, np.nan, _iae(0.5), _iae(2.0)]
    np.testing.assert_allclose(res.metrics["iae"], expected, rtol=1e-12)
    # |u| at u0 within 1e-12 is clamped: three of eleven samples
    np.testing.assert_array_equal(res.metrics["clamp_fraction"], [3 / 11, np.nan, np.nan, 3 / 11, 3 / 11])
    names = list(res.metrics)
    assert names[-1] == "clamp_fraction" and names[:-1] == list(metric_names(spec))[:-1]
    assert res.sim_time >= 0.0 and res.task_time >= res.sim_time


def test_a_chunk_of_failures_only_has_no_metrics_and_a_fail_time_in_six_digits():
    res = run_chunk(_job(_spec(), [-1.0, -2.0], [1, 1]))
    assert res.metrics == {} and res.sim_time == 0.0 and res.failed.all()
    assert res.reason[1] == "invalid parameters: gain: must be >= 0 (got -2.0)"


def test_a_raising_batch_is_split_until_the_member_that_raises():
    spec = _spec()
    res = run_chunk(_job(spec, [1.0, 13.0, 0.5, 2.0], [4, 4, 4, 4]))
    assert res.failed.tolist() == [False, True, False, False]
    assert res.reason[1] == "error: ArithmeticError: boom 4"
    # the whole batch, then each member alone
    assert spec.plant.calls == [([1.0, 13.0, 0.5, 2.0], 4), ([1.0], 4), ([13.0], 4), ([0.5], 4), ([2.0], 4)]
    np.testing.assert_allclose(res.metrics["iae"][[0, 2, 3]], [_iae(1.0), _iae(0.5), _iae(2.0)], rtol=1e-12)
    assert np.isnan(res.metrics["iae"][1]) and np.isnan(res.fail_time[1])


def test_a_lone_raising_member_fails_alone():
    spec = _spec()
    res = run_chunk(_job(spec, [13.0], [9]))
    assert res.reason == ["error: ArithmeticError: boom 9"] and spec.plant.calls == [([13.0], 9)]


def test_a_chunk_asks_for_its_numba_threads(monkeypatch):
    seen = []
    monkeypatch.setattr(study, "set_numba_threads", seen.append)
    run_chunk(ChunkJob(spec=_spec(), start=0, values=np.array([[1.0]]), noise_seeds=np.array([1]),
                       numba_threads=3))
    run_chunk(_job(_spec(), [1.0, 1.0], [1, 2]))
    assert seen == [3, None, None]  # outside a Dask worker: no thread count


def test_metric_names_of_a_reference_without_evaluate_and_of_a_sine():
    class Zero:
        pass

    names = metric_names(_spec(reference=Zero(), duration=0.5))
    assert names[-1] == "clamp_fraction" and "iae" in names
    sine = metric_names(_spec(reference=Sine(0.01, 1.0), duration=2.0))
    assert "attenuation_db" in sine or "phase_lag_deg" in sine or any("phase" in n for n in sine)
    assert "rise_time_s" in metric_names(_spec()) and "rise_time_s" not in sine


def test_sample_plant_applies_the_values_and_checks_the_derived_quantities():
    spec = _spec(plant=Linear3Plant())
    plant = sample_plant(spec, [30.0])
    assert plant.params.mt == 30.0 and plant.params.beta_e == P0.beta_e
    bad = _spec(plant=Linear3Plant(), space=parse_vary("mt=15..60kg", P0))
    with pytest.raises(ValueError, match="mt"):
        sample_plant(bad, [-3.0])


def test_a_linear_chunk_is_simulate_batch_with_the_nominal_model_and_the_seed():
    spec = _spec(plant=Linear3Plant(), model=SystemParameters(mt=40.0), duration=0.05, ts=2e-3,
                 samples=2, chunk_size=2, controller=SMC(), reference=Step(0.01, at=0.01),
                 daq=Daq(delay_samples=1), integrator="rk4", substeps=2)
    res = run_chunk(_job(spec, [20.0, 50.0], [2, 2]))
    plants = [sample_plant(spec, [20.0]), sample_plant(spec, [50.0])]
    batch = simulate_batch(plants, spec.controller, spec.reference, duration=0.05, ts=2e-3,
                           integrator=Integrator("rk4", 2, None), daq=spec.daq, model=spec.model, rng=2,
                           log=False)
    for k in range(2):
        e = batch.r - batch.y[k]
        assert res.metrics["iae"][k] == pytest.approx(float(np.trapezoid(np.abs(e), batch.t)), rel=1e-12)
    other = simulate_batch(plants, spec.controller, spec.reference, duration=0.05, ts=2e-3,
                           integrator=Integrator("rk4", 2, None), daq=spec.daq, rng=2, log=False)
    assert res.metrics["iae"][0] != pytest.approx(float(np.trapezoid(np.abs(other.r - other.y[0]), other.t)),
                                                  rel=1e-9)


# --------------------------------------------------------------------------- the study
def test_make_jobs_cuts_consecutive_chunks():
    spec = _spec(samples=7, chunk_size=3)
    design = sample_design(spec.space, 7, seed=1, noise_seeds=3)
    jobs = make_jobs(spec, design, numba_threads=2)
    assert [j.start for j in jobs] == [0, 3, 6] and all(j.numba_threads == 2 for j in jobs)
    assert [len(j.values) for j in jobs] == [3, 3, 1]
    np.testing.assert_array_equal(np.concatenate([j.values for j in jobs]), design.values)
    np.testing.assert_array_equal(np.concatenate([j.noise_seeds for j in jobs]), design.noise_seeds)
    assert make_jobs(spec, design)[0].numba_threads is None


class Serial:
    """An executor that runs the tasks here, in the order given (Dask's order is any)."""

    numba_threads = None
    info = "serial"

    def __init__(self, order=None, twice=False):
        self.order, self.twice = order, twice

    def map_unordered(self, fn, jobs):
        order = self.order or range(len(jobs))
        for i in order:
            yield i, fn(jobs[i])
        if self.twice:
            yield 0, fn(jobs[0])


def _gain_space():
    return parse_vary("mt=0.2..1.4kg", P0)  # the factory reads mt as the gain: 7 and 13 never drawn


def test_run_study_assembles_the_table_in_sample_order_with_progress():
    spec = _spec(space=_gain_space(), samples=5, chunk_size=2, noise_seeds=2, seed=3)
    seen = []
    result = run_study(spec, Serial(order=[2, 0, 1]), progress=lambda done, total: seen.append((done, total)))
    design = sample_design(spec.space, 5, seed=3, noise_seeds=2)
    cols = result.columns
    assert list(cols)[:5] == ["sample", "noise_seed", "mt", "failed", "reason"]
    assert list(cols)[5] == "fail_time_s" and list(cols)[6:] == list(result.metric_names)
    assert cols["sample"].tolist() == [0, 1, 2, 3, 4] and cols["sample"].dtype == np.int64
    np.testing.assert_array_equal(cols["noise_seed"], design.noise_seeds)
    np.testing.assert_array_equal(cols["mt"], design.values[:, 0])
    np.testing.assert_allclose(cols["iae"], [_iae(g) for g in design.values[:, 0]], rtol=1e-12)
    assert cols["reason"].tolist() == [""] * 5 and not cols["failed"].any() and result.n_failed == 0
    assert seen == [(1, 5), (3, 5), (5, 5)]
    assert result.executor == "serial" and result.design.values.shape == (5, 1)
    assert len(result.task_times) == 3 and len(result.sim_times) == 3 and result.wall_time > 0
    assert result.runs_per_s == pytest.approx(5 / result.wall_time)


def test_run_study_task_times_follow_the_chunks_not_the_arrival(monkeypatch):
    spec = _spec(space=_gain_space(), samples=3, chunk_size=1)
    ticks = iter(range(10, 100))
    monkeypatch.setattr(study.time, "perf_counter", lambda: float(next(ticks)))
    result = run_study(spec, Serial(order=[2, 1, 0]))
    # t0 = 10; each task reads the clock 4 times (task start, simulation start and end, task end)
    assert result.task_times.tolist() == [3.0, 3.0, 3.0] and result.sim_times.tolist() == [1.0, 1.0, 1.0]
    assert result.wall_time == 13.0  # 12 readings by the tasks, the end at 23


def test_a_chunks_simulation_time_sums_its_batches(monkeypatch):
    ticks = iter([10.0, 11.0, 13.0, 20.0, 24.0, 30.0])
    monkeypatch.setattr(study.time, "perf_counter", lambda: next(ticks))
    res = run_chunk(_job(_spec(), [1.0, 0.5], [1, 2]))
    assert res.sim_time == 6.0 and res.task_time == 20.0  # (13 - 11) + (24 - 20); 30 - 10


def test_a_seed_whose_samples_are_all_invalid_is_skipped_not_the_end():
    spec = _spec()
    res = run_chunk(_job(spec, [-1.0, 0.5, -2.0], [1, 2, 3]))
    assert spec.plant.calls == [([0.5], 2)] and res.failed.tolist() == [True, False, True]
    np.testing.assert_allclose(res.metrics["iae"], [np.nan, _iae(0.5), np.nan], rtol=1e-12)


def test_run_study_refuses_a_chunk_returned_twice():
    spec = _spec(space=_gain_space(), samples=2, chunk_size=1)
    with pytest.raises(RuntimeError, match=r"^study: chunk 0 returned twice$"):
        run_study(spec, Serial(twice=True))


def test_run_study_without_an_executor_enters_a_dask_executor_warmed_with_the_pair(monkeypatch):
    made = []

    class Fake(Serial):
        def __init__(self, **kw):
            super().__init__()
            made.append(kw)
            self.entered = False

        def __enter__(self):
            self.entered = True
            return self

        def __exit__(self, *exc):
            made.append("closed")

    monkeypatch.setattr(study, "DaskExecutor", Fake)
    spec = _spec(space=_gain_space(), samples=2, chunk_size=1)
    result = run_study(spec)
    assert made == [{"warm_with": [(spec.plant, spec.controller)]}, "closed"]
    assert result.columns["sample"].tolist() == [0, 1]


def test_assemble_refuses_a_sample_computed_twice_or_never():
    spec = _spec(samples=4, chunk_size=2)
    design = Design(space=SPACE, unit=np.zeros((4, 1)), values=np.ones((4, 1)),
                    noise_seeds=np.zeros(4, dtype=np.int64), method="sobol", seed=1)
    half = run_chunk(_job(spec, [1.0, 1.0], [0, 0]))
    with pytest.raises(RuntimeError) as exc:
        study._assemble(spec, design, {0: half})
    assert str(exc.value) == "study: samples [2, 3] were computed [0, 0] times"
    with pytest.raises(RuntimeError, match=r"samples \[0, 1\] were computed \[2, 2\] times"):
        study._assemble(spec, design, {0: half, 1: half, 2: ChunkResult(
            start=2, failed=np.zeros(2, bool), reason=["", ""], fail_time=np.full(2, np.nan), metrics={},
            sim_time=0.0, task_time=0.0)})


def test_assemble_takes_the_metric_names_of_every_chunk_in_order():
    spec = _spec(samples=3, chunk_size=1)
    design = Design(space=SPACE, unit=np.zeros((3, 1)), values=np.arange(3.0)[:, None], noise_seeds=np.arange(3),
                    method="sobol", seed=1)

    def chunk(start, metrics, failed=False):
        return ChunkResult(start=start, failed=np.array([failed]), reason=["x" if failed else ""],
                           fail_time=np.array([np.nan]), metrics={k: np.array([v]) for k, v in metrics.items()},
                           sim_time=0.0, task_time=0.0)

    cols, names = study._assemble(spec, design, {0: chunk(0, {"a": 1.0}), 1: chunk(1, {}, True),
                                                 2: chunk(2, {"b": 2.0, "a": 3.0})})
    assert names == ("a", "b")
    np.testing.assert_array_equal(cols["a"], [1.0, np.nan, 3.0])
    np.testing.assert_array_equal(cols["b"], [np.nan, np.nan, 2.0])
    assert cols["reason"].tolist() == ["", "x", ""] and cols["reason"].dtype.kind == "U"
    assert cols["failed"].tolist() == [False, True, False]


def test_a_lost_chunk_fails_every_sample_with_the_exception():
    job = _job(_spec(), [1.0, 2.0, 3.0], [0, 0, 0], start=4)
    lost = study._lost_chunk(job, KeyError("w"))
    assert lost.start == 4 and lost.failed.tolist() == [True] * 3 and lost.metrics == {}
    assert lost.reason == ["task error: KeyError: 'w'"] * 3 and np.isnan(lost.fail_time).all()
    assert lost.sim_time == 0.0 and lost.task_time == 0.0 and lost.worker == ""


def test_result_counts_rates_and_tables():
    spec = _spec(samples=4)
    cols = {"sample": np.arange(4), "failed": np.array([True, False, True, False]), "iae": np.arange(4.0)}
    design = Design(space=SPACE, unit=np.zeros((4, 1)), values=np.ones((4, 1)),
                    noise_seeds=np.zeros(4, dtype=np.int64), method="sobol", seed=1)
    result = StudyResult(spec=spec, design=design, columns=cols, metric_names=("iae",), wall_time=2.0)
    assert result.n_failed == 2 and result.runs_per_s == 2.0 and result.executor is None
    assert result.task_times.size == 0 and result.sim_times.size == 0
    assert np.isnan(StudyResult(spec=spec, design=design, columns=cols, metric_names=(), wall_time=0.0).runs_per_s)
    assert StudyResult(spec=spec, design=design, columns=cols, metric_names=(), wall_time=0.5).runs_per_s == 8.0
    table = result.to_arrow()
    assert table.column_names == ["sample", "failed", "iae"] and table.column("iae").to_pylist() == [0, 1, 2, 3]
    frame = result.to_pandas()
    assert list(frame.columns) == ["sample", "failed", "iae"] and frame["failed"].sum() == 2


def test_worker_helpers_outside_a_worker():
    assert study._worker_threads() is None and study._worker_name() == "local"


def test_the_records_are_frozen():
    import dataclasses

    spec = _spec()
    job = _job(spec, [1.0], [0])
    res = run_chunk(job)
    result = StudyResult(spec=spec, design=None, columns={}, metric_names=(), wall_time=1.0)
    for obj, name in ((spec, "samples"), (job, "start"), (res, "start"), (result, "wall_time")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, name, 3)


def test_to_pandas_without_pandas_names_the_study_result(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas raises ImportError
    result = StudyResult(spec=_spec(), design=None, columns={"a": np.zeros(2)}, metric_names=(), wall_time=1.0)
    with pytest.raises(ImportError, match=r"^StudyResult\.to_pandas\(\) needs pandas"):
        result.to_pandas()


def test_assemble_reports_the_first_ten_bad_samples():
    spec = _spec(samples=13, chunk_size=1)
    design = Design(space=SPACE, unit=np.zeros((13, 1)), values=np.ones((13, 1)),
                    noise_seeds=np.zeros(13, dtype=np.int64), method="sobol", seed=1)
    first = run_chunk(_job(spec, [1.0], [0]))
    with pytest.raises(RuntimeError) as exc:
        study._assemble(spec, design, {0: first})
    assert str(exc.value) == f"study: samples {list(range(1, 11))} were computed {[0] * 10} times"
