"""The dp54 bench integrator carries the last stage of a period into the next (issue 23).

The right-hand side depends on the command only through the spool's acceleration, so the
first stage of a period is the last stage of the one before with that entry recomputed:
these tests pin that it is bit for bit a fresh evaluation, where it applies and where not
(a changed load, a projection, no valve dynamics), and what it saves.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ehservo.model.bench import BenchPlant
from ehservo.model.bench_adaptive import _period, dp54_period, replay
from ehservo.model.bench_equations import _unpack, bench_rhs, spool_acceleration
from ehservo.model.integrator import DEFAULT_TOL

NAN7 = (math.nan,) * 7


def chain(plant, u, load, tol=DEFAULT_TOL):
    """Both ways over the held commands: fresh first stages (``dp54_period``) and carried ones
    (``_period``): states, right-hand sides and whether each period carried its first stage."""
    pp = plant.pack(plant.params, 1e-3)
    a = b = tuple(plant.initial_state())
    ha = hb = la = lb = 0.0
    k_end, load_end, fsal = NAN7, math.nan, False
    out_a, out_b, nf_a, nf_b, carried = [a], [b], 0, 0, []
    for k in range(u.size):
        carried.append(fsal and load[k] == load_end)
        a, ha, la, fa, _ = dp54_period(pp, a, ha, la, u[k], load[k], 1e-3, tol)
        b, hb, lb, fb, _, k_end, load_end, fsal = _period(pp, b, hb, lb, u[k], load[k], 1e-3, tol, 0.04, k_end,
                                                          load_end, fsal)
        out_a.append(a)
        out_b.append(b)
        nf_a += fa
        nf_b += fb
    return np.array(out_a), np.array(out_b), nf_a, nf_b, np.array(carried)


def _rejected(plant, u, load, x0=None):
    """Rejected steps of the fresh chain, summed period by period (``dp54_period``'s counter)."""
    pp = plant.pack(plant.params, 1e-3)
    s = tuple(plant.initial_state() if x0 is None else x0)
    h = le = 0.0
    total = 0
    for k in range(u.size):
        s, h, le, _, r = dp54_period(pp, s, h, le, u[k], load[k], 1e-3, DEFAULT_TOL)
        total += r
    return total


def moving_state(plant):
    """A state away from rest, every entry distinct: moving piston and spool, unequal pressures."""
    ps = plant.params.Ps
    return np.array([0.011, -0.043, 0.61 * ps, 0.37 * ps, 0.23, -17.0, ps])


def test_spool_acceleration_is_eq3_held_at_the_stops_and_the_speed_limit():
    """``xv'' = w^2 (xc - xv) - 2 xi w xv'`` (paper Eq. 3, the normalised spool), 0 where it
    would push the spool through a stop or beyond the speed limit; computed by hand here."""
    p = BenchPlant()
    rated = BenchPlant(p.params, replace(p.bench, spool_rate_limit=50.0))
    w, xi = p.params.omega_sv, p.params.xi_sv
    xvmax = p.bench.spool_max
    for plant in (p, rated):
        q = _unpack(plant.pack(plant.params, 1e-3))
        for xv, dxv, xc in ((0.2, 3.0, 0.7), (-0.4, -10.0, -1.0), (0.0, 0.0, 0.5)):
            assert spool_acceleration(q, xv, dxv, xc) == w * w * (xc - xv) - 2.0 * xi * w * dxv
        assert spool_acceleration(q, xvmax, 0.0, 1.5) == 0.0  # at the stop, pushed outwards
        assert spool_acceleration(q, -xvmax, 0.0, -1.5) == 0.0
        assert spool_acceleration(q, xvmax, 0.0, -1.0) == w * w * (-1.0 - xvmax)  # leaving it
    q = _unpack(p.pack(p.params, 1e-3))
    # at a stop but already moving back inwards (a bounce's first instant): not held
    for xv, dxv in ((xvmax, -0.5), (-xvmax, 0.5)):
        xc = 2.0 * xv  # pushes outwards
        want = w * w * (xc - xv) - 2.0 * xi * w * dxv
        assert spool_acceleration(q, xv, dxv, xc) == want != 0.0
    q = _unpack(rated.pack(rated.params, 1e-3))
    assert spool_acceleration(q, 0.0, 50.0, 1.0) == 0.0 and spool_acceleration(q, 0.0, -50.0, -1.0) == 0.0
    assert spool_acceleration(q, 0.0, 50.0, -1.0) == w * w * -1.0 - 2.0 * xi * w * 50.0
    for vr in (50.0, -50.0):  # at the speed limit, a small push beyond it (|xv''| = 0.5) is held too
        xc = (np.sign(vr) * 0.5 + 2.0 * xi * w * vr) / (w * w)
        assert abs(w * w * xc - 2.0 * xi * w * vr) == pytest.approx(0.5, rel=1e-6)
        assert spool_acceleration(q, 0.0, vr, xc) == 0.0
        back = (-np.sign(vr) * 0.5 + 2.0 * xi * w * vr) / (w * w)  # a small pull back inside: not held
        assert spool_acceleration(q, 0.0, vr, back) == pytest.approx(-np.sign(vr) * 0.5, rel=1e-6)
    q = _unpack(p.pack(p.params, 1e-3))
    assert spool_acceleration(q, 0.0, 50.0, 1.0) > 0.0  # no speed limit by default


@settings(max_examples=20, deadline=None)
@given(data=st.lists(st.tuples(st.floats(-10.0, 10.0), st.integers(1, 30)), min_size=1, max_size=6),
       load_at=st.integers(0, 100), effects=st.booleans())
def test_carried_first_stages_give_the_same_bits_and_save_one_rhs_per_period(data, load_at, effects):
    """Random held commands (full reversals reach the pressure bounds, the spool's stops), a load
    step: the states are those of fresh first stages bit for bit, and the right-hand sides
    fewer by one for each period that carried its first stage: never the first, nor one after
    the load changed (how many carry: the next test)."""
    plant = BenchPlant()
    if effects:
        plant = BenchPlant(plant.params, replace(plant.bench, spool_rate_limit=40.0, air_fraction=0.01,
                                                 spool_lap=0.02, supply_drop=0.2))
    u = np.concatenate([np.full(n, v) for v, n in data])
    load = np.where(np.arange(u.size) >= load_at, 1500.0, 0.0)
    a, b, nf_a, nf_b, carried = chain(plant, u, load)
    np.testing.assert_array_equal(a, b)
    assert nf_a - nf_b == carried.sum()
    assert not carried[0]
    xs, nf, nrej = replay(plant.pack(plant.params, 1e-3), plant.initial_state(), u, load, 1e-3, DEFAULT_TOL)
    np.testing.assert_array_equal(xs, b)  # the replay carries the stage as the loop does
    assert nf == nf_b and nrej == _rejected(plant, u, load)
    if 0 < load_at < u.size:
        assert not carried[load_at]


def test_nothing_is_carried_without_valve_dynamics_and_the_replay_counts_the_loops_rhs():
    """A proportional valve (the spool is the command) carries nothing; the replay's right-hand
    sides are the carried count (those the loop evaluates), its states the fresh ones."""
    p = BenchPlant()
    prop = BenchPlant(p.params, replace(p.bench, valve_dynamics=False))
    rng = np.random.default_rng(4)
    u = np.repeat(rng.uniform(-3.0, 3.0, 20), 5)
    load = np.zeros(u.size)
    a, b, nf_a, nf_b, carried = chain(prop, u, load)
    np.testing.assert_array_equal(a, b)
    assert nf_a == nf_b
    a, b, nf_a, nf_b, carried = chain(p, u, load)
    xs, nf, _ = replay(p.pack(p.params, 1e-3), p.initial_state(), u, load, 1e-3, DEFAULT_TOL)
    np.testing.assert_array_equal(xs, a)
    assert nf == nf_b == nf_a - carried.sum() and carried.sum() >= u.size - 5


def test_the_carried_stage_is_the_rhs_at_the_periods_end():
    """What a period hands on: the right-hand side at its end state with its own command and load
    (bench_rhs, the array form), valid; invalid after the step size collapsed (NaN state)."""
    plant = BenchPlant()
    pp = plant.pack(plant.params, 1e-3)
    s, h, le, _, _, k_end, load_end, ok = _period(pp, tuple(plant.initial_state()), 0.0, 0.0, 4.0, 300.0, 1e-3,
                                                  DEFAULT_TOL, 0.04, NAN7, math.nan, False)
    dx = np.empty(7)
    bench_rhs(pp, np.array(s), 4.0, 300.0, dx)
    assert ok and load_end == 300.0
    np.testing.assert_array_equal(np.array(k_end), dx)
    bad = _period(pp, (math.nan,) * 7, 0.0, 0.0, 4.0, 0.0, 1e-3, DEFAULT_TOL, 0.04, NAN7, math.nan, False)
    assert math.isnan(bad[0][0]) and bad[7] is False


def test_the_loops_state_tuple_carries_the_stage_and_gives_the_same_bits():
    """``loop_period`` on the loop's 18-entry tuple (``bench_loop_state``): the states of the fresh
    chain bit for bit, the proposal and memory as ``dp54_period`` returns them, the carried stage
    the right-hand side at the state with its load, and its validity flag 1 exactly where the next
    period carries it (0 at the start)."""
    from ehservo.model.bench_adaptive import bench_loop_state, loop_period

    plant = BenchPlant()
    pp = plant.pack(plant.params, 1e-3)
    rng = np.random.default_rng(7)
    u = np.repeat(rng.uniform(-10.0, 10.0, 12), 4)
    load = np.where(np.arange(u.size) >= 20, -800.0, 0.0)
    a, _, nf_a, nf_b, carried = chain(plant, u, load)
    x = bench_loop_state(np.asarray(plant.initial_state()))
    assert len(x) == 18 and x[7:] == (0.0,) * 11
    s, h, le = tuple(plant.initial_state()), 0.0, 0.0
    flags = []
    for k in range(u.size):
        flags.append(x[17] == 1.0 and x[16] == load[k])
        x = loop_period(pp, x, u[k], load[k], 1e-3, DEFAULT_TOL)
        s, h, le, _, _ = dp54_period(pp, s, h, le, u[k], load[k], 1e-3, DEFAULT_TOL)
        assert x[:7] == s and x[7] == h and x[8] == le
        np.testing.assert_array_equal(x[:7], a[k + 1])
        dx = np.empty(7)
        bench_rhs(pp, np.array(x[:7]), u[k], load[k], dx)
        assert x[16] == load[k] and x[17] in (0.0, 1.0)
        if x[17] == 1.0:
            np.testing.assert_array_equal(np.array(x[9:16]), dx)
    np.testing.assert_array_equal(flags, carried)
    assert carried.sum() >= u.size - 6


def test_the_loop_reads_the_carried_stage_where_the_tuple_holds_it():
    """White box: a stage planted in the tuple (entries 9-15, load 16, flag 17) is used exactly when
    the flag is 1 and the load is the period's, and then changes the result (a wrong stage gives
    other states); entry 14 (the spool's acceleration) is recomputed, so its content is not read.
    A start from a moving state (every entry distinct) and a NaN state (flag 0 after it)."""
    from ehservo.model.bench_adaptive import bench_loop_state, loop_period

    plant = BenchPlant()
    pp = plant.pack(plant.params, 1e-3)
    x0 = moving_state(plant)
    start = bench_loop_state(x0)
    assert start[:7] == tuple(x0) and start[7:] == (0.0,) * 11
    fresh = loop_period(pp, start, 3.0, 250.0, 1e-3, DEFAULT_TOL)
    s, h, le, _, _ = dp54_period(pp, tuple(x0), 0.0, 0.0, 3.0, 250.0, 1e-3, DEFAULT_TOL)
    assert fresh[:9] == (*s, h, le) and fresh[16] == 250.0 and fresh[17] == 1.0
    dx = np.empty(7)
    bench_rhs(pp, x0, 3.0, 250.0, dx)
    true = start[:9] + tuple(dx) + (250.0, 1.0)
    assert loop_period(pp, true, 3.0, 250.0, 1e-3, DEFAULT_TOL) == fresh  # the right stage: the same bits
    wrong = tuple(dx * 1.5)
    for flag, ld, used in ((1.0, 250.0, True), (0.0, 250.0, False), (1.0, 251.0, False)):
        planted = start[:9] + wrong + (ld, flag)
        out = loop_period(pp, planted, 3.0, 250.0, 1e-3, DEFAULT_TOL)
        assert (out[:7] != fresh[:7]) == used
    spool_only = start[:9] + tuple(np.where(np.arange(7) == 5, 1e9, dx)) + (250.0, 1.0)
    assert loop_period(pp, spool_only, 3.0, 250.0, 1e-3, DEFAULT_TOL) == fresh
    bad = loop_period(pp, bench_loop_state(np.full(7, np.nan)), 3.0, 0.0, 1e-3, DEFAULT_TOL)
    assert np.isnan(bad[0]) and bad[17] == 0.0


def test_the_replay_from_a_moving_state_is_the_fresh_chain():
    """``replay`` from a state away from rest: the fresh chain's states, its rejected steps, and
    one right-hand side fewer per carried period."""
    plant = BenchPlant()
    pp = plant.pack(plant.params, 1e-3)
    x0 = moving_state(plant)
    u = np.repeat(np.random.default_rng(11).uniform(-10.0, 10.0, 15), 3)
    load = np.zeros(u.size)
    s = tuple(x0)
    h = le = 0.0
    want, nf_fresh, nrej_fresh = [x0], 0, 0
    for k in range(u.size):
        s, h, le, f, r = dp54_period(pp, s, h, le, u[k], 0.0, 1e-3, DEFAULT_TOL)
        want.append(s)
        nf_fresh += f
        nrej_fresh += r
    xs, nf, nrej = replay(pp, x0, u, load, 1e-3, DEFAULT_TOL)
    np.testing.assert_array_equal(xs, np.array(want))
    assert nrej == nrej_fresh and nrej > 0
    assert nf_fresh - u.size + 1 <= nf < nf_fresh
