"""Tests of ehservo.optimize.tuning (issue 6): costs, penalties, optimizers, CLI.

The cost is checked against an independent computation: the closed loop of a
P controller on the third-order plant, discretised here with
``scipy.linalg.expm`` and simulated with ``scipy.signal.dlsim``, and the
indices written out as explicit trapezoid sums.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.signal import dlsim

from ehservo.sim.simulation import default_daq
from ehservo.sim import simulation as sim_mod
from ehservo.cli import main
from ehservo.sim.config import read_params_file
from ehservo.control import DSVSC, SMC
from ehservo.control.dsvsc_design import error_model
from ehservo.model.parameters import SystemParameters
from ehservo.sim.signals import Sine, Step
from ehservo.control.poles import dsvsc_point
from ehservo.optimize.tuning import (
    METHODS,
    Parameter,
    Scenario,
    TuningProblem,
    compare,
    comparison_table,
    make_problem,
    paper_scenarios,
    plot_convergence,
    tunable_controllers,
    tune,
    validation_scenarios,
    write_tuned_toml,
)
from ehservo.optimize.tuning.problem import _overshoot

TS = 1e-3


# --------------------------------------------------------------------------- helpers
def _p_only_problem(scenarios, **kw) -> TuningProblem:
    """Tune kp of a pure P controller (ki = kd = 0 fixed)."""
    return TuningProblem("pid", (Parameter("kp", 0.5, 19.0),), fixed={"ki": 0.0, "kd": 0.0},
                         scenarios=tuple(scenarios), **kw)


def _independent_p_loop(kp: float, reference, duration: float, prm=SystemParameters()):
    """x_pos and u of ``u_k = kp Kf (r_k - x_pos_k)`` on the ZOH plant, via expm + dlsim."""
    # third-order model of docs/equations.md §3.2, states [x_pos, x_vel, x_acc] in SI
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -prm.omega_h**2, -2 * prm.xi_h * prm.omega_h]])
    b = np.array([[0.0], [0.0], [prm.Kv * prm.omega_h**2 / prm.Kf]])
    m = np.zeros((4, 4))
    m[:3, :3], m[:3, 3:] = a * TS, b * TS
    em = expm(m)  # ZOH: [[Ad, Bd], [0, 1]] = expm([[A, B], [0, 0]] ts)
    ad, bd = em[:3, :3], em[:3, 3:]
    c = np.array([[1.0, 0.0, 0.0]])
    gain = kp * prm.Kf
    a_cl = ad - gain * bd @ c
    b_cl = gain * bd
    t = np.arange(round(duration / TS) + 1) * TS
    r = reference.evaluate(t)[:, 0]
    _, y, _ = dlsim((a_cl, b_cl, c, np.zeros((1, 1)), TS), r, t=t)
    y = y[:, 0]
    u = gain * (r - y)
    return t, r, y, u


def _trapz_sum(t, f):
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


# --------------------------------------------------------------------------- Parameter
@given(z=st.floats(-1.0, 1.0), low=st.floats(1e-3, 10.0), span=st.floats(1.5, 1e4),
       log=st.booleans())
def test_parameter_round_trip_and_range(z, low, span, log):
    p = Parameter("g", low, low * span, "log" if log else "linear")
    x = float(p.from_unit(z))
    assert p.low <= x <= p.high
    assert float(p.to_unit(x)) == pytest.approx(z, abs=1e-9)
    # closed forms of the two scales
    frac = (z + 1.0) / 2.0
    expected = low * span**frac if log else low + (low * span - low) * frac
    assert x == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"name": "k", "low": 1.0, "high": 1.0}, "k: needs low < high"),
        ({"name": "k", "low": 0.0, "high": 1.0}, "k: a log-scaled parameter needs low > 0"),
        ({"name": "k", "low": float("nan"), "high": 1.0}, "k: low: must be finite"),
        ({"name": "k", "low": 1.0, "high": 2.0, "scale": "cubic"}, "k: scale must be"),
        ({"name": "", "low": 1.0, "high": 2.0}, "name: must be a non-empty string"),
    ],
)
def test_parameter_rejects_invalid(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Parameter(**kwargs)


def test_scenario_and_problem_reject_invalid():
    with pytest.raises(ValueError, match="duration: must be > 0"):
        Scenario(Step(0.02), duration=-1.0)
    with pytest.raises(ValueError, match="weight: must be > 0"):
        Scenario(Step(0.02), weight=0.0)
    with pytest.raises(ValueError, match="reference: must be"):
        Scenario("step")
    kp = (Parameter("kp", 1.0, 2.0),)
    with pytest.raises(ValueError, match="controller: unknown controller 'nope'"):
        TuningProblem("nope", kp)
    with pytest.raises(ValueError, match="index: must be one of iae, itae"):
        TuningProblem("pid", kp, index="ise")
    with pytest.raises(ValueError, match="tv_weight: must be >= 0"):
        TuningProblem("pid", kp, tv_weight=-1.0)
    with pytest.raises(ValueError, match="penalty: must be > 0"):
        TuningProblem("pid", kp, penalty=0.0)
    with pytest.raises(ValueError, match="penalty: must be finite"):
        TuningProblem("pid", kp, penalty=math.inf)
    with pytest.raises(ValueError, match="parameters: names must be unique"):
        TuningProblem("pid", kp + kp)
    with pytest.raises(ValueError, match="fixed: kp is also a tuned parameter"):
        TuningProblem("pid", kp, fixed={"kp": 1.0})
    with pytest.raises(ValueError, match="scenarios: need at least one"):
        TuningProblem("pid", kp, scenarios=())
    with pytest.raises(ValueError, match="controller: no tuning problem for 'openloop'"):
        make_problem("openloop")


# --------------------------------------------------------------------------- the cost
@pytest.mark.parametrize("index", ["iae", "itae"])
def test_cost_matches_independent_closed_loop(index):
    """J = sum_s w_s (I_s + w_os OS_s + w_tv TV_s) against expm + dlsim and explicit sums."""
    step = Scenario(Step(0.02, at=0.2), duration=1.5, weight=2.0, name="step")
    sine = Scenario(Sine(0.02, 0.4 * math.pi), duration=1.5, weight=0.5, name="sine")
    w_os, w_tv = 0.7, 3e-4
    prob = _p_only_problem([step, sine], index=index, overshoot_weight=w_os, tv_weight=w_tv)
    kps = np.array([[3.0], [9.5]])  # u = kp * 1 V at the step: no actuator saturation
    bd = prob.breakdown(kps)
    for i, kp in enumerate(kps[:, 0]):
        expected = 0.0
        for scen in (step, sine):
            t, r, y, u = _independent_p_loop(kp, scen.reference, scen.duration)
            assert np.max(np.abs(u)) < 10.0
            weight = t if index == "itae" else np.ones_like(t)
            i_ref = _trapz_sum(t, weight * np.abs(r - y))
            os_ref = max(float(np.max(y - 0.02)), 0.0) if scen is step else 0.0
            tv_ref = float(np.sum(np.abs(np.diff(u))))
            assert bd.index[scen.name][i] == pytest.approx(i_ref, rel=1e-7)
            assert bd.overshoot[scen.name][i] == pytest.approx(os_ref, rel=1e-6, abs=1e-12)
            assert bd.tv[scen.name][i] == pytest.approx(tv_ref, rel=1e-7)
            expected += scen.weight * (i_ref + w_os * os_ref + w_tv * tv_ref)
        assert bd.total[i] == pytest.approx(expected, rel=1e-7)
    assert bd.overshoot["step"][1] > 0.0  # kp = 9.5 overshoots: the term is exercised
    assert bd.n_runs == 4 and bd.feasible.all() and not bd.failed.any()


def test_overshoot_from_y_directly():
    t = np.linspace(0.0, 2.0, 2001)
    # closed-form peaks: 1 + 0.2 sin(pi t) peaks at 1.2 (t = 0.5); 1 - exp(-t) never exceeds 1
    y_up = np.stack([1.0 + 0.2 * np.sin(np.pi * t), 1.0 - np.exp(-t)])
    assert _overshoot(Step(1.0), y_up) == pytest.approx([0.2, 0.0], abs=1e-9)
    # a downward step: overshoot is the excursion below the final value
    y_down = -0.05 * np.sin(np.pi * t)
    assert _overshoot(Step(0.0, initial=1.0), y_down[None, :])[0] == pytest.approx(0.05, abs=1e-9)
    assert _overshoot(Sine(1.0, 1.0), y_up).tolist() == [0.0, 0.0]


def test_infeasible_candidates_get_the_finite_penalty():
    def gains_map(values):
        if values["kp"] > 10.0:
            raise ValueError("kp: too large for this test")
        return {"kp": values["kp"], "ki": 0.0, "kd": 0.0}

    prob = TuningProblem("pid", (Parameter("kp", 1.0, 19.0),), gains_map=gains_map,
                         scenarios=paper_scenarios(2.0), penalty=123.0)
    bd = prob.breakdown([[2.0], [15.0], [5.0]])
    assert bd.total[1] == 123.0
    assert bd.feasible.tolist() == [True, False, True]
    assert bd.n_runs == 4  # the infeasible candidate is not simulated
    assert np.isnan(bd.index["step 20 mm"][1])
    assert np.all(bd.total[[0, 2]] < 1.0)
    # the all-zero PID is rejected by its constructor: penalty, not an exception
    zero = TuningProblem("pid", (Parameter("kp", 1e-3, 1.0),), fixed={"ki": 0.0, "kd": 0.0},
                         gains_map=lambda v: {"kp": 0.0}, scenarios=paper_scenarios(2.0))
    assert zero.cost([0.5]) == zero.penalty


def test_failed_simulation_gets_the_penalty(monkeypatch):
    """A run the loop reports as failed (non-finite) is penalised, its batch mates are not."""
    real = sim_mod.simulate_batch

    def failing(*args, **kwargs):
        res = real(*args, **kwargs)
        failed = res.failed.copy()
        failed[1] = True
        y = res.y.copy()
        y[1, 100:] = np.nan
        u = res.u.copy()
        u[1, 100:] = np.nan
        return sim_mod.BatchResult(t=res.t, r=res.r, y=y, u=u, failed=failed,
                                   fail_time=res.fail_time)

    prob = make_problem("pid", duration=2.0)
    X = np.array([[5.0, 0.01, 0.001], [6.0, 0.01, 0.001], [7.0, 0.01, 0.001]])
    honest = prob.cost(X)
    monkeypatch.setattr(sim_mod, "simulate_batch", failing)
    bd = prob.breakdown(X)
    assert bd.total[1] == prob.penalty
    assert bd.failed.tolist() == [False, True, False]
    assert bd.total[[0, 2]].tolist() == honest[[0, 2]].tolist()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), min_size=1, max_size=6))
def test_cost_is_finite_for_any_candidate_in_the_box(Z):
    """Whatever the optimizer proposes: a finite cost in (0, penalty], never NaN."""
    prob = make_problem("pid", duration=1.5, penalty=50.0)
    J = prob.cost(prob.from_unit(np.array(Z)))
    assert J.shape == (len(Z),)
    assert np.all(np.isfinite(J)) and np.all(J > 0.0) and np.all(J <= 50.0)


def test_batch_cost_equals_one_by_one():
    prob = make_problem("smc", scenarios=paper_scenarios(2.0))
    X = prob.from_unit(np.random.default_rng(3).uniform(-1, 1, (5, prob.dim)))
    batch = prob.cost(X)
    single = np.array([prob.cost(x) for x in X])
    assert batch.tolist() == single.tolist()


@pytest.mark.parametrize("name", tunable_controllers())
def test_every_standard_problem_is_usable(name):
    """Bounds hold the hand-set defaults' tuned gains, corners are feasible or penalised."""
    prob = make_problem(name, duration=1.5)
    default = prob.default_controller()
    for p in prob.parameters if prob.gains_map is None else ():  # dsvsc: see its own test
        value = getattr(default, p.name)
        if value == 0.0 and p.scale == "log":  # "off" (PID ki, kd): the lower bound stands in
            continue
        assert p.low <= value <= p.high, p.name
    corners = np.array([[-1.0] * prob.dim, [1.0] * prob.dim, [0.0] * prob.dim])
    J = prob.cost(prob.from_unit(corners))
    assert np.all(np.isfinite(J)) and np.all(J <= prob.penalty)
    assert prob.to_controller(prob.from_unit(corners[2])).name == name


def test_smc_problem_tunes_phi_only_with_a_boundary_layer():
    assert "phi" not in make_problem("smc").names
    prob = make_problem("smc", fixed={"switching": "sat"})
    assert prob.names == ("c1", "c2", "eps", "k", "phi")
    assert prob.to_controller(prob.from_unit([0.0] * 5)).switching == "sat"


@settings(max_examples=25, deadline=None)
@given(lam=st.floats(0.5, 200.0), zeta=st.floats(0.05, 0.95), lam_f=st.floats(0.5, 500.0),
       zeta_f=st.floats(0.05, 0.95))
def test_dsvsc_parameters_place_the_closed_loop_poles(lam, zeta, lam_f, zeta_f):
    """k and k + l place the requested poles (numpy eig) and equal scipy's place_poles."""
    from scipy.signal import place_poles

    prm = SystemParameters()
    prob = make_problem("dsvsc")
    x = {**dsvsc_point(DSVSC()), "lam": lam, "zeta": zeta, "lam_fast": lam_f, "zeta_fast": zeta_f}
    ctrl = prob.to_controller([x[n] for n in prob.names])
    A, B = error_model(prm.a2, prm.a3, prm.b)
    w = prm.omega_h
    for gain, (lm, z) in ((ctrl.k, (lam, zeta)), (ctrl.k + ctrl.l, (lam_f, zeta_f))):
        want = np.array([-lm, w * complex(-z, math.sqrt(1 - z * z)), w * complex(-z, -math.sqrt(1 - z * z))])
        got = np.linalg.eigvals(A - np.outer(B, gain))
        for pole in want:
            assert np.min(np.abs(got - pole)) <= 1e-6 * abs(pole)
        ref = place_poles(A, B[:, None], want).gain_matrix[0]
        assert gain == pytest.approx(ref, rel=1e-6, abs=1e-12 * np.max(np.abs(ref)))
    assert (ctrl.Q1, ctrl.Q2, ctrl.Q3, ctrl.q, ctrl.mu, ctrl.mu0, ctrl.P) == (
        1.0, x["Q2"], x["Q3"], x["q"], x["mu"], x["mu0"], x["P"])


def test_dsvsc_default_lies_in_the_search_box_and_fixed_parameters():
    """The hand-set DSVSC() is a point of the search box: the mapping reproduces it."""
    prob = make_problem("dsvsc")
    assert prob.dim == 10
    default = prob.default_controller()
    point = dsvsc_point(default)
    for p in prob.parameters:
        assert p.low <= point[p.name] <= p.high, p.name
    back = prob.to_controller([point[n] for n in prob.names])
    scale = np.max(np.abs(default.k + default.l))
    assert np.allclose(back.k, default.k, rtol=1e-6, atol=1e-9 * scale)
    assert np.allclose(back.l, default.l, rtol=1e-6, atol=1e-9 * scale)
    assert back.gains()["Q2"] == default.Q2 and back.P == default.P
    with pytest.raises(ValueError, match="are not -lam and omega_h"):
        dsvsc_point(DSVSC.paper_preset())
    fixed = make_problem("dsvsc", fixed={"P": 2.0, "zeta": 0.4})
    assert "P" not in fixed.names and "zeta" not in fixed.names and fixed.dim == 8
    ctrl = fixed.to_controller(fixed.from_unit(np.zeros(8)))
    assert ctrl.P == 2.0
    with pytest.raises(ValueError, match="fixed: k1 cannot be fixed"):
        make_problem("dsvsc", fixed={"k1": -1.0})


def test_design_infeasible_candidate_is_penalised_not_simulated():
    """A DSVSC whose A - B k^T is not Hurwitz builds, but its design (pack) fails."""
    prob = TuningProblem("dsvsc", (Parameter("k1", -10.0, 10.0, "linear"),),
                         gains_map=lambda v: {"k1": v["k1"]}, scenarios=paper_scenarios(1.5))
    k1 = DSVSC().k1
    bd = prob.breakdown([[k1], [1.0], [k1]])
    assert bd.feasible.tolist() == [True, False, True]
    assert bd.total[1] == prob.penalty and bd.n_runs == 4
    alone = prob.evaluate([DSVSC()]).total[0]
    assert bd.total[0] == bd.total[2] == alone


# --------------------------------------------------------------------------- optimizers
@pytest.mark.parametrize("method", METHODS)
def test_budget_history_and_reproducibility(method):
    prob = make_problem("pid", duration=1.5)
    a = tune(prob, method, n_agents=6, n_iter=4, rng=7)
    b = tune(prob, method, n_agents=6, n_iter=4, rng=7)
    c = tune(prob, method, n_agents=6, n_iter=4, rng=8)
    assert a.nfev == 24 and a.nfev_history.tolist() == [6, 12, 18, 24] and a.nit == 4
    # every PID in the box is constructible: 2 scenarios each (GWO and random search prune some:
    # tests/test_tuning_prune.py)
    assert (a.n_runs == 48 if method == "de" else 24 < a.n_runs <= 48) and a.n_penalised == 0
    assert a.success and a.message == "budget of 24 candidates used"
    # same seed: bit-identical; another seed: another search
    assert a.x.tobytes() == b.x.tobytes() and a.history.tobytes() == b.history.tobytes()
    assert a.gains() == b.gains()
    assert c.history.tobytes() != a.history.tobytes()
    # history: best so far, non-increasing, ends at the reported cost, which re-evaluates exactly
    assert np.all(np.diff(a.history) <= 0.0)
    assert a.history[-1] == a.cost == prob.cost(a.x)
    assert a.wall_time >= a.sim_time > 0.0 and a.cost_time >= 0.0


def test_bench_tuning_is_reproducible_with_fixed_sensor_noise():
    """On the bench (sensor noise, ADC, delay) the noise seed is part of the problem."""
    from ehservo.model.registry import make_plant

    prob = make_problem("smc", make_plant("bench"), scenarios=paper_scenarios(1.2))
    assert not default_daq(prob.plant).is_ideal
    a = tune(prob, "gwo", n_agents=4, n_iter=2, rng=3)
    b = tune(prob, "gwo", n_agents=4, n_iter=2, rng=3)
    assert a.x.tobytes() == b.x.tobytes() and a.history.tobytes() == b.history.tobytes()
    other_noise = replace(prob, noise_seed=1)
    assert other_noise.cost(a.x) != a.cost  # the noise matters, so fixing it matters


def test_the_problems_integrator_reaches_every_run_of_the_cost():
    """``integrator``/``tol`` of the problem are those of its runs: the cost equals the IAE of
    simulate_batch's runs with that integrator (computed here with scipy's trapezoid), and
    differs from RK4's; without a tol, dp54 runs at TUNING_TOL (1e-5), not at simulate's
    default; a tolerance without the adaptive method is refused."""
    from scipy.integrate import trapezoid

    from ehservo.model.integrator import DEFAULT_TOL, Integrator
    from ehservo.model.registry import make_plant
    from ehservo.optimize.tuning import TUNING_TOL
    from ehservo.sim.simulation import simulate_batch

    assert TUNING_TOL == 1e-5 and DEFAULT_TOL == 1e-7
    plant = make_plant("bench")
    scen = paper_scenarios(0.3)[:1]
    prob = make_problem("pid", plant, scenarios=scen, integrator="dp54", tol=1e-6, constraints=())
    x = prob.from_unit(np.full((1, prob.dim), 0.5))[0]
    ctrl = prob.to_controller(x)
    runs = {}
    for integ, tol in (("dp54", 1e-6), ("rk4", None), ("dp54", 1e-5), ("dp54", None)):
        res = simulate_batch(plant, [ctrl], scen[0].reference, duration=scen[0].duration, integrator=integ, tol=tol,
                             rng=int(prob.seeds[0]), log=True)[0]
        runs[integ, tol] = trapezoid(np.abs(res.r - res.y), res.t)
    assert len(set(runs.values())) == 4  # four integrations, four costs
    assert prob.cost(x) == pytest.approx(runs["dp54", 1e-6], rel=1e-12)
    default = make_problem("pid", plant, scenarios=scen, constraints=())
    assert default.integrator_used == Integrator("dp54", tol=1e-5)
    assert default.cost(x) == pytest.approx(runs["dp54", 1e-5], rel=1e-12)
    rk4 = make_problem("pid", plant, scenarios=scen, constraints=(), integrator="rk4")
    assert rk4.integrator_used == Integrator("rk4") and rk4.cost(x) == pytest.approx(runs["rk4", None], rel=1e-12)
    assert make_problem("pid", plant, scenarios=scen, substeps=5).integrator_used == Integrator("rk4", substeps=5)
    with pytest.raises(ValueError, match="tol"):
        make_problem("pid", plant, scenarios=scen, substeps=5, tol=1e-6)


def test_de_budget_counts_candidates_not_calls():
    prob = make_problem("smc", scenarios=paper_scenarios(1.5))
    res = tune(prob, "de", n_agents=8, n_iter=5, rng=1)
    assert res.nfev == 40 and res.nit == 5 and res.n_runs == 80


def test_callback_sees_progress_and_can_stop():
    prob = make_problem("pid", duration=1.5)
    seen = []

    def cb(p):
        seen.append((p.nit, p.nfev, p.cost))
        return p.nit == 3

    res = tune(prob, "gwo", n_agents=5, n_iter=10, rng=1, callback=cb)
    assert res.nit == 3 and res.nfev == 15 and not res.success
    assert [s[:2] for s in seen] == [(1, 5), (2, 10), (3, 15)]
    assert [s[2] for s in seen] == res.history.tolist()
    res = tune(prob, "random", n_agents=5, n_iter=10, rng=1, callback=cb)
    assert res.nit == 3


def test_tune_rejects_bad_arguments():
    prob = make_problem("pid", duration=1.5)
    with pytest.raises(ValueError, match="method: must be one of gwo, de, random"):
        tune(prob, "pso")
    with pytest.raises(ValueError, match="n_agents: must be an integer >= 1"):
        tune(prob, n_agents=0)
    with pytest.raises(ValueError, match="n_agents: differential evolution needs at least 5"):
        tune(prob, "de", n_agents=4)
    with pytest.raises(ValueError, match="problem: must be a TuningProblem"):
        tune("pid")


def test_compare_and_table():
    prob = make_problem("pid", duration=1.5)
    results = compare(prob, seeds=(1, 2), n_agents=5, n_iter=3)
    assert list(results) == list(METHODS)
    assert all(r.nfev == 15 for runs in results.values() for r in runs)
    table = comparison_table(results, scale=1e3, unit="mm s")
    lines = table.splitlines()
    assert len(lines) == 2 + len(METHODS)
    for method, line in zip(METHODS, lines[2:]):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == method and cells[1] == "2" and cells[2] == "15"
        finals = [r.cost * 1e3 for r in results[method]]
        assert float(cells[3]) == pytest.approx(np.mean(finals), rel=1e-4)
        assert float(cells[6]) == pytest.approx(min(finals), rel=1e-4)


def test_plot_convergence_writes_png(tmp_path):
    prob = make_problem("pid", duration=1.5)
    res = tune(prob, n_agents=4, n_iter=3, rng=1)
    path = tmp_path / "c.png"
    plot_convergence({"gwo": [res, res]}, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- tuned vs defaults
def _tuned_vs_default(prob):
    res = tune(prob, "gwo", n_agents=10, n_iter=10, rng=1)
    default = prob.default_controller()
    inside = prob.evaluate([default, res.controller]).total
    outside = prob.with_scenarios(validation_scenarios()).evaluate([default, res.controller]).total
    return res, inside, outside


def test_tuned_smc_beats_hand_set_defaults_inside_and_outside_the_tuning_set():
    prob = make_problem("smc")  # the paper's scenarios, 10 s, linear3, IAE
    res, inside, outside = _tuned_vs_default(prob)
    assert inside[1] == res.cost
    assert inside[1] < inside[0]
    assert outside[1] < outside[0]


def test_tuned_dsvsc_beats_hand_set_defaults_inside_and_outside_the_tuning_set():
    prob = make_problem("dsvsc")
    res, inside, outside = _tuned_vs_default(prob)
    assert inside[1] == res.cost
    assert inside[1] < inside[0]
    assert outside[1] < outside[0]


# --------------------------------------------------------------------------- CLI
def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_cli_tune_writes_files_that_simulate_runs(tmp_path, capsys):
    out = tmp_path / "tuned"
    code, text, err = _run(["tune", "--controller", "smc", "--agents", "5", "--iterations", "3",
                            "--seed", "4", "--duration", "2s", "--out", str(out)], capsys)
    assert code == 0, err
    assert "hand-set defaults" in text
    data = tomllib.loads((out / "tuned.toml").read_text())
    assert data["controller"]["kind"] == "smc"
    assert data["tuning"]["seed"] == 4 and data["tuning"]["method"] == "gwo"
    assert data["tuning"]["command"].startswith("ehservo tune --controller smc")
    conv = np.loadtxt(out / "convergence.csv", delimiter=",", skiprows=1)
    assert conv.shape == (3, 3) and conv[:, 1].tolist() == [5, 10, 15]
    assert np.all(np.diff(conv[:, 2]) <= 0) and conv[-1, 2] == pytest.approx(data["tuning"]["cost"])
    assert (out / "convergence.png").stat().st_size > 0
    # the same search from Python gives the same gains, and the file round-trips
    prob = make_problem("smc", duration=2.0)
    res = tune(prob, "gwo", n_agents=5, n_iter=3, rng=4)
    assert read_params_file(out / "tuned.toml")["controller"] == res.controller
    # ehservo simulate runs the tuned controller
    sim = tmp_path / "sim"
    code, text, err = _run(["simulate", "--params", str(out / "tuned.toml"), "--duration", "2s",
                            "--out", str(sim)], capsys)
    assert code == 0, err
    import json

    run = json.loads((sim / "run.json").read_text())
    assert run["controller"] == res.controller.to_dict()


def test_cli_tune_with_plant_parameters_writes_them(tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[plant]\nmt = 30.0\n[daq]\ndelay_samples = 1\n")
    out = tmp_path / "t"
    code, _, err = _run(["tune", "--controller", "pid", "--method", "random", "--agents", "3",
                         "--iterations", "2", "--duration", "1.5s", "--params", str(params),
                         "--out", str(out)], capsys)
    assert code == 0, err
    back = read_params_file(out / "tuned.toml")
    assert back["params"] == SystemParameters(mt=30.0)
    assert back["daq"]["delay_samples"] == 1
    assert back["controller"].name == "pid"


def test_cli_progress_bar_only_on_a_terminal(tmp_path, capsys, monkeypatch):
    argv = ["tune", "--controller", "pid", "--agents", "3", "--iterations", "2", "--duration", "1.5s",
            "--out", str(tmp_path / "p")]
    code, text, _ = _run(argv, capsys)  # captured stdout is not a terminal
    assert code == 0 and "best cost" not in text
    import sys

    monkeypatch.setattr(sys.stdout, "isatty", lambda: True, raising=False)
    code, text, _ = _run(argv, capsys)
    assert code == 0 and "best cost" in text
    code, text, _ = _run(argv + ["--quiet"], capsys)
    assert code == 0 and "best cost" not in text


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--controller", "nope"], "--controller: unknown controller 'nope'"),
        (["--controller", "smc", "--plant", "moon"], "--plant: unknown plant 'moon'"),
        (["--controller", "smc", "--agents", "0"], "'--agents'"),
        (["--controller", "smc", "--method", "de", "--agents", "3"], "differential evolution needs at least 5"),
        (["--controller", "smc", "--gains", "switching=zigzag"], "switching: must be one of"),
        (["--controller", "smc", "--duration", "0"], "--duration"),
        (["--controller", "smc", "--cost", "ise"], "'--cost'"),
    ],
)
def test_cli_tune_errors_are_one_line_exit_2(tmp_path, capsys, argv, match):
    code, _, err = _run(["tune", *argv, "--out", str(tmp_path / "x")], capsys)
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1
    assert match in err


def test_a_new_controller_is_tunable_from_its_class_declaration(monkeypatch):
    """make_problem reads the class's search_space: registering a controller is enough (no optimize/ edit)."""
    from dataclasses import dataclass
    from typing import ClassVar

    from ehservo.control import CONTROLLERS, PID
    from ehservo.control.space import SearchSpace

    @dataclass(frozen=True)
    class NarrowPID(PID):
        name: ClassVar[str] = "narrowpid"
        search_space: ClassVar[SearchSpace] = SearchSpace(
            (Parameter("kp", 2.0, 8.0, "linear"), Parameter("kd", 1e-4, 1e-2)), unless=(("kd", "ki", 0.5),))

    monkeypatch.setitem(CONTROLLERS, "narrowpid", NarrowPID)
    assert "narrowpid" in tunable_controllers() and "openloop" not in tunable_controllers()
    prob = make_problem("narrowpid", duration=1.5)
    assert prob.names == ("kp", "kd") and prob.bounds.tolist() == [[2.0, 8.0], [1e-4, 1e-2]]
    ctrl = prob.to_controller(prob.from_unit([0.0, 1.0]))
    assert type(ctrl) is NarrowPID and (ctrl.kp, ctrl.kd, ctrl.ki) == (5.0, 1e-2, 0.0)
    assert make_problem("narrowpid", fixed={"ki": 0.5}).names == ("kp",)  # the 'unless' condition
    assert make_problem("narrowpid", fixed={"kp": 3.0}).names == ("kd",)


# --------------------------------------------------------------------------- constraints (issue 10)
def test_matched_disturbance_is_the_voltage_that_cancels_the_force():
    """d/b of docs/smc.md: a force F(t) and the voltage -(d/b)(t) together leave the piston at rest.

    Integrates the two physical equations (load-pressure continuity and force balance) with
    scipy, independently of the code's formula, and checks the formula's two terms against it.
    """
    from scipy.integrate import solve_ivp

    from ehservo.model.parameters import SystemParameters
    from ehservo.optimize.tuning.constraints import matched_disturbance

    p = SystemParameters()
    kq = p.Ka * p.Ksv
    amp, w = 150.0, 40.0  # a force F = amp sin(w t) [N]

    unit = dict(coulomb_force=0.0, velocity=0.0)
    k_static = matched_disturbance(p, static_force=1.0, smoothing_velocity=1.0, acceleration=0.0, **unit).static_v
    k_rate = matched_disturbance(p, static_force=1.0, smoothing_velocity=1.0, acceleration=1.0, **unit).rate_v

    def volts(t):  # the code's volt equivalent of F(t) = amp sin(w t): per newton and per newton/second
        return k_static * amp * math.sin(w * t) + k_rate * amp * w * math.cos(w * t)

    def rhs(t, z):
        x, v, pl = z
        f = amp * math.sin(w * t)
        u = volts(t)
        return [v, (p.Ap * pl - p.Bp * v - f) / p.mt, (4 * p.beta_e / p.Vt) * (kq * u - p.Kce * pl - p.Ap * v)]

    # start at the equilibrium of the force: PL = F(0)/Ap = 0, at rest
    sol = solve_ivp(rhs, (0.0, 0.5), [0.0, 0.0, 0.0], rtol=1e-10, atol=1e-14, max_step=1e-4)
    assert np.max(np.abs(sol.y[0])) < 1e-9  # metres: the force is cancelled (without u: ~1e-5 m)
    free = solve_ivp(lambda t, z: [z[1], (p.Ap * z[2] - p.Bp * z[1] - amp * math.sin(w * t)) / p.mt,
                                   (4 * p.beta_e / p.Vt) * (-p.Kce * z[2] - p.Ap * z[1])],
                     (0.0, 0.5), [0.0, 0.0, 0.0], rtol=1e-10, atol=1e-14, max_step=1e-4)
    assert np.max(np.abs(free.y[0])) > 1e3 * np.max(np.abs(sol.y[0]))


def test_dsvsc_outside_its_guarantee_is_infeasible_not_simulated():
    from ehservo.optimize.tuning.constraints import ClampLimit, GuaranteedStep

    prob = make_problem("dsvsc", duration=2.0)
    assert prob.constraints == (GuaranteedStep(0.03), ClampLimit(0.005))
    default = DSVSC()  # guaranteed step 24 mm < 30 mm
    assert default.max_step(prob.design_model) < 0.03
    bd = prob.evaluate([default])
    assert bd.violated[0] and bd.n_runs == 0
    assert prob.penalty / 2 <= bd.total[0] < prob.penalty
    assert bd.margins["guaranteed_step"][0] == pytest.approx(default.max_step(prob.design_model) / 0.03 - 1)
    loose = make_problem("dsvsc", duration=2.0, constraints=(GuaranteedStep(0.02),))
    assert not loose.evaluate([default]).violated[0] and loose.evaluate([default]).total[0] < 1.0
    # graded: further outside costs more
    worse = make_problem("dsvsc", duration=2.0, constraints=(GuaranteedStep(0.06),)).evaluate([default]).total[0]
    assert worse > bd.total[0]


def test_clamp_limit_is_checked_on_the_runs():
    from ehservo.optimize.tuning.constraints import ClampLimit, GuaranteedStep

    fast = DSVSC(P=20.0)  # its fast law saturates the actuator on a 20 mm step
    prob = make_problem("dsvsc", duration=2.0, constraints=(GuaranteedStep(0.02), ClampLimit(0.005)))
    bd = prob.evaluate([DSVSC(), fast])
    assert not bd.violated[0] and bd.margins["clamp_fraction"][0] == 1.0  # the default never clamps
    from ehservo.sim.simulation import simulate

    res = simulate(prob.plant, fast, Step(0.02, at=1.0), duration=2.0)
    share = float(np.mean(res.signals["clamped"]))
    if share > 0.005:
        assert bd.violated[1] and bd.total[1] >= prob.penalty / 2
    assert bd.margins["clamp_fraction"][1] <= 1.0 - share / 0.005 + 1e-12


def test_smc_switching_bound_on_the_bench_only():
    from ehservo.model.registry import make_plant
    from ehservo.optimize.tuning.constraints import SwitchingBound

    assert make_problem("smc", duration=2.0).constraints == ()
    bench = make_problem("smc", make_plant("bench"), duration=2.0)
    (con,) = bench.constraints
    assert isinstance(con, SwitchingBound) and 0.01 < con.min_amplitude < 0.04  # 0.0173 V on the paper sine
    b = bench.design_model.b
    small, big = SMC(eps=0.5 * con.min_amplitude * b), SMC(eps=2.0 * con.min_amplitude * b)
    m = bench.design_margins([small, big])["switching_bound"]
    assert m[0] == pytest.approx(-0.5) and m[1] == pytest.approx(1.0)


def test_constraint_report_and_bounds_in_tuned_toml(tmp_path):
    prob = make_problem("dsvsc", duration=1.5)
    res = tune(prob, n_agents=4, n_iter=2, rng=3)
    report = prob.constraint_report(res.x)
    assert [c["name"] for c in report] == ["guaranteed_step", "clamp_fraction"]
    for c in report:
        assert c["active"] == (0.0 <= c["margin"] < 0.02) and c["satisfied"] == (c["margin"] >= 0)
    x = prob.bounds[:, 1].copy()  # every parameter at its upper bound
    assert prob.on_bound(x) == {name: "high" for name in prob.names}
    assert prob.on_bound(prob.from_unit(np.zeros(prob.dim))) == {}
    if res.controller is not None:
        path = write_tuned_toml(res, tmp_path / "tuned.toml", command="test")
        rec = tomllib.loads(path.read_text())["tuning"]
        assert [c["name"] for c in rec["constraints"]] == ["guaranteed_step", "clamp_fraction"]
        assert set(rec["bounds"]) == set(prob.names) and isinstance(rec["on_bound"], dict)


def test_several_noise_seeds_average_the_cost():
    from ehservo.sim.daq import Daq
    from ehservo.sim.estimators import make_estimator

    noisy = dict(daq=Daq(noise_rms=0.01), estimator=make_estimator("fd", {}))  # the noise reaches the loop
    one = [make_problem("pid", duration=1.5, noise_seed=s, **noisy) for s in (4, 5)]
    both = make_problem("pid", duration=1.5, noise_seeds=(4, 5), **noisy)
    x = one[0].from_unit(np.zeros(one[0].dim))
    assert both.seeds == (4, 5)
    assert both.cost(x) == pytest.approx(0.5 * (one[0].cost(x) + one[1].cost(x)), rel=1e-12)
    assert one[0].cost(x) != one[1].cost(x)
