"""The DSVSC's compiled laws and its class pinned by hand (issue 25, fourth session): ``control/dsvsc.py``.

The selection strategy's quantities (paper Eqs. 34-39 with docs/dsvsc.md's r) are written out again
from the documented layout of ``cp`` on hand-made states that reach every branch (ub = 8 exactly,
``a = l^T x`` of either sign or exactly 0, bounds cut by P, ``w`` exactly on ``+-ub``); the exact
in-step integration of ``p`` is checked against scipy's Radau; gains against scipy's ``place_poles``,
``R`` against a Kronecker solve (helpers from ``test_mutation_dsvsc.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_mutation_dsvsc import kron_lyapunov, pair, scipy_gain, table1_model

from ehservo.control import DSVSC
from ehservo.control.dsvsc import (
    PAPER_GAINS_M,
    dsvsc_advance,
    dsvsc_r,
    dsvsc_rate,
    dsvsc_selection,
    dsvsc_step,
)
from ehservo.control.dsvsc_design import OutsideEllipsoidWarning
from ehservo.model.parameters import SystemParameters

M = SystemParameters()


def cp_of(*, a2=4.0, a3=2.0, b=3.0, u0=10.0, k=(0.0, 0.0, 0.0), l=(1.0, 0.0, 0.0), R=np.eye(3), q=0.5,
          mu0=0.5, mu=0.25, P=2.0, RB=(0.0, 0.0, 0.0), ff=1.0) -> np.ndarray:
    """cp in the documented order [a2, a3, b, u0, k (3), l (3), R (9, row-major), q, mu0, mu, P, RB (3), ff]."""
    return np.array([a2, a3, b, u0, *k, *l, *np.asarray(R, float).ravel(), q, mu0, mu, P, *RB, ff], float)


def ref_selection(cp: np.ndarray, x, uff: float) -> dict:
    """docs/dsvsc.md's bounds, hull, delta and kappa, from the documented cp order."""
    u0, k, l, R = cp[3], cp[4:7], cp[7:10], cp[10:19].reshape(3, 3)
    mu0, mu, P, RB = cp[20], cp[21], cp[22], cp[23:26]
    x = np.asarray(x, float)
    a, c = float(l @ x), float(k @ x)
    g = float(RB @ x) * a
    ub = u0 / (1 + mu)
    w = uff - c
    if a != 0:
        lower, upper = sorted(((w - ub) / a, (w + ub) / a))
    elif abs(w) <= ub:
        lower, upper = -math.inf, math.inf
    else:
        lower, upper = 0.0, 0.0
    alpha, beta = max(-P, lower), min(P, upper)
    if alpha > beta:
        alpha = beta = P if lower > P else -P
    lo, hi = min(alpha, 0.0), max(beta, 0.0)
    delta = mu * (min(P, ub / abs(a)) if a != 0 else P)
    kappa = max(mu0, (abs(g) + mu0 * max(abs(lo), abs(hi))) / delta)
    return dict(a=a, c=c, g=g, alpha=alpha, beta=beta, lo=lo, hi=hi, kappa=kappa, delta=delta, ub=ub,
                mu0=mu0, q=cp[19], R=R)


def _h_ref(s: dict, p: float) -> float:
    if p > s["hi"]:
        return s["mu0"] * s["hi"] + s["kappa"] * (p - s["hi"])
    if p < s["lo"]:
        return s["mu0"] * s["lo"] + s["kappa"] * (p - s["lo"])
    return s["mu0"] * p


# ub = 10 / 1.25 = 8 exactly; l = [1, 0, 0] so a = x1 unless said otherwise
SELECTION_CASES = {
    "a > 0, inside [-P, P]": (cp_of(k=(0.5, 0.0, 0.0), RB=(0.3, -0.2, 0.1)), [2.0, 1.0, -1.0], 3.0),
    "a < 0": (cp_of(k=(0.5, 0.0, 0.0), RB=(0.3, -0.2, 0.1)), [-4.0, 1.0, -1.0], 1.0),
    "a < 0, both ends inside": (cp_of(RB=(0.3, -0.2, 0.1)), [-8.0, 1.0, -1.0], 2.0),     # [-1.25, 0.75]
    "a > 0, both ends inside": (cp_of(RB=(0.3, -0.2, 0.1)), [8.0, 1.0, -1.0], 2.0),      # [-0.75, 1.25]
    "a > 0, upper end cut by P": (cp_of(RB=(1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 5.0),     # [-3, 13] -> [-2, 2]
    "lower == P exactly": (cp_of(), [1.0, 0.0, 0.0], 10.0),                           # [2, 18] -> alpha = beta = 2
    "above P": (cp_of(), [1.0, 0.0, 0.0], 11.0),                                      # [3, 19]: alpha = beta = P
    "below -P": (cp_of(), [1.0, 0.0, 0.0], -11.0),                                    # [-19, -3]: -P
    "a < 0, above P": (cp_of(), [-1.0, 0.0, 0.0], -11.0),                             # [3, 19]
    "a = 0, |w| < ub": (cp_of(l=(0.0, 1.0, 0.0)), [1.0, 0.0, 2.0], 3.0),
    "a = 0, w = ub exactly": (cp_of(), [0.0, 0.0, 0.0], 8.0),
    "a = 0, w = -ub exactly": (cp_of(), [0.0, 0.0, 0.0], -8.0),
    "a = 0, w > ub": (cp_of(), [0.0, 0.0, 0.0], 9.0),
    "a = 0, w < -ub": (cp_of(), [0.0, 0.0, 0.0], -9.0),
    "ub / |a| < P (delta from a)": (cp_of(RB=(0.0, 1.0, 0.0)), [16.0, 3.0, 0.0], 20.0),  # [0.75, 1.75]
    "|lo| > |hi|": (cp_of(RB=(0.0, 1.0, 0.0)), [16.0, 3.0, 0.0], -20.0),               # [-1.75, -0.75]
    "P < ub / |a| (delta = mu P)": (cp_of(P=0.1, mu=0.25), [1e-3, 0.0, 0.0], 0.0),
    "default controller": (CP := DSVSC().pack(M, 1e-3), [0.01, -0.3, 20.0], 0.4),
    # mu0 = 0.3: kappa + (mu0 - kappa) rounds to 0.30000000000000004 (kappa = 2.4506)
    "mu0 = 0.3, kappa not a round number": (cp_of(mu0=0.3, RB=(0.37, 0.0, 0.0)), [1.3, 0.0, 0.0], 0.7),
}


@pytest.mark.parametrize("case", list(SELECTION_CASES))
def test_selection_quantities_by_hand(case):
    cp, x, uff = SELECTION_CASES[case]
    got = dsvsc_selection(cp, np.array(x, float), uff)
    ref = ref_selection(cp, x, uff)
    names = ("a", "c", "g", "alpha", "beta", "lo", "hi", "kappa")
    assert len(got) == 8
    for name, value in zip(names, got):
        assert value == pytest.approx(ref[name], rel=1e-12, abs=1e-300), (case, name)


def test_selection_cases_reach_every_branch():
    """The hand cases above: the expected bounds written out (ub = 8, P = 2, mu = 0.25)."""
    want = {"lower == P exactly": (2.0, 2.0), "above P": (2.0, 2.0), "below -P": (-2.0, -2.0),
            "a < 0, above P": (2.0, 2.0), "a = 0, w = ub exactly": (-2.0, 2.0), "a = 0, w = -ub exactly": (-2.0, 2.0),
            "a = 0, w > ub": (0.0, 0.0), "a = 0, w < -ub": (0.0, 0.0), "a > 0, upper end cut by P": (-2.0, 2.0),
            "ub / |a| < P (delta from a)": (0.75, 1.75), "|lo| > |hi|": (-1.75, -0.75),
            "a < 0, both ends inside": (-1.25, 0.75), "a > 0, both ends inside": (-0.75, 1.25)}
    for case, (alpha, beta) in want.items():
        cp, x, uff = SELECTION_CASES[case]
        got = dsvsc_selection(cp, np.array(x, float), uff)
        assert (got[3], got[4]) == pytest.approx((alpha, beta), rel=1e-15), case
    # kappa by hand: ub / |a| = 0.5 < P -> delta = 0.25 * 0.5; g = x2 * a = 48; max(|lo|, |hi|) = 1.75
    cp, x, uff = SELECTION_CASES["ub / |a| < P (delta from a)"]
    assert dsvsc_selection(cp, np.array(x, float), uff)[7] == pytest.approx((48 + 0.5 * 1.75) / 0.125, rel=1e-14)
    cp, x, uff = SELECTION_CASES["a = 0, w > ub"]     # delta = mu P = 0.5, g = 0, hull [0, 0]: kappa = mu0
    assert dsvsc_selection(cp, np.array(x, float), uff)[7] == 0.5
    cp, x, uff = SELECTION_CASES["P < ub / |a| (delta = mu P)"]   # hull [-0.1, 0.1], delta = 0.25 * 0.1
    assert dsvsc_selection(cp, np.array(x, float), uff)[7] == pytest.approx(0.5 * 0.1 / 0.025, rel=1e-14)


@pytest.mark.parametrize("case", list(SELECTION_CASES))
def test_r_and_rate_by_hand(case):
    cp, x, uff = SELECTION_CASES[case]
    x = np.array(x, float)
    s = ref_selection(cp, x, uff)
    for p in (s["lo"] - 0.7, s["lo"] - 1e-3, s["lo"], 0.5 * (s["lo"] + s["hi"]), s["hi"], s["hi"] + 1e-3,
              s["hi"] + 0.9, 3.0, -3.0):
        if p == 0.0:
            continue
        r = dsvsc_r(cp, p, x, uff)
        want_r = s["mu0"] if s["lo"] <= p <= s["hi"] else _h_ref(s, p) / p
        assert r == pytest.approx(want_r, rel=1e-12), (case, p)
        rate = dsvsc_rate(cp, p, x, uff)
        assert rate == pytest.approx((s["g"] - _h_ref(s, p)) / s["q"], rel=1e-12, abs=1e-12 * abs(s["g"])), (case, p)


def _radau(cp, p, x, uff, T):
    s = ref_selection(cp, x, uff)
    sol = solve_ivp(lambda t, y: [(s["g"] - _h_ref(s, y[0])) / s["q"]], (0.0, T), [p], method="Radau",
                    rtol=1e-11, atol=1e-13)
    return float(sol.y[0, -1])


ADVANCE_CASES = [
    # cp, x, uff, p, T: start inside and stay; cross hi upwards; start above hi and cross down to inside;
    # start above hi and cross both edges; start below lo and cross up; long times (the equilibrium)
    (SELECTION_CASES["a > 0, inside [-P, P]"][0], [2.0, 1.0, -1.0], 3.0, 0.1, 0.05),
    (cp_of(RB=(1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 0.0, 0.5),
    (cp_of(RB=(1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 0.0, 5.0),
    (cp_of(RB=(0.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 1.9, 0.3),
    (cp_of(RB=(0.0, 0.0, 0.0), P=0.5), [1.0, 0.0, 0.0], 0.0, 1.9, 0.3),
    (cp_of(RB=(-1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 3.0, 2.0),
    (cp_of(RB=(-1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 3.0, 0.01),
    (cp_of(RB=(1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, -3.0, 2.0),
    (cp_of(RB=(1.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, -3.0, 0.01),
    (cp_of(RB=(0.3, 0.0, 0.0), q=0.05), [1.0, 0.0, 0.0], 10.5, -1.0, 0.2),   # interval [2.5, 18.5] -> [2, 2]
    (cp_of(RB=(-0.3, 0.0, 0.0), q=0.05), [1.0, 0.0, 0.0], -10.5, 1.0, 0.2),
    (DSVSC().pack(M, 1e-3), np.array([0.01, -0.3, 20.0]), 0.4, 0.3, 1e-3),
    # g = -10: kappa = 22, the equilibrium -53/22 lies below lo = -2; from above hi down across both
    # edges, and from between it and lo further down (piece 0 moving down)
    (cp_of(RB=(-10.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 3.0, 2.0),
    (cp_of(RB=(-10.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 3.0, 0.05),
    (cp_of(RB=(-10.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, -2.2, 0.01),
    (cp_of(RB=(10.0, 0.0, 0.0)), [1.0, 0.0, 0.0], 0.0, 2.2, 0.01),
]


@pytest.mark.parametrize("i", range(len(ADVANCE_CASES)))
def test_exact_advance_equals_radau_on_fixed_cases(i):
    cp, x, uff, p, T = ADVANCE_CASES[i]
    x = np.asarray(x, float)
    want = _radau(cp, p, x, uff, T)
    got = dsvsc_advance(cp, p, x, uff, T)
    assert got == pytest.approx(want, rel=1e-7, abs=1e-9)


def test_advance_at_the_equilibrium_stays_and_zero_time_keeps_p():
    cp = cp_of(RB=(1.0, 0.0, 0.0))
    x = np.array([1.0, 0.0, 0.0])
    s = ref_selection(cp, x, 0.0)            # g = 1, inside [-2, 2]: mu0 p = g at p = 2 (the edge hi)
    assert s["hi"] == 2.0 and s["g"] == 1.0
    assert dsvsc_advance(cp, 2.0, x, 0.0, 1.0) == 2.0          # h(2) = mu0 2 = 1 = g: at rest
    assert dsvsc_advance(cp, 0.7, x, 0.0, 0.0) == 0.7
    assert dsvsc_advance(cp, 2.5, x, 0.0, 0.0) == 2.5


def _doc_step(cp, p0, rd, xh, ts):
    """u = u_ff - (k + p l)^T x with p advanced over ts (Radau), the logs p, alpha, beta, V."""
    x = rd[:3] - xh
    uff = cp[26] * (cp[0] * rd[1] + cp[1] * rd[2] + rd[3]) / cp[2]
    s = ref_selection(cp, x, uff)
    p = _radau(cp, p0, x, uff, ts)
    return uff - (s["c"] + p * s["a"]), p, s["alpha"], s["beta"], float(x @ s["R"] @ x) + s["q"] * p * p, uff


@pytest.mark.parametrize("ff", [1.0, 0.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_step_by_hand(ff, seed):
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(3, 3))
    cp = cp_of(k=rng.normal(size=3), l=rng.normal(size=3), R=R @ R.T, RB=rng.normal(size=3), ff=ff, q=0.3,
               b=2.5)
    rd = rng.normal(size=4) * [1.0, 2.0, 3.0, 4.0]
    xh = rng.normal(size=3)
    cs, log = np.array([0.2]), np.zeros(4)
    u = dsvsc_step(cp, cs, rd, xh, 1e-2, log)
    want_u, p, alpha, beta, V, uff = _doc_step(cp, 0.2, rd, xh, 1e-2)
    assert u == pytest.approx(want_u, rel=1e-7, abs=1e-9)
    assert cs[0] == pytest.approx(p, rel=1e-7, abs=1e-10) and log[0] == cs[0]
    assert (log[1], log[2]) == pytest.approx((alpha, beta), rel=1e-12)
    assert log[3] == pytest.approx(V, rel=1e-7)
    # the feedforward z / b by hand (a2 = 4, a3 = 2, b = 2.5), none with ff = 0
    assert uff == pytest.approx(ff * (4.0 * rd[1] + 2.0 * rd[2] + rd[3]) / 2.5, rel=1e-15)


# --------------------------------------------------------------------------- the DSVSC class
def test_pack_is_the_documented_layout():
    ctrl = DSVSC(q=0.7, mu=0.1, mu0=0.3, P=1.5, feedforward=False)
    A, B, _ = table1_model(M)
    R = kron_lyapunov(A - np.outer(B, ctrl.k), ctrl.Q)
    want = cp_of(a2=M.a2, a3=M.a3, b=M.b, u0=M.u0, k=ctrl.k, l=ctrl.l, R=R, q=0.7, mu0=0.3, mu=0.1, P=1.5,
                 RB=R @ B, ff=0.0)
    got = np.asarray(ctrl.pack(M, 1e-3), float)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-12 * np.abs(want).max())
    assert np.asarray(DSVSC().pack(M, 1e-3), float)[-1] == 1.0
    packed = ctrl.packed(M, 1e-3)
    assert list(packed) == ["a2", "a3", "b", "u0", "k", "l", "R", "q", "mu0", "mu", "P", "RB", "ff"]


def test_class_constants():
    assert DSVSC.name == "dsvsc" and DSVSC.kernel == "dsvsc_step" and DSVSC.n_state == 1
    assert DSVSC.signal_names == ("p", "alpha", "beta", "V") and DSVSC.signal_units == ("1", "1", "1", "")
    assert PAPER_GAINS_M == {"k": (-51.0, 1.38), "l": (18.7, -51.4)}
    d = DSVSC()
    assert (d.Q1, d.Q2, d.Q3, d.q, d.mu, d.mu0, d.P, d.feedforward) == (1.0, 3e-3, 3e-7, 0.6, 0.05, 0.5, 1.0, True)
    np.testing.assert_array_equal(d.k, [d.k1, d.k2, d.k3])
    np.testing.assert_array_equal(d.l, [d.l1, d.l2, d.l3])
    np.testing.assert_array_equal(d.Q, np.diag([1.0, 3e-3, 3e-7]))


@pytest.mark.parametrize("change, message", [
    (dict(feedforward=1), "feedforward: must be true or false (got 1)"),
    (dict(feedforward="yes"), "feedforward: must be true or false (got 'yes')"),
    (dict(k2=math.inf), "k2: must be finite (got inf)"),
    (dict(l3=math.nan), "l3: must be finite (got nan)"),
    (dict(Q1=0.0), "Q1: must be > 0 (got 0.0)"),
    (dict(Q3=-1.0), "Q3: must be > 0 (got -1.0)"),
    (dict(q=0.0), "q: must be > 0 (got 0.0)"),
    (dict(P=-2.0), "P: must be > 0 (got -2.0)"),
    (dict(mu=0.0), "mu: must be > 0 (got 0.0)"),
    (dict(mu=1.0), "mu: must be in (0, 1) (got 1.0)"),
    (dict(mu0=1.0), "mu0: must be in (0, 1) (got 1.0)"),
    (dict(mu0=-0.1), "mu0: must be > 0 (got -0.1)"),
])
def test_field_checks_give_the_exact_message(change, message):
    with pytest.raises(ValueError) as exc:
        DSVSC(**change)
    assert str(exc.value) == message


def test_field_conversions():
    d = DSVSC(feedforward=np.bool_(False), k1=np.float32(-2.5), q=1, mu=np.float64(0.999999))
    assert d.feedforward is False and type(d.k1) is float and d.k1 == -2.5 and type(d.q) is float
    assert d.mu == 0.999999
    assert DSVSC(feedforward=np.bool_(True)).feedforward is True


def test_design_max_step_and_constructors_by_hand():
    m = SystemParameters(mt=40.0)
    A, B, w = table1_model(m)
    ctrl = DSVSC.from_poles(m, pair(5.0, 0.3, w), pair(60.0, 0.6, w), q=0.9, Q2=1e-3)
    k = scipy_gain(A, B, pair(5.0, 0.3, w))
    np.testing.assert_allclose(ctrl.k, k, rtol=1e-7)
    np.testing.assert_allclose(ctrl.k + ctrl.l, scipy_gain(A, B, pair(60.0, 0.6, w)), rtol=1e-7)
    assert (ctrl.q, ctrl.Q2, ctrl.Q1, ctrl.mu) == (0.9, 1e-3, 1.0, 0.05)
    np.testing.assert_allclose(DSVSC.gains_from_poles(m, [-1.0, -2.0, -3.0]), scipy_gain(A, B, [-1, -2, -3]),
                               rtol=1e-7)
    d = ctrl.design(m)
    R = kron_lyapunov(A - np.outer(B, ctrl.k), ctrl.Q)
    np.testing.assert_allclose(d.R, R, rtol=1e-7, atol=1e-7 * np.abs(R).max())
    assert (d.q, d.P, d.u0, d.mu, d.mu0) == (0.9, 1.0, m.u0, 0.05, 0.5)
    ub = m.u0 / 1.05
    c_max = ub**2 / (ctrl.k @ np.linalg.solve(R, ctrl.k))
    assert d.c_max == pytest.approx(c_max, rel=1e-7)
    assert ctrl.max_step(m) == pytest.approx(math.sqrt(c_max / (m.Kf**2 * R[0, 0])), rel=1e-7)
    with pytest.warns(OutsideEllipsoidWarning):
        ctrl.design(m, x0=[10 * m.Kf * ctrl.max_step(m), 0.0, 0.0])


def test_paper_preset_by_hand():
    m = SystemParameters(Kf=40.0)
    d = DSVSC.paper_preset(m)
    assert (d.k1, d.k2, d.k3, d.l1, d.l2, d.l3) == pytest.approx(
        (-51.0 / 40, 1.38 / 40, 0.0, 18.7 / 40, -51.4 / 40, 0.0), rel=1e-15)
    assert DSVSC.paper_preset().k1 == pytest.approx(-51.0 / M.Kf, rel=1e-15)
    over = DSVSC.paper_preset(m, k3=-1e-4, q=2.0)
    assert (over.k3, over.q, over.k1) == (-1e-4, 2.0, d.k1)


@pytest.mark.parametrize("case", list(SELECTION_CASES))
def test_r_is_exactly_mu0_on_the_closed_hull(case):
    """r = mu0 on [lo, hi], the edges included (the outer formula kappa + (mu0 - kappa) e / p rounds there)."""
    cp, x, uff = SELECTION_CASES[case]
    x = np.array(x, float)
    s = ref_selection(cp, x, uff)
    for p in (s["lo"], s["hi"], 0.5 * s["lo"], 0.5 * s["hi"]):
        if p != 0.0:
            assert dsvsc_r(cp, p, x, uff) == s["mu0"], (case, p)


def test_public_names():
    import ehservo.control.dsvsc as mod

    assert mod.__all__ == ["DSVSC", "dsvsc_step", "dsvsc_selection", "dsvsc_r", "dsvsc_rate", "dsvsc_advance",
                           "PAPER_GAINS_M"]
    assert all(hasattr(mod, name) for name in mod.__all__)


def test_search_space_and_static_constructors_from_an_instance():
    from ehservo.control.poles import DSVSC_SPACE

    assert DSVSC.search_space is DSVSC_SPACE
    A, B, w = table1_model(M)
    d = DSVSC()
    np.testing.assert_allclose(d.gains_from_poles(M, [-1.0, -2.0, -3.0]), scipy_gain(A, B, [-1, -2, -3]),
                               rtol=1e-7)
    assert d.hydraulic_poles(3.0, 0.2, M) == pytest.approx(pair(3.0, 0.2, w), rel=1e-12)
