"""DSVSC (issue 5): design routine, selection strategy, closed loop.

Every reference value here is computed independently of the code under test:
the error model is rebuilt from docs/equations.md §2-§5, ``R`` from a Kronecker
solve, poles with python-control, the selection strategy's r from the formula
in docs/dsvsc.md, its exact integration with scipy's Radau, the plant with
``scipy.linalg.expm`` and metrics with ``ehservo.analysis.metrics`` (tested elsewhere).
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from ehservo.sim.config import read_params_file
from ehservo.control import CONTROLLERS, make_controller, parse_gains
from ehservo.control.dsvsc import (
    DSVSC,
    dsvsc_advance,
    dsvsc_r,
    dsvsc_rate,
    dsvsc_selection,
    dsvsc_step,
)
from ehservo.control.smc import SMC
from ehservo.control.dsvsc_design import OutsideEllipsoidWarning, design_dsvsc
from ehservo.analysis.metrics import chattering_index, sine_metrics, step_metrics, total_variation
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import simulate

M = SystemParameters()
CTRL = DSVSC()
CP = CTRL.pack(M, 1e-3)


# --------------------------------------------------------------------------- independent model
def spec_model(m: SystemParameters) -> tuple[np.ndarray, np.ndarray]:
    """Error model of docs/equations.md §4-§5 from the Table 1 formulas of docs/equations.md §2."""
    omega_h = math.sqrt(4 * m.beta_e * m.Ap**2 / (m.mt * m.Vt))
    xi_h = ((m.Kc + m.Ctp) / m.Ap) * math.sqrt(m.beta_e * m.mt / m.Vt) + (
        m.Bp / (4 * m.Ap)) * math.sqrt(m.Vt / (m.beta_e * m.mt))
    kv = m.Ka * m.Ksv * m.Kf / m.Ap
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -omega_h**2, -2 * xi_h * omega_h]])
    B = np.array([0.0, 0.0, -kv * omega_h**2])
    return A, B


def kron_lyapunov(A0: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """R with A0^T R + R A0 = -Q by the vectorised (Kronecker) linear system."""
    n = A0.shape[0]
    eye = np.eye(n)
    lhs = np.kron(eye, A0.T) + np.kron(A0.T, eye)
    return np.linalg.solve(lhs, -Q.reshape(-1)).reshape(n, n)


A_SPEC, B_SPEC = spec_model(M)
R_SPEC = kron_lyapunov(A_SPEC - np.outer(B_SPEC, CTRL.k), CTRL.Q)


def doc_selection(ctrl: DSVSC, R: np.ndarray, B: np.ndarray, x, uff: float, u0: float):
    """The bounds and r of docs/dsvsc.md, written out again (returns a dict)."""
    x = np.asarray(x, dtype=float)
    a, c = float(ctrl.l @ x), float(ctrl.k @ x)
    g = float(x @ R @ B) * a
    ub = u0 / (1 + ctrl.mu)
    if a != 0:
        ends = sorted(((uff - c - ub) / a, (uff - c + ub) / a))
    elif abs(uff - c) <= ub:
        ends = [-math.inf, math.inf]
    else:
        ends = [0.0, 0.0]
    alpha, beta = max(-ctrl.P, ends[0]), min(ctrl.P, ends[1])
    if alpha > beta:
        alpha = beta = ctrl.P if ends[0] > ctrl.P else -ctrl.P
    lo, hi = min(alpha, 0.0), max(beta, 0.0)
    delta = ctrl.mu * (min(ctrl.P, ub / abs(a)) if a != 0 else ctrl.P)
    kappa = max(ctrl.mu0, (abs(g) + ctrl.mu0 * max(abs(lo), abs(hi))) / delta)

    def h(p):
        if p > hi:
            return ctrl.mu0 * hi + kappa * (p - hi)
        if p < lo:
            return ctrl.mu0 * lo + kappa * (p - lo)
        return ctrl.mu0 * p

    def r(p):
        return ctrl.mu0 if lo <= p <= hi else h(p) / p

    return dict(a=a, c=c, g=g, alpha=alpha, beta=beta, lo=lo, hi=hi, delta=delta, kappa=kappa,
                h=h, r=r, ub=ub)


states = st.tuples(st.floats(-2.0, 2.0), st.floats(-60.0, 60.0), st.floats(-3e3, 3e3))
feedforward = st.floats(-15.0, 15.0)


# --------------------------------------------------------------------------- design routine
def test_default_gains_are_the_documented_pole_placement():
    """k: poles -3, omega_h(-0.2 +/- j sqrt(0.96)); k + l: -40, omega_h(-0.5 +/- j sqrt(0.75))."""
    w = M.omega_h
    for gain, lam, zeta in ((CTRL.k, 3.0, 0.2), (CTRL.k + CTRL.l, 40.0, 0.5)):
        sys = control.ss(A_SPEC - np.outer(B_SPEC, gain), np.zeros((3, 1)), np.eye(3), 0)
        got = np.sort_complex(sys.poles())
        want = np.sort_complex(np.array(
            [-lam, w * complex(-zeta, math.sqrt(1 - zeta**2)), w * complex(-zeta, -math.sqrt(1 - zeta**2))]))
        np.testing.assert_allclose(got, want, rtol=1e-8)


def test_design_lyapunov_solution_and_ellipsoid_level():
    d = CTRL.design(M)
    np.testing.assert_allclose(d.A, A_SPEC, rtol=1e-12)
    np.testing.assert_allclose(d.B, B_SPEC, rtol=1e-12)
    np.testing.assert_allclose(d.R, R_SPEC, rtol=1e-7, atol=1e-7 * np.abs(R_SPEC).max())
    resid = d.A0.T @ d.R + d.R @ d.A0 + d.Q
    assert np.abs(resid).max() <= 1e-9 * np.abs(d.A0.T @ d.R).max()
    assert np.linalg.eigvalsh(d.R).min() > 0
    # c_max: on the ellipsoid boundary max |k^T x| equals the law's tightened limit ub = u0 / (1 + mu)
    ub = M.u0 / (1.0 + CTRL.mu)
    L = np.linalg.cholesky(R_SPEC)  # R = L L^T, x = sqrt(c) L^-T y with |y| = 1
    y = np.random.default_rng(1).standard_normal((3, 20000))
    y /= np.linalg.norm(y, axis=0)
    xs = math.sqrt(d.c_max) * np.linalg.solve(L.T, y)
    assert np.abs(CTRL.k @ xs).max() <= ub * (1 + 1e-9)
    x_star = np.linalg.solve(R_SPEC, CTRL.k)
    x_star *= math.sqrt(d.c_max / (x_star @ R_SPEC @ x_star))
    assert abs(CTRL.k @ x_star) == pytest.approx(ub, rel=1e-7)
    # the largest guaranteed step, from the same closed form
    assert CTRL.max_step(M) == pytest.approx(math.sqrt(d.c_max / R_SPEC[0, 0]) / M.Kf, rel=1e-7)


def test_contains_and_warning_for_steps_inside_and_outside():
    d = CTRL.design(M)
    h = CTRL.max_step(M)
    print(f"\nguaranteed step {h * 1e3:.2f} mm, c_max = {d.c_max:.4g}")
    assert h > 0.02  # the 20 mm step of the paper is inside the guaranteed ellipsoid
    assert d.contains([0.99 * h * M.Kf, 0, 0]) and not d.contains([1.01 * h * M.Kf, 0, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert d.check([M.Kf * 0.02, 0, 0])
    with pytest.warns(OutsideEllipsoidWarning, match="outside the guaranteed ellipsoid"):
        assert not d.check([M.Kf * 0.05, 0, 0])
    with pytest.warns(OutsideEllipsoidWarning):
        CTRL.design(M, x0=[M.Kf * 0.05, 0, 0])


@pytest.mark.parametrize("change, match", [
    (dict(k=[1.0, 0.0, 0.0]), r"k: A - B k\^T is not Hurwitz \(eigenvalue"),
    (dict(Q=np.diag([1.0, -1.0, 1.0])), "Q: not positive definite"),
    (dict(Q=np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])), "Q: not symmetric"),
    (dict(q=0.0), "q: must be > 0"),
    (dict(P=-1.0), "P: must be > 0"),
    (dict(u0=math.nan), "u0: must be finite"),
    (dict(mu=1.0), r"mu: must be in \(0, 1\)"),
    (dict(mu0=0.0), "mu0: must be > 0"),
    (dict(mu0=1.5), r"mu0: must be in \(0, 1\)"),
    (dict(l=[1.0, 2.0]), "l: must have 3 elements"),
    (dict(k=[math.inf, 0.0, 0.0]), "k: must be finite"),
])
def test_bad_designs_name_the_violated_condition(change, match):
    args = dict(A=A_SPEC, B=B_SPEC, k=CTRL.k, l=CTRL.l, Q=CTRL.Q, q=1.0, P=1.0, u0=10.0, mu=0.1,
                mu0=0.5)
    args.update(change)
    with pytest.raises(ValueError, match=match):
        design_dsvsc(**args)


@settings(max_examples=40, deadline=None)
@given(lam=st.floats(0.5, 200.0), zeta=st.floats(0.02, 0.98), scale=st.floats(0.5, 1.5),
       logq=st.tuples(st.floats(-6, 0), st.floats(-10, -3)))
def test_design_on_random_stable_placements(lam, zeta, scale, logq):
    """Any Hurwitz placement designs (R positive definite, residual ~ 0); its mirror image is refused."""
    w = scale * M.omega_h
    poles = [-lam, w * complex(-zeta, math.sqrt(1 - zeta**2)), w * complex(-zeta, -math.sqrt(1 - zeta**2))]
    k = DSVSC.gains_from_poles(M, poles)
    Q = np.diag([1.0, 10 ** logq[0], 10 ** logq[1]])
    d = design_dsvsc(A_SPEC, B_SPEC, k, np.zeros(3), Q, 1.0, 1.0, 10.0, 0.1, 0.5)
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(np.array(poles)), rtol=1e-6)
    assert np.linalg.eigvalsh(d.R).min() > 0
    R = kron_lyapunov(d.A0, Q)
    np.testing.assert_allclose(d.R, R, rtol=1e-6, atol=1e-6 * np.abs(R).max())
    mirror = [lam, poles[1], poles[2]]  # one pole in the right half-plane
    unstable = np.asarray(control.acker(A_SPEC, B_SPEC[:, None], mirror)).reshape(-1)
    with pytest.raises(ValueError, match="not Hurwitz"):
        design_dsvsc(A_SPEC, B_SPEC, unstable, np.zeros(3), Q, 1.0, 1.0, 10.0, 0.1, 0.5)


def test_controller_field_validation_and_gain_encodings(tmp_path):
    with pytest.raises(ValueError, match=r"mu: must be in \(0, 1\)"):
        DSVSC(mu=1.0)
    with pytest.raises(ValueError, match="Q2: must be > 0"):
        DSVSC(Q2=0.0)
    with pytest.raises(ValueError, match="k1: must be finite"):
        DSVSC(k1=math.nan)
    with pytest.raises(ValueError, match="k: A - B k"):  # Hurwitz is a property of the model
        DSVSC(k1=0.5).pack(M, 1e-3)
    assert CONTROLLERS["dsvsc"] is DSVSC
    ctrl = make_controller("dsvsc", parse_gains("k1=-2.5,q=0.3,mu0=0.2,P=2"))
    assert (ctrl.k1, ctrl.q, ctrl.mu0, ctrl.P, ctrl.l1) == (-2.5, 0.3, 0.2, 2.0, CTRL.l1)
    with pytest.raises(ValueError, match="unknown gain"):
        make_controller("dsvsc", {"kp": 1.0})
    path = tmp_path / "p.toml"
    path.write_text('[controller]\nkind = "dsvsc"\ngains = { q = 0.4, l1 = -20.0, Q3 = 1e-7 }\n')
    ctrl = read_params_file(path)["controller"]
    assert isinstance(ctrl, DSVSC) and (ctrl.q, ctrl.l1, ctrl.Q3) == (0.4, -20.0, 1e-7)
    assert DSVSC.from_gains(CTRL.gains()) == CTRL


# --------------------------------------------------------------------------- selection strategy
@settings(max_examples=300, deadline=None)
@given(x=states, p=st.floats(-2.0, 2.0), uff=feedforward)
def test_lyapunov_identity_on_random_states(x, p, uff):
    """V' = -x^T Q x - 2 p^2 r(p, x), with x' = (A0 - p B l^T) x and p' from the controller."""
    x = np.array(x)
    A0 = A_SPEC - np.outer(B_SPEC, CTRL.k)
    xdot = (A0 - p * np.outer(B_SPEC, CTRL.l)) @ x
    pdot = dsvsc_rate(CP, p, x, uff)
    r = dsvsc_r(CP, p, x, uff)
    assert r > 0
    vdot = 2 * x @ R_SPEC @ xdot + 2 * CTRL.q * p * pdot
    rhs = -x @ CTRL.Q @ x - 2 * p * p * r
    scale = abs(2 * x @ R_SPEC @ xdot) + abs(x @ CTRL.Q @ x) + abs(2 * CTRL.q * p * pdot) + 1e-300
    assert abs(vdot - rhs) <= 1e-8 * scale
    # the selection strategy itself: q p' = x^T R B l^T x - p r
    want = (x @ R_SPEC @ B_SPEC * (CTRL.l @ x) - p * r) / CTRL.q
    assert pdot == pytest.approx(want, rel=1e-7, abs=1e-9 * abs(x @ R_SPEC @ B_SPEC * (CTRL.l @ x)) / CTRL.q)


@settings(max_examples=300, deadline=None)
@given(x=states, uff=feedforward, ctrl=st.sampled_from([CTRL, DSVSC(P=0.3, mu=0.2)]))
def test_bounds_are_the_admissible_interval(x, uff, ctrl):
    """alpha, beta: the extreme p with |p| <= P and |u_ff - (k + p l)^T x| <= u0 / (1 + mu)."""
    cp = ctrl.pack(M, 1e-3)
    x = np.array(x)
    a, c, g, alpha, beta, lo, hi, kappa = dsvsc_selection(cp, x, uff)
    ub = M.u0 / (1 + ctrl.mu)

    def ok(p, tol=1e-9):
        return abs(p) <= ctrl.P * (1 + 1e-12) and abs(uff - c - p * (ctrl.l @ x)) <= ub * (1 + tol) + tol

    grid = np.linspace(-ctrl.P, ctrl.P, 4001)
    adm = grid[[ok(p) for p in grid]]
    assert alpha <= beta and lo == min(alpha, 0.0) and hi == max(beta, 0.0)
    if adm.size:
        assert ok(alpha) and ok(beta)
        assert alpha <= adm.min() + 1e-12 and beta >= adm.max() - 1e-12
        eps = 1e-6 * max(1.0, abs(alpha), abs(beta))
        assert alpha == -ctrl.P or not ok(alpha - eps, tol=0)
        assert beta == ctrl.P or not ok(beta + eps, tol=0)
    ref = doc_selection(ctrl, ctrl.design(M).R, B_SPEC, x, uff, M.u0)
    for name, got in (("alpha", alpha), ("beta", beta), ("kappa", kappa), ("g", g)):
        assert got == pytest.approx(ref[name], rel=1e-9, abs=1e-12), name


@settings(max_examples=300, deadline=None)
# subnormal p excluded: h(p) = kappa p underflows in the reference below, not in the controller
@given(x=states, uff=feedforward, p=st.floats(-3.0, 3.0, allow_subnormal=False),
       ctrl=st.sampled_from([CTRL, DSVSC(P=0.3, mu=0.2)]))
def test_r_positive_continuous_and_driving_back(x, uff, p, ctrl):
    cp = ctrl.pack(M, 1e-3)
    x = np.array(x)
    ref = doc_selection(ctrl, ctrl.design(M).R, B_SPEC, x, uff, M.u0)
    r = dsvsc_r(cp, p, x, uff)
    assert r > 0 and r >= ctrl.mu0 * (1 - 1e-12) and r <= ref["kappa"] * (1 + 1e-12)
    assert r == pytest.approx(ref["r"](p), rel=1e-9)
    lo, hi, kappa, delta = ref["lo"], ref["hi"], ref["kappa"], ref["delta"]
    if lo < p < hi:
        assert r == ctrl.mu0
    for edge in (lo, hi):  # continuity: r -> mu0 from outside, linearly in the distance
        if edge != 0:
            for side in (-1, 1):
                e = 1e-9 * max(1.0, abs(edge))
                assert abs(dsvsc_r(cp, edge + side * e, x, uff) - ctrl.mu0) <= 2 * kappa * e / abs(edge)
    # outside the hull [lo, hi] (bounds and 0) by more than delta, p is driven back
    assert dsvsc_rate(cp, hi + 2 * delta + abs(p), x, uff) < 0
    assert dsvsc_rate(cp, lo - 2 * delta - abs(p), x, uff) > 0
    # frozen x: the equilibrium lies within delta of the hull; with 0 admissible, |u| <= u0 there
    p_inf = dsvsc_advance(cp, p, x, uff, 1e4)
    assert lo - delta * (1 + 1e-9) <= p_inf <= hi + delta * (1 + 1e-9)
    if ref["alpha"] <= 0 <= ref["beta"] and abs(uff - ref["c"]) <= ref["ub"]:
        assert abs(uff - ref["c"] - p_inf * ref["a"]) <= M.u0 * (1 + 1e-9)


@settings(max_examples=60, deadline=None)
@given(x=states, uff=feedforward, p=st.floats(-2.0, 2.0), T=st.floats(1e-5, 0.05),
       ctrl=st.sampled_from([CTRL, DSVSC(P=0.3, mu=0.2, q=0.01)]))
def test_exact_selection_step_matches_radau(x, uff, p, T, ctrl):
    """The in-step integration equals scipy's Radau on q p' = g - p r(p, x) (x held)."""
    cp = ctrl.pack(M, 1e-3)
    x = np.array(x)
    ref = doc_selection(ctrl, ctrl.design(M).R, B_SPEC, x, uff, M.u0)
    sol = solve_ivp(lambda t, y: [(ref["g"] - ref["h"](y[0])) / ctrl.q], (0.0, T), [p],
                    method="Radau", rtol=1e-10, atol=1e-12 * max(1.0, abs(p)))
    want = sol.y[0, -1]
    got = dsvsc_advance(cp, p, x, uff, T)
    span = max(abs(p), abs(want), ref["hi"] - ref["lo"], 1e-6)
    assert got == pytest.approx(want, abs=1e-7 * span)


def test_compiled_step_equals_its_python_body():
    rng = np.random.default_rng(3)
    for _ in range(200):
        rd = rng.normal(size=4) * [1.0, 5.0, 50.0, 500.0]
        xh = rng.normal(size=3) * [1.0, 20.0, 1e3]
        cs1 = np.array([rng.normal()])
        cs2 = cs1.copy()
        log1, log2 = np.zeros(4), np.zeros(4)
        u1 = dsvsc_step(CP, cs1, rd, xh, 1e-3, log1)
        u2 = dsvsc_step.py_func(CP, cs2, rd, xh, 1e-3, log2)
        assert u1 == pytest.approx(u2, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(log1, log2, rtol=1e-12, atol=1e-15)


# --------------------------------------------------------------------------- closed loop
def python_closed_loop(ctrl: DSVSC, m: SystemParameters, ref: np.ndarray, ts: float):
    """The sampled loop on the third-order plant, written from the docs without the package."""
    A = A_SPEC  # plant in SI: x_pos''' = -a2 x_vel - a3 x_acc + (b / Kf) u
    Bp = -B_SPEC / m.Kf  # x_pos''' = ... + (b / Kf) u
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3] = A, Bp
    phi = expm(aug * ts)
    ad, bd = phi[:3, :3], phi[:3, 3]
    R = kron_lyapunov(A_SPEC - np.outer(B_SPEC, ctrl.k), ctrl.Q)
    xp, p = np.zeros(3), 0.0
    out = {"y": [], "u": [], "p": []}
    a2, a3, b = -A_SPEC[2, 1], -A_SPEC[2, 2], -B_SPEC[2]
    for rk in ref:
        rd = m.Kf * rk
        x = rd[:3] - m.Kf * xp
        uff = (a2 * rd[1] + a3 * rd[2] + rd[3]) / b
        s = doc_selection(ctrl, R, B_SPEC, x, uff, m.u0)
        sol = solve_ivp(lambda t, y: [(s["g"] - s["h"](y[0])) / ctrl.q], (0.0, ts), [p],
                        method="Radau", rtol=1e-11, atol=1e-14)
        p = sol.y[0, -1]
        u = float(np.clip(uff - (s["c"] + p * s["a"]), -m.u0, m.u0))
        out["y"].append(xp[0])
        out["u"].append(u)
        out["p"].append(p)
        xp = ad @ xp + bd * u
    return {k: np.array(v) for k, v in out.items()}


def test_compiled_loop_matches_an_independent_python_loop():
    """300 samples of a 20 mm step with the |p| <= P bound active (P = 0.3)."""
    ctrl = DSVSC(P=0.3)
    res = simulate(Linear3Plant(M), ctrl, Step(0.02), duration=0.299, ts=1e-3)
    ref = Step(0.02).evaluate(res.t)
    py = python_closed_loop(ctrl, M, ref, 1e-3)
    assert res.signals["p"].max() > 0.29  # the bound was reached
    np.testing.assert_allclose(res.signals["p"], py["p"], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(res.u, py["u"], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(res.y, py["y"], rtol=1e-6, atol=1e-11)


def _error_states(res, kf):
    """Volt-scale error state from the logged reference and plant states (step: r' = r'' = 0)."""
    return np.column_stack((kf * (res.r - res.signals["x_pos"]), -kf * res.signals["x_vel"],
                            -kf * res.signals["x_acc"]))


def _check_guarantee(ctrl, res, label):
    """V non-increasing, no clamp, |u| <= u0, p within its bounds (+ delta), x and p -> 0."""
    V, p = res.signals["V"], res.signals["p"]
    alpha, beta = res.signals["alpha"], res.signals["beta"]
    x = _error_states(res, M.Kf)
    a = x @ ctrl.l
    ub = M.u0 / (1 + ctrl.mu)
    delta = ctrl.mu * np.minimum(ctrl.P, ub / np.maximum(np.abs(a), 1e-300))
    rise = np.max(np.diff(V))
    print(f"\n{label}: V {V[0]:.4g} -> {V[-1]:.3g}, max dV {rise:.3g} (tol 1e-12 V0), "
          f"max|u| {np.abs(res.u).max():.3f} V, clamped {int(res.signals['clamped'].sum())}, "
          f"max(p - beta) {np.max(p - beta):.3g}, max(alpha - p) {np.max(alpha - p):.3g}, "
          f"max delta {delta.max():.3g}")
    assert rise <= 1e-12 * V[0]                                   # tolerance: 1e-12 V(0)
    assert np.all(res.signals["clamped"] == 0) and np.abs(res.u).max() <= M.u0
    assert np.all(p <= beta + delta * (1 + 1e-9)) and np.all(p >= alpha - delta * (1 + 1e-9))
    assert np.abs(x[-1]).max() <= 1e-9 * np.abs(x).max()
    assert abs(p[-1]) <= 1e-3 * max(np.abs(p).max(), 1e-300)


@pytest.mark.parametrize("ctrl", [CTRL, DSVSC(P=0.3)], ids=["default", "P=0.3 (bound active)"])
def test_lyapunov_guarantee_on_a_20mm_step(ctrl):
    """Inside the ellipsoid (20 mm step), finely sampled (ts = 0.1 ms) for 10 s."""
    d = ctrl.design(M)
    assert d.contains([0.02 * M.Kf, 0, 0])
    res = simulate(Linear3Plant(M), ctrl, Step(0.02), duration=10.0, ts=1e-4)
    _check_guarantee(ctrl, res, f"20 mm step, {ctrl.P=}")


def _inside_states(ctrl, n, seed):
    """Volt-scale error states at 90 % of the ellipsoid boundary in random directions."""
    d = ctrl.design(M)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        direction = rng.standard_normal(3) * [1.0, 30.0, 3e3]
        out.append(0.9 * d.max_scale(direction) * direction)
    return out


def _settling(t, y, band=0.05):
    """Last time |y| is outside band * max|y| (regulation to 0)."""
    outside = np.nonzero(np.abs(y) > band * np.abs(y).max())[0]
    return t[outside[-1] + 1] if outside.size and outside[-1] + 1 < t.size else t[-1]


def test_guarantee_and_speedup_from_initial_states_in_the_ellipsoid():
    """Regulation from rest-free initial states inside the ellipsoid: guarantee + faster than k."""
    linear = DSVSC(**{**CTRL.gains(), "l1": 0.0, "l2": 0.0, "l3": 0.0})
    for i, xe in enumerate(_inside_states(CTRL, 3, seed=7)):
        x0 = -xe / M.Kf  # error = -Kf [x_pos, x_vel, x_acc] for r = 0
        res = simulate(Linear3Plant(M), CTRL, Step(0.0), duration=10.0, ts=1e-4, x0=x0)
        _check_guarantee(CTRL, res, f"initial state {i} {np.round(xe, 4).tolist()}")
        lin = simulate(Linear3Plant(M), linear, Step(0.0), duration=10.0, ts=1e-4, x0=x0)
        assert np.all(lin.signals["clamped"] == 0)
        t_d, t_k = _settling(res.t, res.y), _settling(lin.t, lin.y)
        print(f"  settling (5 %): DSVSC {t_d:.3f} s, k alone {t_k:.3f} s")
        assert t_d < t_k


def test_settles_faster_than_k_alone_on_the_20mm_step():
    linear = DSVSC(**{**CTRL.gains(), "l1": 0.0, "l2": 0.0, "l3": 0.0})
    times = {}
    for label, ctrl in (("DSVSC", CTRL), ("k alone", linear)):
        res = simulate(Linear3Plant(M), ctrl, Step(0.02, at=1.0), duration=10.0)
        m = step_metrics(res.t, res.y, final_value=0.02, t0=1.0)
        assert np.all(res.signals["clamped"] == 0) and np.abs(res.u).max() <= M.u0
        times[label] = m.settling_time_s
        print(f"\n{label}: settling {m.settling_time_s:.3f} s, rise {m.rise_time_s:.3f} s, "
              f"overshoot {m.overshoot_pct:.2f} %, max|u| {np.abs(res.u).max():.2f} V")
    assert times["DSVSC"] < 0.5 * times["k alone"]


def test_control_is_smooth_compared_with_sign_smc():
    """Total variation and chattering index on the paper's 20 mm step vs the sign-switching SMC."""
    out = {}
    for label, ctrl in (("DSVSC", CTRL), ("SMC sign", SMC(switching="sign"))):
        res = simulate(Linear3Plant(M), ctrl, Step(0.02, at=1.0), duration=10.0)
        late = res.t >= 2.0
        out[label] = (total_variation(res.u), chattering_index(res.u, 1e-3),
                      total_variation(res.u[late]), chattering_index(res.u[late], 1e-3))
        print(f"\n{label}: TV {out[label][0]:.4g} V, chattering index {out[label][1]:.4g}; "
              f"after 2 s: TV {out[label][2]:.3g} V, index {out[label][3]:.3g}")
    d, s = out["DSVSC"], out["SMC sign"]
    assert d[0] < 0.1 * s[0] and d[1] < 0.3 * s[1]
    assert d[2] < 1e-3 * s[2] and d[3] < 0.1 * s[3]


def test_paper_sine_is_tracked():
    res = simulate(Linear3Plant(M), CTRL, Sine(0.02, 0.4 * math.pi), duration=10.0)
    m = sine_metrics(res.t, res.y, amplitude=0.02, omega=0.4 * math.pi)
    print(f"\nsine 20 mm, 0.4 pi rad/s: attenuation {m.amplitude_attenuation_pct:.4f} %, "
          f"phase lag {m.phase_lag_deg:.4f} deg")
    assert abs(m.amplitude_attenuation_pct) <= 1.0 and abs(m.phase_lag_deg) <= 1.0
    assert np.all(res.signals["clamped"] == 0)


def test_csv_has_the_dsvsc_columns(tmp_path):
    res = simulate(Linear3Plant(M), CTRL, Step(0.02, at=0.1), duration=0.5)
    from ehservo.sim.timeseries import split_header

    cells = res.to_csv(tmp_path / "ts.csv").read_text().splitlines()[0].split(",")
    header = [split_header(c)[0] for c in cells]
    assert cells[:5] == ["t [s]", "r [m]", "y [m]", "u [V]", "e [m]"] and "p [1]" in cells
    assert header[:5] == ["t", "r", "y", "u", "e"]
    assert {"p", "alpha", "beta", "V", "clamped"} <= set(header)


# --------------------------------------------------------------------------- the paper's gains
def test_paper_gains_on_the_pair_e1_e2_in_si():
    """k = [-51, 1.38], l = [18.7, -51.4] on (e1 [m], e2 [m/s]) stabilise; on volts they do not."""
    ctrl = DSVSC.paper_preset(M)
    # third-order error model, gains divided by Kf (x = Kf e), no e3 gain
    a0 = control.ss(A_SPEC - np.outer(B_SPEC, ctrl.k), np.zeros((3, 1)), np.eye(3), 0)
    assert np.all(a0.poles().real < 0)
    slow = a0.poles()[np.argmin(np.abs(a0.poles()))]
    assert slow.real == pytest.approx(-1.22, abs=0.01)
    # second-order model with the hydraulics as a lag: e2' = -(a2/a3) e2 - (b/(a3 Kf)) u [m]
    a2, a3, b = -A_SPEC[2, 1], -A_SPEC[2, 2], -B_SPEC[2]
    Ar = np.array([[0.0, 1.0], [0.0, -a2 / a3]])
    Br = np.array([[0.0], [-b / (a3 * M.Kf)]])
    for p in (-0.5, 0.0, 0.5, 1.0):
        kl = np.array([-51.0, 1.38]) + p * np.array([18.7, -51.4])
        assert np.all(control.ss(Ar - Br @ kl[None, :], np.zeros((2, 1)), np.eye(2), 0).poles().real < 0)
    # read as volt-scale gains on the third-order model they are not a stabilising k
    with pytest.raises(ValueError, match="not Hurwitz"):
        DSVSC(k1=-51.0, k2=1.38, k3=0.0, l1=18.7, l2=-51.4, l3=0.0).pack(M, 1e-3)


@pytest.mark.parametrize("plant", [Linear3Plant(M), Linear5Plant(M)], ids=["linear3", "linear5"])
def test_paper_preset_works_in_closed_loop(plant):
    ctrl = DSVSC.paper_preset(M)
    linear = DSVSC(**{**ctrl.gains(), "l1": 0.0, "l2": 0.0})
    t = {}
    for label, c in (("paper preset", ctrl), ("its k alone", linear)):
        res = simulate(plant, c, Step(0.02, at=1.0), duration=10.0)
        m = step_metrics(res.t, res.y, final_value=0.02, t0=1.0)
        assert np.all(res.signals["clamped"] == 0)
        assert abs(res.e[-1]) < 1e-4
        t[label] = m.settling_time_s
        print(f"\n{plant.name} {label}: settling {m.settling_time_s:.3f} s, overshoot {m.overshoot_pct:.2f} %")
    assert t["paper preset"] < t["its k alone"]
    sine = simulate(plant, ctrl, Sine(0.02, 0.4 * math.pi), duration=10.0)
    m = sine_metrics(sine.t, sine.y, amplitude=0.02, omega=0.4 * math.pi)
    assert abs(m.amplitude_attenuation_pct) <= 1.0 and abs(m.phase_lag_deg) <= 1.0


# --------------------------------------------------------------------------- issue 21: the guarantee
def _kron_lyapunov(A0, Q):
    """R of A0^T R + R A0 = -Q by the Kronecker (vectorised) form: independent of scipy's solver."""
    n = A0.shape[0]
    eye = np.eye(n)
    M_ = np.kron(eye, A0.T) + np.kron(A0.T, eye)
    R = np.linalg.solve(M_, -Q.reshape(-1, order="F")).reshape(n, n, order="F")
    return 0.5 * (R + R.T)


@pytest.mark.parametrize("which", ["default", "shipped"])
def test_guaranteed_level_is_the_largest_ellipsoid_inside_the_enforced_slab(which):
    """c_max = min {x^T R x : k^T x = ub}, ub = u0/(1+mu), found by scipy.optimize from R and k directly."""
    from scipy.optimize import minimize

    from ehservo.study.tuned import load_tuned

    ctrl = CTRL if which == "default" else DSVSC(**load_tuned(None)["dsvsc"].gains)
    A0 = A_SPEC - np.outer(B_SPEC, ctrl.k)
    R = _kron_lyapunov(A0, ctrl.Q)
    ub = M.u0 / (1.0 + ctrl.mu)
    scale = np.sqrt(np.diag(R))  # well-conditioned variables z = scale * x
    res = minimize(lambda z: float(np.sum((z / scale) @ R @ (z / scale))), x0=np.ones(3) * 0.1,
                   constraints=[{"type": "eq", "fun": lambda z: float(ctrl.k @ (z / scale)) - ub}],
                   method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
    assert res.success
    assert ctrl.design(M).c_max == pytest.approx(res.fun, rel=1e-4)
    # the largest guaranteed step: the largest h with (Kf h e1)^T R (Kf h e1) <= c_max
    h = math.sqrt(res.fun / R[0, 0]) / M.Kf
    assert ctrl.max_step(M) == pytest.approx(h, rel=5e-3)
    if which == "shipped":  # the shipped gains were tuned with the old level (u0): 30.09 mm then, 27.4 mm now
        assert 0.027 < h < 0.0275


def test_frozen_hurwitz_interval_matches_an_eigenvalue_scan():
    """The closed-form interval of p against a bisection on the eigenvalues of A - B (k + p l)^T."""
    from ehservo.control.dsvsc_design import frozen_hurwitz_interval
    from ehservo.study.tuned import load_tuned

    def stable(ctrl, p):
        return np.linalg.eigvals(A_SPEC - np.outer(B_SPEC, ctrl.k + p * ctrl.l)).real.max() < 0.0

    def edge(ctrl, inside, outside):
        for _ in range(200):
            mid = 0.5 * (inside + outside)
            inside, outside = (mid, outside) if stable(ctrl, mid) else (inside, mid)
        return inside

    for ctrl in (CTRL, DSVSC(**load_tuned(None)["dsvsc"].gains), DSVSC.paper_preset(M)):
        lo, hi = frozen_hurwitz_interval(A_SPEC, B_SPEC, ctrl.k, ctrl.l)
        for bound, far in ((hi, 1e4), (lo, -1e4)):
            if math.isinf(bound):
                assert all(stable(ctrl, p) for p in np.linspace(0.0, far / 100.0, 400))
            else:
                assert not stable(ctrl, far) or not stable(ctrl, bound + np.sign(bound) * 1e-6)
                assert edge(ctrl, 0.0, bound * 1.5) == pytest.approx(bound, rel=1e-6)
    shipped = DSVSC(**load_tuned(None)["dsvsc"].gains)
    lo, hi = frozen_hurwitz_interval(A_SPEC, B_SPEC, shipped.k, shipped.l)
    assert 1.0 < hi < 1.05 < shipped.P  # the shipped P = 2.2 reaches beyond the Hurwitz range


def test_feedforward_off_is_the_papers_eq26():
    """feedforward=False: u = -(k + p l)^T x whatever the reference derivatives; True adds z / b."""
    from ehservo.control.dsvsc import dsvsc_step

    rd = np.array([0.5, 2.0, -30.0, 400.0])
    xh = np.array([0.4, 1.5, -20.0])
    outs = {}
    for ff in (True, False):
        ctrl = DSVSC(feedforward=ff)
        cp = ctrl.pack(M, 1e-3)
        cs = np.zeros(1)
        log = np.zeros(4)
        outs[ff] = (dsvsc_step(np.asarray(cp, dtype=float), cs, rd, xh, 1e-3, log), cs[0])
    x = rd[:3] - xh
    z = M.a2 * rd[1] + M.a3 * rd[2] + rd[3]
    u_off, p_off = outs[False]
    assert u_off == pytest.approx(-(CTRL.k + p_off * CTRL.l) @ x, rel=1e-12)
    u_on, p_on = outs[True]
    assert u_on == pytest.approx(z / M.b - (CTRL.k + p_on * CTRL.l) @ x, rel=1e-12)
    with pytest.raises(ValueError, match="feedforward"):
        DSVSC(feedforward=0.5)
