"""robust/executor.py pinned (issue 25): the address rules at their edges (whole messages), the
numba thread count, the warm-up's pairs, ExecutorInfo's JSON, and DaskExecutor's life cycle on
fakes of ``distributed.Client`` / ``LocalCluster`` / ``as_completed`` (the arguments it starts a
cluster with, the warm-up, the info, the close on failure, the results as tasks end). The real
loopback clusters are tests/test_robust_dask.py's."""

from __future__ import annotations

import logging
import os

import distributed
import numba
import pytest

from ehservo.robust import executor
from ehservo.robust.executor import DaskExecutor, ExecutorInfo, check_address, set_numba_threads, warm_up

EXAMPLE = "tcp://127.0.0.1:8786"


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "tls://h:1", "ucx://h:65535", "ws://h:80",
                                     "wss://[::1]:443"])
def test_valid_addresses_come_back(address):
    assert check_address(address) == address


@pytest.mark.parametrize("address, message", [
    ("inproc://10.0.0.1/1/2", f"scheduler: inproc://10.0.0.1/1/2 is a scheduler inside another process; give a "
                              f"network address such as {EXAMPLE}"),
    ("127.0.0.1:8786", f"scheduler: must be an address such as {EXAMPLE} (got '127.0.0.1:8786')"),
    (8786, f"scheduler: must be an address such as {EXAMPLE} (got 8786)"),
    ("http://h:1", f"scheduler: must be an address such as {EXAMPLE} (got 'http://h:1')"),
    ("tcp://h", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} (got 'tcp://h')"),
    ("tcp://:8786", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} "
                    f"(got 'tcp://:8786')"),
    ("tcp://h:", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} (got 'tcp://h:')"),
    ("tcp://h:0", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} (got 'tcp://h:0')"),
    ("tcp://h:65536", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} "
                      f"(got 'tcp://h:65536')"),
    ("tcp://h:8x", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} "
                   f"(got 'tcp://h:8x')"),
    # a path or a second scheme in the host: refused here, not by Dask after a 30 s timeout
    ("tcp://a://b:1", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} "
                      f"(got 'tcp://a://b:1')"),
    ("tcp://a/b:1", f"scheduler: must be SCHEME://HOST:PORT with a port 1-65535, such as {EXAMPLE} "
                    f"(got 'tcp://a/b:1')"),
])
def test_invalid_addresses_are_refused_with_the_rule(address, message):
    with pytest.raises(ValueError) as exc:
        check_address(address)
    assert str(exc.value) == message


def test_numba_threads_are_clipped_to_the_pool(monkeypatch):
    seen = []
    monkeypatch.setattr(numba, "set_num_threads", seen.append)
    monkeypatch.setattr(numba, "get_num_threads", lambda: 7)
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 4)
    assert set_numba_threads(None) == 7 and seen == []
    assert set_numba_threads(2) == 2 and set_numba_threads(9) == 4 and set_numba_threads(4) == 4
    assert set_numba_threads(0) == 1 and set_numba_threads(-3) == 1 and set_numba_threads(2.7) == 2
    assert seen == [2, 4, 4, 1, 1, 2]


def test_warm_up_runs_each_pair_or_lets_a_factory_warm_itself(monkeypatch):
    import ehservo.sim.simulation as simulation

    runs, threads, warmed = [], [], []
    monkeypatch.setattr(executor, "set_numba_threads", threads.append)
    monkeypatch.setattr(simulation, "simulate_batch", lambda plants, ctrl, ref, **kw: runs.append(
        (plants, ctrl, ref, kw)))

    class Factory:
        def warm_up(self, controller):
            warmed.append(controller)

    seconds = warm_up(3, [("plant", "ctrl"), (Factory(), "c2")])
    assert seconds >= 0.0 and threads == [3] and warmed == ["c2"]
    ((plants, ctrl, ref, kw),) = runs
    assert plants == ["plant", "plant"] and ctrl == "ctrl"
    assert ref.to_dict() == {"kind": "step", "final": 0.001, "at": 0.0, "initial": 0.0}
    assert kw == {"duration": 0.004, "ts": 1e-3}
    runs.clear()
    warm_up()
    ((plants, ctrl, ref, kw),) = runs
    assert [p.name for p in plants] == ["linear3", "linear3"] and ctrl.name == "pid" and ctrl.kp == 1.0
    assert threads[-1] is None


def test_warm_up_really_runs_the_default_pair():
    assert warm_up(None) > 0.0


def test_info_to_dict_names_the_threads_per_task():
    info = ExecutorInfo(kind="local", address="tcp://127.0.0.1:1", n_workers=2, nthreads=4, numba_threads=1,
                        startup_s=1.5, warmup_s={"client": 0.5})
    assert info.to_dict() == {"kind": "local", "address": "tcp://127.0.0.1:1", "n_workers": 2, "nthreads": 4,
                              "numba_threads_per_task": 1, "startup_s": 1.5, "warmup_s": {"client": 0.5}}
    assert ExecutorInfo("remote", "a", 1, 1, None, 0.0).warmup_s == {}


def test_worker_logs_are_quietened():
    log = logging.getLogger("distributed")
    keep = log.level
    try:
        executor.quiet_worker_logs()
        assert log.level == logging.CRITICAL
    finally:
        log.setLevel(keep)


@pytest.mark.parametrize("kw, message", [
    ({"workers": 2, "scheduler": EXAMPLE}, "workers: size a local cluster only; a --scheduler has its own workers"),
    ({"workers": 0}, "workers: must be an integer >= 1 (got 0)"),
    ({"workers": True}, "workers: must be an integer >= 1 (got True)"),
    ({"workers": 2.0}, "workers: must be an integer >= 1 (got 2.0)"),
    ({"scheduler": "h:1"}, f"scheduler: must be an address such as {EXAMPLE} (got 'h:1')"),
])
def test_bad_executor_options_name_the_option(kw, message):
    with pytest.raises(ValueError) as exc:
        DaskExecutor(**kw)
    assert str(exc.value) == message


def test_executor_defaults():
    ex = DaskExecutor(workers=1)
    assert (ex.scheduler, ex.workers, ex.warm, ex.warm_with, ex.client, ex.cluster, ex.info, ex.numba_threads) == (
        None, 1, True, None, None, None, None, None)
    ex = DaskExecutor(scheduler=EXAMPLE, warm=False, numba_threads=3, warm_with=(("p", "c"),))
    assert ex.scheduler == EXAMPLE and ex.warm is False and ex.numba_threads == 3 and ex.warm_with == [("p", "c")]


# --------------------------------------------------------------------------- a fake distributed
class Log:
    def __init__(self):
        self.events = []


class FakeCluster:
    def __init__(self, log, **kw):
        self.log, self.kw = log, kw
        self.scheduler_address = "tcp://127.0.0.1:4242"
        log.events.append(("cluster", kw))

    def close(self):
        self.log.events.append("cluster closed")


class FakeFuture:
    def __init__(self, key, fn, job):
        self.key, self.fn, self.job, self.released = key, fn, job, False

    def result(self):
        return self.fn(self.job)

    def release(self):
        self.released = True


class FakeClient:
    def __init__(self, log, workers, target, **kw):
        self.log, self.workers = log, workers
        log.events.append(("client", target, kw))
        self.futures = []

    def run(self, fn, *args):
        self.log.events.append(("run", fn.__name__, args))
        return {"tcp://w1": 0.25, "tcp://w2": 0.5} if fn is executor.warm_up else None

    def scheduler_info(self, n_workers=None):
        self.log.events.append(("scheduler_info", n_workers))
        return {"workers": self.workers}

    def map(self, fn, jobs, pure=True):
        self.log.events.append(("map", pure))
        self.futures = [FakeFuture(f"k{i}", fn, job) for i, job in enumerate(jobs)]
        return self.futures

    def close(self):
        self.log.events.append("client closed")


@pytest.fixture
def fake(monkeypatch):
    log = Log()
    state = {"workers": {"tcp://w1": {"nthreads": 1}, "tcp://w2": {"nthreads": 3}}}
    monkeypatch.setattr(distributed, "LocalCluster", lambda **kw: FakeCluster(log, **kw))
    monkeypatch.setattr(distributed, "Client", lambda target, **kw: FakeClient(log, state["workers"], target, **kw))
    monkeypatch.setattr(distributed, "as_completed", lambda futures: list(reversed(futures)))
    monkeypatch.setattr(executor, "warm_up", _fake_warm_up(log))
    log.state = state
    return log


def _fake_warm_up(log):
    def warm_up(threads, pairs):
        log.events.append(("warm here", threads, pairs))
        return 1.5
    warm_up.__name__ = "warm_up"
    return warm_up


def test_a_local_cluster_is_started_on_loopback_sized_and_warmed(fake, monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    pairs = [("p", "c")]
    with DaskExecutor(workers=2, warm_with=pairs) as ex:
        assert ex.numba_threads == 2
        events = list(fake.events)
        assert events[0] == ("warm here", None, pairs)
        assert events[1] == ("cluster", {"n_workers": 2, "threads_per_worker": 1, "processes": True,
                                         "host": "127.0.0.1", "dashboard_address": "127.0.0.1:0",
                                         "env": {"OPENBLAS_NUM_THREADS": "2", "NUMBA_NUM_THREADS": "2"}})
        assert events[2][0] == "client" and isinstance(events[2][1], FakeCluster) and events[2][2] == {}
        assert events[3] == ("run", "quiet_worker_logs", ())
        assert events[4] == ("run", "warm_up", (2, pairs))
        assert events[5] == ("scheduler_info", -1)
        info = ex.info
        assert (info.kind, info.address, info.n_workers, info.nthreads, info.numba_threads) == (
            "local", "tcp://127.0.0.1:4242", 2, 4, 2)
        assert info.warmup_s == {"client": 1.5, "tcp://w1": 0.25, "tcp://w2": 0.5} and info.startup_s >= 0.0
    assert fake.events[-2:] == ["client closed", "cluster closed"]
    assert ex.client is None and ex.cluster is None


def test_a_local_cluster_defaults_to_one_worker_per_core(fake, monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 3)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with DaskExecutor(warm=False) as ex:
        assert ex.numba_threads == 1 and ex.info.warmup_s == {}
    (cluster,) = [e for e in fake.events if e[0] == "cluster"]
    assert cluster[1]["n_workers"] == 3
    assert cluster[1]["env"] == {"OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    assert not [e for e in fake.events if e[0] in ("warm here",) or e == ("run", "warm_up", (1, None))]
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    with DaskExecutor(warm=False, numba_threads=5) as ex:
        assert ex.numba_threads == 5
    assert [e for e in fake.events if e[0] == "cluster"][-1][1]["n_workers"] == 1
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    with DaskExecutor(workers=4, warm=False) as ex:
        assert ex.numba_threads == 1  # never 0


def test_a_remote_scheduler_is_joined_not_started(fake):
    with DaskExecutor(scheduler=EXAMPLE, numba_threads=2) as ex:
        assert ex.cluster is None
    assert fake.events[0] == ("client", EXAMPLE, {"timeout": "30s"})
    assert fake.events[1] == ("run", "warm_up", (2, None))
    assert not [e for e in fake.events if e[0] in ("cluster", "warm here")]
    assert (ex.info.kind, ex.info.address, ex.info.n_workers, ex.info.nthreads) == ("remote", EXAMPLE, 2, 4)
    assert ex.info.warmup_s == {"tcp://w1": 0.25, "tcp://w2": 0.5} and fake.events[-1] == "client closed"


def test_a_scheduler_without_workers_is_refused_and_closed(fake):
    fake.state["workers"].clear()
    with pytest.raises(ValueError) as exc:
        DaskExecutor(scheduler=EXAMPLE, warm=False).__enter__()
    assert str(exc.value) == f"scheduler: {EXAMPLE} has no workers"
    assert fake.events[-1] == "client closed"


def test_close_twice_and_without_enter():
    ex = DaskExecutor(workers=1)
    ex.close()
    ex.close()
    assert ex.client is None and ex.cluster is None


def test_map_unordered_yields_indices_results_and_exceptions_then_releases(fake):
    def fn(job):
        if job == "bad":
            raise KeyError("lost")
        return job * 2

    with DaskExecutor(scheduler=EXAMPLE, warm=False) as ex:
        got = list(ex.map_unordered(fn, ("a", "bad", "c")))
        futures = ex.client.futures
    assert got[0] == (2, "cc") and got[2] == (0, "aa")
    assert got[1][0] == 1 and isinstance(got[1][1], KeyError)
    assert ("map", False) in fake.events and all(f.released for f in futures)


def test_map_unordered_needs_the_context():
    with pytest.raises(RuntimeError) as exc:
        list(DaskExecutor(workers=1).map_unordered(str, [1]))
    assert str(exc.value) == "executor: use it as a context manager (with DaskExecutor() as ex: ...)"


def test_warm_up_goes_on_after_a_factory_and_times_itself(monkeypatch):
    import ehservo.sim.simulation as simulation

    runs, warmed = [], []
    monkeypatch.setattr(executor, "set_numba_threads", lambda n: n)
    monkeypatch.setattr(simulation, "simulate_batch", lambda plants, ctrl, ref, **kw: runs.append(ctrl))
    ticks = iter([10.0, 12.5])
    monkeypatch.setattr(executor.time, "perf_counter", lambda: next(ticks))

    class Factory:
        def warm_up(self, controller):
            warmed.append(controller)

    assert warm_up(None, [(Factory(), "c1"), ("plant", "c2"), (Factory(), "c3")]) == 2.5
    assert warmed == ["c1", "c3"] and runs == ["c2"]


def test_the_startup_time_is_from_enter_to_the_info(fake, monkeypatch):
    ticks = iter([100.0, 104.0])
    monkeypatch.setattr(executor.time, "perf_counter", lambda: next(ticks))
    with DaskExecutor(scheduler=EXAMPLE, warm=False) as ex:
        assert ex.info.startup_s == 4.0


def test_the_info_is_frozen():
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        ExecutorInfo("local", "a", 1, 1, None, 0.0).n_workers = 2
