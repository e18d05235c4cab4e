"""The drift guard: the exported C kernels against ehservo's numba kernels, bit for bit.

The C (ehservo/export/templates/ehs_kernels.h, ehs_plant.h) is compiled once per session with
``gcc -std=c99 -Wall -Werror -ffp-contract=off -O2`` (tests/c/ehs_probe.c gives it entry
points) and fed the same random parameters, states and inputs (hypothesis) as the compiled
Python kernels; every output must agree in every bit. A change of either side that the other
does not follow fails here.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from export_support import ptr, same_bits
from ehservo.control import DSVSC, PID, SMC
from ehservo.control.dsvsc import dsvsc_step
from ehservo.control.pid import pid_step
from ehservo.control.sliding import switch_function
from ehservo.control.smc import smc_step
from ehservo.model.bench import BENCH_FLAGS, BenchPlant, _derivs, _spool_command, _unpack, bench_step
from ehservo.model.linear import Linear3Plant, Linear5Plant, lti_step
from ehservo.model.parameters import SystemParameters
from ehservo.sim.estimators import FiniteDifference, Levant, Observer
from ehservo.sim.estimators.fd import fd_update
from ehservo.sim.estimators.levant import levant_update
from ehservo.sim.estimators.observer import observer_predict, observer_update
from ehservo.sim.loop import quantize

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
MODEL = SystemParameters()
finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
volts = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)
#: feedback vectors on the volt scale: position, rate, acceleration of every size and sign
xh_st = st.tuples(st.floats(-5, 5), st.floats(-500, 500), st.floats(-1e5, 1e5))
rd_st = st.tuples(st.floats(-5, 5), st.floats(-50, 50), st.floats(-5e3, 5e3), st.floats(-5e5, 5e5))


@SETTINGS
@given(v=st.floats(-30, 30), bits=st.sampled_from([0.0, 8.0, 12.0, 16.0]), fs=st.sampled_from([5.0, 10.0]))
def test_quantize(probe_lib, v, bits, fs):
    assert same_bits(probe_lib.probe_quantize(v, bits, fs), quantize(v, bits, fs))


@SETTINGS
@given(s=finite, code=st.sampled_from([0, 1, 2]), phi=st.floats(0.01, 1e3))
def test_switch_function(probe_lib, s, code, phi):
    assert same_bits(probe_lib.probe_switch(s, code, phi), switch_function(s, code, phi))


def _controller_case(lib, c_fn, py_fn, cp, cs0, rd, xh, ts, n_log):
    cs_c, cs_py = cs0.copy(), cs0.copy()
    log_c, log_py = np.zeros(max(n_log, 1)), np.zeros(max(n_log, 1))
    rd_a, xh_a = np.array(rd), np.array(xh)
    u_c = c_fn(ptr(cp), ptr(cs_c), ptr(rd_a), ptr(xh_a), ts, ptr(log_c))
    u_py = py_fn(cp, cs_py, rd, xh, ts, log_py)
    assert same_bits(u_c, u_py), (u_c, u_py)
    assert same_bits(cs_c, cs_py) and same_bits(log_c, log_py)


@SETTINGS
@given(kp=st.floats(0.1, 50), ki=st.floats(0, 100), kd=st.floats(0, 1), integral=st.floats(-1, 1),
       rd=rd_st, xh=xh_st)
def test_pid(probe_lib, kp, ki, kd, integral, rd, xh):
    cp = PID(kp=kp, ki=ki, kd=kd).pack(MODEL, 1e-3)
    _controller_case(probe_lib, probe_lib.probe_pid, pid_step, cp, np.array([integral]), rd, xh, 1e-3, 1)


@SETTINGS
@given(c1=st.floats(10, 1e5), c2=st.floats(1, 1e3), eps=st.floats(0, 1e6), k=st.floats(0, 1e3),
       switching=st.sampled_from(["sign", "sat", "tanh"]), phi=st.floats(0.1, 1e3), rd=rd_st, xh=xh_st)
def test_smc(probe_lib, c1, c2, eps, k, switching, phi, rd, xh):
    cp = SMC(c1=c1, c2=c2, eps=eps, k=k, switching=switching, phi=phi).pack(MODEL, 1e-3)
    _controller_case(probe_lib, probe_lib.probe_smc, smc_step, cp, np.zeros(1), rd, xh, 1e-3, 3)


@SETTINGS
@given(p=st.floats(-3, 3), q=st.floats(1e-3, 10), mu0=st.floats(0.01, 0.99), P=st.floats(0.1, 5),
       ts=st.sampled_from([1e-4, 1e-3, 1e-2]), rd=rd_st, xh=xh_st)
def test_dsvsc(probe_lib, p, q, mu0, P, ts, rd, xh):
    cp = DSVSC(q=q, mu0=mu0, P=P).pack(MODEL, ts)
    _controller_case(probe_lib, probe_lib.probe_dsvsc, dsvsc_step, cp, np.array([p]), rd, xh, ts, 4)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.sampled_from([3, 5]), ys=st.lists(st.floats(-5, 5), min_size=1, max_size=20),
       us=st.lists(volts, min_size=20, max_size=20))
def test_observer(probe_lib, order, ys, us):
    ep = Observer(order=order).pack(MODEL, 1e-3)
    es_c, es_py = np.zeros(11), np.zeros(11)
    for y, u in zip(ys, us):
        xh_c, xh_py = np.zeros(3), np.zeros(3)
        probe_lib.probe_observer(ptr(ep), ptr(es_c), y, u, 1e-3, ptr(xh_c))
        observer_update(ep, es_py, y, 1e-3, xh_py)
        observer_predict(ep, es_py, u, 1e-3)
        assert same_bits(xh_c, xh_py) and same_bits(es_c, es_py)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["fd", "levant"]), ys=st.lists(st.floats(-5, 5), min_size=1, max_size=20))
def test_differentiators(probe_lib, kind, ys):
    est = FiniteDifference() if kind == "fd" else Levant()
    c_fn = probe_lib.probe_fd if kind == "fd" else probe_lib.probe_levant
    py_fn = fd_update if kind == "fd" else levant_update
    ep = np.ascontiguousarray(est.pack(MODEL, 1e-3))
    es_c, es_py = est.initial_state(), est.initial_state()
    for y in ys:
        xh_c, xh_py = np.zeros(3), np.zeros(3)
        c_fn(ptr(ep), ptr(es_c), y, 1e-3, ptr(xh_c))
        py_fn(ep, es_py, y, 1e-3, xh_py)
        assert same_bits(xh_c, xh_py) and same_bits(es_c, es_py)


def _bench(flags_off, effects):
    changes = {**{f: False for f in flags_off}, **effects}
    plant = BenchPlant()
    return plant.replace(**changes) if changes else plant


#: the hardware effects (off at their neutral values), any subset on with a random value
effects_st = st.fixed_dictionaries({}, optional={
    "spool_lap": st.floats(-0.05, 0.05), "friction_asymmetry": st.floats(0.5, 2.0),
    "air_fraction": st.floats(0.0, 0.02), "polytropic_index": st.floats(1.0, 1.4),
    "dead_volume_ratio": st.floats(0.5, 2.0), "supply_drop": st.floats(0.0, 1e6),
    "supply_time_constant": st.floats(2e-3, 0.05), "spool_rate_limit": st.floats(0.0, 500.0)})
bench_state = st.tuples(st.floats(-0.12, 0.12), st.floats(-1, 1), st.floats(-1e6, 8e6), st.floats(-1e6, 8e6),
                        st.floats(-1.3, 1.3), st.floats(-2e3, 2e3), st.floats(-1e6, 8e6))


@SETTINGS
@given(flags_off=st.lists(st.sampled_from(BENCH_FLAGS), max_size=3, unique=True), effects=effects_st,
       x=bench_state, u=volts, load=st.floats(-5e3, 5e3))
def test_bench_derivatives(probe_lib, flags_off, effects, x, u, load):
    plant = _bench(flags_off, effects)
    pp = plant.pack(plant.params, 1e-3)
    d_c = np.zeros(7)
    probe_lib.probe_bench_derivs(ptr(pp), ptr(np.array(x)), u, load, ptr(d_c))
    q = _unpack(pp)
    d_py = _derivs(q, *x, _spool_command(q, u), load)
    assert same_bits(d_c, np.array(d_py))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flags_off=st.lists(st.sampled_from(BENCH_FLAGS), max_size=2, unique=True), effects=effects_st,
       x=bench_state, u=volts, load=st.floats(-5e3, 5e3), nsub=st.sampled_from([10, 20]),
       ts=st.sampled_from([5e-4, 1e-3]))
def test_bench_step(probe_lib, flags_off, effects, x, u, load, nsub, ts):
    plant = _bench(flags_off, effects)
    pp = plant.pack(plant.params, ts)
    x_c = np.array(x)
    probe_lib.probe_bench_step(ptr(pp), ptr(x_c), u, load, ts, nsub)
    assert same_bits(x_c, np.array(bench_step(pp, x, u, load, ts, nsub)))


def test_bench_step_runs_into_the_stops(probe_lib):
    """A long full-command run: the piston and the spool reach their stops (the split sub-steps)."""
    plant = BenchPlant()
    pp = plant.pack(plant.params, 1e-3)
    x_py = tuple(plant.initial_state())
    x_c = np.array(x_py)
    hits = 0
    for k in range(3000):
        u = 10.0 if (k // 700) % 2 == 0 else -10.0
        probe_lib.probe_bench_step(ptr(pp), ptr(x_c), u, 0.0, 1e-3, 10)
        x_py = bench_step(pp, x_py, u, 0.0, 1e-3, 10)
        assert same_bits(x_c, np.array(x_py)), k
        hits += abs(x_py[0]) == plant.params.stroke
    assert hits > 0


@SETTINGS
@given(order=st.sampled_from([3, 5]), x=st.lists(st.floats(-1, 1), min_size=5, max_size=5), u=volts,
       ts=st.sampled_from([1e-4, 1e-3]))
def test_linear_step(probe_lib, order, x, u, ts):
    plant = Linear3Plant(MODEL) if order == 3 else Linear5Plant(MODEL)
    pp = plant.pack(MODEL, ts)
    x_c = np.array(x[:order])
    x_py = x_c.copy()
    probe_lib.probe_linear_step(ptr(pp), ptr(x_c), u)
    lti_step(pp, x_py, u, np.zeros(order))
    assert same_bits(x_c, x_py)
