"""Robustness studies on real Dask clusters (loopback only): determinism and the --scheduler path."""

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from ehservo.cli import main
from ehservo.control import SMC
from ehservo.model.bench import BenchPlant
from ehservo.robust.design import sample_design
from ehservo.robust.executor import DaskExecutor
from ehservo.robust.study import StudySpec, make_jobs, run_chunk, run_study
from ehservo.robust.uncertainty import parse_vary
from ehservo.sim.signals import Step

# failed rows on purpose: on the bench a bulk modulus above about 1.1 GPa puts the RK4
# sub-step beyond its stability limit (an invalid draw, e.g. a negative mass, is refused
# by --vary itself since issue 20)
VARY = "mt=normal(25kg, 5kg),beta_e=0.5..2GPa"
SAMPLES = 12


@pytest.fixture(scope="module")
def spec():
    plant = BenchPlant()
    return StudySpec(plant=plant, controller=SMC(), reference=Step(0.02, at=0.2),
                     space=parse_vary(VARY, plant.params, plant.bench), samples=SAMPLES, seed=5,
                     noise_seeds=3, duration=1.0, integrator="rk4")  # RK4 x10 fails the stiff draws


def _same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert x.dtype.kind == y.dtype.kind and x.shape == y.shape == (SAMPLES,), k
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), k  # bit for bit, NaN included
        else:
            assert np.array_equal(x, y), k


@pytest.fixture(scope="module")
def two_workers(spec):
    """The study on the default in-process cluster (two worker processes), chunks of 3."""
    with DaskExecutor(workers=2, warm_with=[(spec.plant, spec.controller)]) as ex:
        result = run_study(dataclasses.replace(spec, chunk_size=3), ex)
        assert ex.info.n_workers == 2 and ex.info.address.startswith("tcp://127.0.0.1:")
    assert len(result.task_times) == 4
    return result


def test_same_table_whatever_the_workers_and_chunks(spec, two_workers):
    with DaskExecutor(workers=1, warm_with=[(spec.plant, spec.controller)]) as ex:
        one = run_study(dataclasses.replace(spec, chunk_size=5), ex)
        assert ex.info.n_workers == 1
    _same(one.columns, two_workers.columns)
    # and the same as one chunk run in this process
    design = sample_design(spec.space, SAMPLES, seed=spec.seed, noise_seeds=spec.noise_seeds)
    direct = run_chunk(make_jobs(dataclasses.replace(spec, chunk_size=SAMPLES), design)[0])
    assert np.array_equal(direct.metrics["iae"], one.columns["iae"], equal_nan=True)
    # the sample has invalid draws (negative mass): counted, kept, with their parameters
    failed = one.columns["failed"]
    assert failed.any() and np.all(one.columns["beta_e"][failed] > 1.0e9)
    assert one.n_failed == int(failed.sum()) and len(one.columns["sample"]) == SAMPLES
    assert len(set(one.columns["noise_seed"].tolist())) == 3


def test_scheduler_path_matches_the_in_process_cluster(tmp_path, capsys, two_workers):
    import os

    import psutil
    from distributed import Client, LocalCluster

    cluster = LocalCluster(processes=True, n_workers=2, threads_per_worker=1, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0")
    try:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        with pytest.raises(SystemExit) as exc:
            main(["robustness", "--plant", "bench", "--integrator", "rk4", "--controller", "smc", "--vary", VARY,
                  "--samples", str(SAMPLES), "--seed", "5", "--noise-seeds", "3", "--duration", "1",
                  "--reference", "step:final=20mm,at=0.2s", "--chunk-size", "4", "--worst", "2",
                  "--quiet", "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "remote")])
        out, err = capsys.readouterr()
        assert exc.value.code == 0, err
        assert "on 2 workers" in out
    finally:
        cluster.close()
    assert cluster.status.name == "closed" and len(pids) == 2
    assert not any(psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
                   for pid in pids)
    remote = pq.read_table(tmp_path / "remote" / "samples.parquet").to_pydict()
    _same({k: np.array(v) for k, v in remote.items()}, two_workers.columns)
    summary = json.loads((tmp_path / "remote" / "summary.json").read_text())
    assert summary["executor"]["kind"] == "remote" and summary["executor"]["n_workers"] == 2
    assert summary["samples"] == SAMPLES and summary["failed"] == two_workers.n_failed > 0
    assert "--scheduler tcp://127.0.0.1:" in summary["command"] and " --quiet " in summary["command"]
    assert "False" not in summary["command"]


def test_local_workers_log_only_critical_events():
    """A SIGTERM'd robustness left a worker's heartbeat traceback on the terminal (its
    scheduler had gone): the local workers' distributed loggers are set to CRITICAL."""
    import logging

    def _worker_log_level() -> int:
        # defined here so cloudpickle ships it by value: a worker cannot import the
        # ``tests`` package when the suite runs from a fresh checkout (CI failed on it)
        import logging

        return logging.getLogger("distributed.worker").getEffectiveLevel()

    with DaskExecutor(workers=1, warm=False) as ex:
        levels = ex.client.run(_worker_log_level)
    assert list(levels.values()) == [logging.CRITICAL]
