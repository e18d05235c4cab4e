"""The reused output memory of simulate_batch (ehservo.sim.blocks): never shared while in use."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from ehservo.control import PID
from ehservo.model.linear import Linear3Plant
from ehservo.sim.blocks import BlockPool
from ehservo.sim.signals import Step
from ehservo.sim.simulation import simulate, simulate_batch


def test_a_block_is_handed_out_again_only_when_nothing_refers_to_it():
    pool = BlockPool(2**20)
    a = pool.take((2, 4))
    view = a[1]  # a view keeps the block in use
    b = pool.take((2, 4))
    assert not np.shares_memory(a, b)
    first = id(a)
    del a
    c = pool.take((2, 4))
    assert id(c) != first and not np.shares_memory(c, view)
    del view
    assert id(pool.take((2, 4))) == first
    assert pool.take((3, 4)).shape == (3, 4)  # another shape: another block


def test_the_pool_keeps_at_most_max_bytes():
    pool = BlockPool(1000)
    big = pool.take((200,))  # 1600 bytes: handed out, not kept
    assert big.shape == (200,) and pool.nbytes == 0
    kept = [pool.take((50,)) for _ in range(3)]  # 400 bytes each: two fit
    assert pool.nbytes == 800
    del kept
    pool.take((100,))  # 800 bytes: the free blocks make room
    assert pool.nbytes <= 1000
    with pytest.raises(ValueError, match="max_bytes"):
        BlockPool(-1)


def test_results_alive_never_share_memory_and_match_fresh_runs():
    plant, ref = Linear3Plant(), Step(final=0.02, at=0.1)
    gains = [PID(kp=k, ki=1.0) for k in (2.0, 4.0, 6.0)]
    first = simulate_batch(plant, gains, ref, duration=1.0)
    second = simulate_batch(plant, gains[::-1], ref, duration=1.0)
    assert not np.shares_memory(first.y, second.y) and not np.shares_memory(first.u, second.u)
    assert np.array_equal(first.y[0], second.y[2])
    fresh = simulate(plant, gains[1], ref, duration=1.0)
    assert np.array_equal(first.y[1], fresh.y) and np.array_equal(first.u[1], fresh.u)


def test_a_reused_block_gives_nan_after_a_failure():
    """The loop writes every sample of a failed run (NaN from the failure): nothing stale survives."""
    plant, ref = Linear3Plant(), Step(final=0.02, at=0.1)
    ok = simulate_batch(plant, [PID(kp=5.0)] * 2, ref, duration=1.0)
    block = id(ok.y.base)  # the pool keeps the object alive: its identity is its memory
    del ok  # its block is free now
    # no actuator limit and a gain far beyond the stable range: the sampled loop overflows
    bad = simulate_batch(plant, [PID(kp=5.0), PID(kp=1e12)], ref, duration=1.0, u_limit=math.inf)
    assert id(bad.y.base) == block  # the same memory, reused
    assert bad.failed[1] and not bad.failed[0]
    k = int(round(bad.fail_time[1] / 1e-3))
    assert np.all(np.isnan(bad.y[1, k:])) and np.all(np.isnan(bad.u[1, k:]))
    assert np.all(np.isfinite(bad.y[0]))


def test_threads_never_get_the_same_block():
    pool = BlockPool(2**24)
    errors: list[str] = []

    def work(mark: float):
        for _ in range(300):
            blk = pool.take((64,))
            blk[:] = mark
            for _ in range(50):  # give the other threads time to take blocks meanwhile
                pass
            if not np.all(blk == mark):  # another thread wrote into a block in use here
                errors.append(f"thread {mark}: block overwritten")
            del blk

    threads = [threading.Thread(target=work, args=(float(i),)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
