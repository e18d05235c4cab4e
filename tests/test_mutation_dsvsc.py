"""The DSVSC's pole placement and design routine pinned by hand (issue 25, fourth session).

``control/poles.py`` (``place``, ``hydraulic_poles``, the pole-parametrised search space) and
``control/dsvsc_design.py`` (the design, the frozen-law interval), each value checked against an
independent computation: ``scipy.signal.place_poles`` and numpy eigenvalues for the
placements, the Table 1 formulas for ``omega_h``, a Kronecker solve for the Lyapunov
equation, Routh-Hurwitz by hand and a bisection on eigenvalues for the interval. The error
messages are the documented ones, compared whole. The laws of ``control/dsvsc.py``:
``test_mutation_dsvsc_law.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import place_poles

from ehservo.control import DSVSC
from ehservo.control.poles import (
    DSVSC_GAIN_NAMES,
    DSVSC_PARAMETERS,
    DSVSC_SPACE,
    dsvsc_gains,
    dsvsc_point,
    hydraulic_poles,
    place,
)
from ehservo.model.parameters import SystemParameters

M = SystemParameters()


def table1_model(m: SystemParameters) -> tuple[np.ndarray, np.ndarray, float]:
    """Error model (A, B) and omega_h from the Table 1 formulas (docs/equations.md §2, §5.1)."""
    w = math.sqrt(4 * m.beta_e * m.Ap**2 / (m.mt * m.Vt))
    xi = ((m.Kc + m.Ctp) / m.Ap) * math.sqrt(m.beta_e * m.mt / m.Vt) + (
        m.Bp / (4 * m.Ap)) * math.sqrt(m.Vt / (m.beta_e * m.mt))
    kv = m.Ka * m.Ksv * m.Kf / m.Ap
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -w**2, -2 * xi * w]])
    return A, np.array([0.0, 0.0, -kv * w**2]), w


def pair(lam: float, zeta: float, w: float) -> list[complex]:
    """-lam and w (-zeta +/- j sqrt(1 - zeta^2)), written out."""
    s = math.sqrt(1 - zeta**2)
    return [complex(-lam, 0.0), complex(-zeta * w, s * w), complex(-zeta * w, -s * w)]


def scipy_gain(A, B, poles) -> np.ndarray:
    return place_poles(A, np.asarray(B, float).reshape(-1, 1), np.asarray(poles)).gain_matrix[0]


# --------------------------------------------------------------------------- place
@pytest.mark.parametrize("poles", [[-3.0, -40.0, -500.0], pair(3.0, 0.2, 1000.0), pair(40.0, 0.5, 1200.0),
                                   [-1e-3, -2.0, -7.0]])
def test_place_equals_scipy_place_poles_and_places_the_poles(poles):
    A, B, _ = table1_model(M)
    k = place(A, B, poles)
    assert k.dtype == np.float64 and k.shape == (3,)
    want = scipy_gain(A, B, poles)
    np.testing.assert_allclose(k, want, rtol=1e-7, atol=1e-12 * np.abs(want).max())
    got = np.sort_complex(np.linalg.eigvals(A - np.outer(B, k)))
    np.testing.assert_allclose(got, np.sort_complex(np.array(poles)), rtol=1e-7)


def test_place_takes_lists_a_column_b_and_integer_entries():
    """A and B as nested lists of ints, B as a column: the same gain as float arrays."""
    k = place([[0, 1], [0, 0]], [[0], [1]], [-1, -2])
    # double integrator: s^2 + k2 s + k1 = (s + 1)(s + 2) -> k = [2, 3]
    assert k.tolist() == pytest.approx([2.0, 3.0], rel=1e-12)
    assert k.dtype == np.float64


_COUNT, _LEFT = "need 3 finite values", "must have negative real parts"


@pytest.mark.parametrize("poles, rule", [
    # a wrong count or a non-finite pole
    ([-1.0, -2.0], _COUNT), ([-1.0, -2.0, -3.0, -4.0], _COUNT), ([-1.0, math.nan, -2.0], _COUNT),
    ([-1.0, complex(-2.0, math.inf), -3.0], _COUNT),
    # on or right of the imaginary axis
    ([0.0, -1.0, -2.0], _LEFT), ([-1.0, 2.0, -3.0], _LEFT), ([-1.0, 1j, -1j], _LEFT),
    ([-1.0, complex(1e-300, 3.0), complex(1e-300, -3.0)], _LEFT)])
def test_place_refuses_poles_naming_the_rule(poles, rule):
    A, B, _ = table1_model(M)
    listed = [complex(p) for p in poles]
    with pytest.raises(ValueError) as exc:
        place(A, B, poles)
    assert str(exc.value) == f"poles: {rule} (got {listed})"


def test_place_accepts_poles_just_left_of_the_axis():
    A, B, _ = table1_model(M)
    poles = [-1e-9, complex(-1e-9, 2.0), complex(-1e-9, -2.0)]
    k = place(A, B, poles)
    np.testing.assert_allclose(k, scipy_gain(A, B, poles), rtol=1e-6)


# --------------------------------------------------------------------------- hydraulic_poles
@pytest.mark.parametrize("lam, zeta", [(3.0, 0.2), (40.0, 0.5), (0.01, 0.999), (2000.0, 0.001), (5.0, 0.0)])
@pytest.mark.parametrize("mt", [25.0, 60.0])
def test_hydraulic_poles_are_a_real_pole_and_the_damped_pair_of_omega_h(lam, zeta, mt):
    m = SystemParameters(mt=mt)
    w = table1_model(m)[2]
    got = hydraulic_poles(lam, zeta, m)
    assert isinstance(got, list) and len(got) == 3 and all(type(p) is complex for p in got)
    want = pair(lam, zeta, w)
    for g, ref in zip(got, want):
        assert g.real == pytest.approx(ref.real, rel=1e-12, abs=0.0)
        assert g.imag == pytest.approx(ref.imag, rel=1e-12, abs=0.0)
    assert abs(got[1]) == pytest.approx(w, rel=1e-12)            # the pair lies on |s| = omega_h
    assert -got[1].real / abs(got[1]) == pytest.approx(zeta, rel=1e-12, abs=1e-15)
    assert DSVSC.hydraulic_poles(lam, zeta, m) == got


# --------------------------------------------------------------------------- the search space
def test_dsvsc_search_box_is_the_documented_one():
    """docs/tuning.md: the DSVSC row of the search-space table (bounds and scales)."""
    box = {p.name: (p.low, p.high, p.scale) for p in DSVSC_PARAMETERS}
    assert box == {
        "lam": (0.01, 2000.0, "log"), "zeta": (0.001, 0.999, "linear"),
        "lam_fast": (0.01, 5000.0, "log"), "zeta_fast": (0.001, 0.999, "linear"),
        "Q2": (1e-9, 1e7, "log"), "Q3": (1e-14, 1.0, "log"), "q": (1e-6, 1e5, "log"),
        "mu": (0.001, 0.99, "log"), "mu0": (0.001, 0.999, "log"), "P": (0.01, 1e3, "log")}
    assert [p.name for p in DSVSC_PARAMETERS] == ["lam", "zeta", "lam_fast", "zeta_fast", "Q2", "Q3", "q",
                                                  "mu", "mu0", "P"]
    assert DSVSC_GAIN_NAMES == ("Q1", "Q2", "Q3", "q", "mu", "mu0", "P")
    assert DSVSC_SPACE.parameters == DSVSC_PARAMETERS
    assert DSVSC_SPACE.to_gains is dsvsc_gains and DSVSC_SPACE.fixable == DSVSC_GAIN_NAMES
    assert DSVSC.search_space is DSVSC_SPACE


POINT = {"lam": 7.0, "zeta": 0.3, "lam_fast": 90.0, "zeta_fast": 0.6, "Q2": 2e-3, "Q3": 4e-7, "q": 0.8,
         "mu": 0.1, "mu0": 0.4, "P": 1.5}


@pytest.mark.parametrize("mt", [25.0, 40.0])
def test_dsvsc_gains_place_both_laws_and_pass_the_rest_through(mt):
    m = SystemParameters(mt=mt)
    A, B, w = table1_model(m)
    gains = dsvsc_gains(m, POINT)
    assert set(gains) == {"k1", "k2", "k3", "l1", "l2", "l3", "Q1", "Q2", "Q3", "q", "mu", "mu0", "P"}
    assert all(type(v) is float for v in gains.values())
    k = scipy_gain(A, B, pair(POINT["lam"], POINT["zeta"], w))
    kf = scipy_gain(A, B, pair(POINT["lam_fast"], POINT["zeta_fast"], w))
    got_k = np.array([gains["k1"], gains["k2"], gains["k3"]])
    got_l = np.array([gains["l1"], gains["l2"], gains["l3"]])
    np.testing.assert_allclose(got_k, k, rtol=1e-7)
    np.testing.assert_allclose(got_k + got_l, kf, rtol=1e-7)
    assert gains["Q1"] == 1.0
    for name in ("Q2", "Q3", "q", "mu", "mu0", "P"):
        assert gains[name] == POINT[name]


def test_dsvsc_gains_without_the_pass_through_names_and_with_q1():
    core = {n: POINT[n] for n in ("lam", "zeta", "lam_fast", "zeta_fast")}
    gains = dsvsc_gains(M, core)
    assert set(gains) == {"k1", "k2", "k3", "l1", "l2", "l3", "Q1"} and gains["Q1"] == 1.0
    assert dsvsc_gains(M, {**core, "Q1": 2.5})["Q1"] == 2.5   # Q1 is fixable: it passes through


@pytest.mark.parametrize("mt", [25.0, 40.0])
def test_dsvsc_point_inverts_dsvsc_gains(mt):
    m = SystemParameters(mt=mt)
    ctrl = DSVSC(**dsvsc_gains(m, POINT))
    back = dsvsc_point(ctrl, m)
    assert set(back) == set(POINT)
    for name, value in POINT.items():
        assert back[name] == pytest.approx(value, rel=1e-7), name
        assert type(back[name]) is float


def test_dsvsc_point_of_the_default_is_its_documented_placement_on_table1():
    """DSVSC(): k places -3 and omega_h (-0.2 +/- ...), k + l places -40 and omega_h (-0.5 +/- ...)."""
    pt = dsvsc_point(DSVSC())
    assert (pt["lam"], pt["zeta"], pt["lam_fast"], pt["zeta_fast"]) == pytest.approx((3.0, 0.2, 40.0, 0.5),
                                                                                   rel=1e-8)
    assert dsvsc_point(DSVSC(), M) == pt
    d = DSVSC()
    assert (pt["Q2"], pt["Q3"], pt["q"], pt["mu"], pt["mu0"], pt["P"]) == (d.Q2, d.Q3, d.q, d.mu, d.mu0, d.P)


def test_dsvsc_point_refuses_q1_other_than_one():
    with pytest.raises(ValueError) as exc:
        dsvsc_point(DSVSC(Q1=2.0))
    assert str(exc.value) == "Q1: the DSVSC problem normalises Q1 = 1 (got 2.0)"


def _gains_of(k, l):
    return dict(zip(("k1", "k2", "k3", "l1", "l2", "l3"), (*k, *l)))


@pytest.mark.parametrize("base, fast, label", [
    ([-1.0, -2.0, -3.0], None, "k"),                                   # three real poles
    ("half", None, "k"),                                               # a pair of modulus omega_h / 2
    ("far", None, "k"),                                                # modulus omega_h (1 + 1e-5)
    ("edge", None, "k"),                                               # omega_h (1 + 1.5e-6): rel_tol 1e-6
    (None, [-4.0, -5.0, -6.0], "k + l"),
    (None, "half", "k + l"),
])
def test_dsvsc_point_refuses_poles_not_of_the_form(base, fast, label):
    A, B, w = table1_model(M)
    shapes = {"half": pair(5.0, 0.3, 0.5 * w), "far": pair(5.0, 0.3, w * (1 + 1e-5)),
              "edge": pair(5.0, 0.3, w * (1 + 1.5e-6))}
    base_poles = pair(3.0, 0.2, w) if base is None else (shapes[base] if isinstance(base, str) else base)
    fast_poles = pair(40.0, 0.5, w) if fast is None else (shapes[fast] if isinstance(fast, str) else fast)
    k = scipy_gain(A, B, base_poles)
    l = scipy_gain(A, B, fast_poles) - k
    with pytest.raises(ValueError) as exc:
        dsvsc_point(DSVSC(**_gains_of(k, l)))
    text = str(exc.value)
    assert text.startswith(f"{label}: poles [") and text.endswith(
        "] are not -lam and omega_h (-zeta +/- j sqrt(1 - zeta^2))"), text


@pytest.mark.parametrize("rel", [1e-8, 0.5e-6])
def test_dsvsc_point_accepts_a_pair_within_the_modulus_tolerance(rel):
    """|pair| = omega_h (1 + rel) passes (rel_tol 1e-6): the zeta read is -Re / |pair|."""
    A, B, w = table1_model(M)
    k = scipy_gain(A, B, pair(3.0, 0.2, w * (1 + rel)))
    l = scipy_gain(A, B, pair(40.0, 0.5, w)) - k
    pt = dsvsc_point(DSVSC(**_gains_of(k, l)))
    assert pt["lam"] == pytest.approx(3.0, rel=1e-7) and pt["zeta"] == pytest.approx(0.2, rel=1e-7)


def test_dsvsc_point_reads_a_pole_at_exactly_zero_as_the_real_pole():
    """k1 = 0 (no position feedback): A - B k^T has the eigenvalue 0 exactly, read as lam = 0."""
    A, B, w = table1_model(M)
    zeta, b = 0.3, -B[2]
    # s^3 + (a3 - b k3) s^2 + (a2 - b k2) s - b k1 = s (s^2 + 2 zeta w s + w^2)
    k = np.array([0.0, (-A[2, 1] - w**2) / b, (-A[2, 2] - 2 * zeta * w) / b])
    assert np.linalg.eigvals(A - np.outer(B, k)).real.max() == 0.0
    l = scipy_gain(A, B, pair(40.0, 0.5, w)) - k
    pt = dsvsc_point(DSVSC(**_gains_of(k, l)))
    assert pt["lam"] == 0.0 and pt["zeta"] == pytest.approx(zeta, rel=1e-9)


def test_dsvsc_point_on_a_slow_model():
    """omega_h = 1e-5 rad/s (a huge mass): the thresholds scale with |pole|, the pair is still a pair."""
    m = SystemParameters(mt=25.0 * (M.omega_h / 1e-5) ** 2)
    A, B, w = table1_model(m)
    assert w == pytest.approx(1e-5, rel=1e-9)
    point = {**POINT, "lam": 3e-6, "zeta": 0.3, "lam_fast": 2e-5, "zeta_fast": 0.6}
    back = dsvsc_point(DSVSC(**dsvsc_gains(m, point)), m)
    for name in ("lam", "zeta", "lam_fast", "zeta_fast"):
        assert back[name] == pytest.approx(point[name], rel=1e-6), name


# --------------------------------------------------------------------------- dsvsc_design
from ehservo.control.dsvsc_design import (  # noqa: E402
    OutsideEllipsoidWarning,
    design_dsvsc,
    error_model,
    frozen_hurwitz_interval,
    frozen_worst_real,
)

A2 = np.array([[0.0, 1.0], [-2.0, -3.0]])
B2 = np.array([0.0, 1.0])
K2 = np.array([1.0, 1.0])     # A0 = [[0, 1], [-3, -4]]: poles -1, -3
L2 = np.array([0.5, 0.0])


def kron_lyapunov(A0: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """R with A0^T R + R A0 = -Q from the vectorised (Kronecker) linear system."""
    n = A0.shape[0]
    eye = np.eye(n)
    R = np.linalg.solve(np.kron(eye, A0.T) + np.kron(A0.T, eye), -Q.reshape(-1, order="F"))
    return R.reshape(n, n, order="F")


def design2(**change):
    args = dict(A=A2, B=B2, k=K2, l=L2, Q=[1.0, 2.0], q=0.7, P=5.0, u0=3.0, mu=0.2, mu0=0.5)
    args.update(change)
    return design_dsvsc(**args)


def test_design_fields_by_hand():
    d = design2()
    A0 = np.array([[0.0, 1.0], [-3.0, -4.0]])
    Q = np.diag([1.0, 2.0])
    R = kron_lyapunov(A0, Q)
    np.testing.assert_array_equal(d.A, A2)
    np.testing.assert_array_equal(d.B, B2)
    np.testing.assert_array_equal(d.k, K2)
    np.testing.assert_array_equal(d.l, L2)
    np.testing.assert_array_equal(d.Q, Q)
    np.testing.assert_array_equal(d.A0, A0)
    np.testing.assert_allclose(d.R, R, rtol=1e-12)
    np.testing.assert_array_equal(d.R, d.R.T)
    np.testing.assert_allclose(np.sort(d.poles.real), [-3.0, -1.0], rtol=1e-12)
    assert (d.q, d.P, d.u0, d.mu, d.mu0, d.n) == (0.7, 5.0, 3.0, 0.2, 0.5, 2)
    assert d.ub == pytest.approx(3.0 / 1.2, rel=1e-15)
    ub = 3.0 / 1.2
    assert d.c_max == pytest.approx(ub**2 / (K2 @ np.linalg.solve(R, K2)), rel=1e-12)
    np.testing.assert_allclose(d.RB, R @ B2, rtol=1e-12)
    x = np.array([0.3, -0.8])
    assert d.V(x) == pytest.approx(x @ R @ x, rel=1e-12)
    assert d.V(x, 0.4) == pytest.approx(x @ R @ x + 0.7 * 0.16, rel=1e-12)
    assert d.level(x, 0.4) == pytest.approx((x @ R @ x + 0.7 * 0.16) / d.c_max, rel=1e-12)
    direction = np.array([1.0, -2.0])
    assert d.max_scale(direction) == pytest.approx(math.sqrt(d.c_max / (direction @ R @ direction)), rel=1e-12)
    assert d.max_scale([3.0, 0.0]) == pytest.approx(math.sqrt(d.c_max / (9.0 * R[0, 0])), rel=1e-12)


def test_design_of_a_hurwitz_a_without_feedback_has_an_unbounded_level():
    """k = 0 with A Hurwitz: k^T R^-1 k = 0, every state keeps |k^T x| = 0 <= ub: c_max = inf."""
    d = design_dsvsc(np.diag([-1.0, -2.0]), [1.0, 1.0], [0.0, 0.0], [1.0, 0.0], np.eye(2), 1.0, 1.0, 1.0,
                     0.5, 0.5)
    assert d.c_max == math.inf and d.contains([1e6, -1e6])


def test_contains_is_v_at_most_c_max_on_the_boundary():
    """c_max does not depend on q: with q = c_max, V(0, p = 1) == c_max exactly, on the boundary is inside."""
    c_max = design2().c_max
    d = design2(q=c_max)
    assert d.c_max == c_max and d.V([0.0, 0.0], 1.0) == c_max
    assert d.contains([0.0, 0.0], 1.0) and d.level([0.0, 0.0], 1.0) == 1.0
    above = math.nextafter(1.0, 2.0)
    assert not d.contains([0.0, 0.0], above)
    assert d.contains([0.0, 0.0], -1.0) and not d.contains([0.0, 0.0], -above)


def test_max_scale_refuses_a_zero_or_misshaped_direction():
    d = design2()
    with pytest.raises(ValueError) as exc:
        d.max_scale([0.0, 0.0])
    assert str(exc.value) == "direction: must be non-zero"
    with pytest.raises(ValueError) as exc:
        d.max_scale([1.0, 0.0, 0.0])
    assert str(exc.value) == "direction: must have 2 elements (got 3)"


def test_check_warns_with_the_level_at_the_callers_line():
    import warnings

    d = design2()
    x = np.array([3.0, 0.0]) * d.max_scale([1.0, 0.0])   # level 9
    V = float(x @ d.R @ x)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert d.check(x, what="the step") is False
        line = caught and caught[0].lineno
    assert len(caught) == 1 and caught[0].category is OutsideEllipsoidWarning
    assert str(caught[0].message) == (
        f"the step: V = {V:.6g} exceeds c_max = {d.c_max:.6g} (level {V / d.c_max:.3g}): outside the "
        "guaranteed ellipsoid, the actuator limit may be reached")
    assert caught[0].filename == __file__ and line == caught[0].lineno
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert d.check(0.5 * x / 3.0) is True
        assert d.check(x, 0.0) is False
    assert len(caught) == 1 and str(caught[0].message).startswith("initial state: V = ")
    with pytest.warns(OutsideEllipsoidWarning, match=r"^initial state: V = "):
        design2(x0=x)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        design2(x0=0.5 * x / 3.0)


@pytest.mark.parametrize("change, message", [
    (dict(A=np.zeros((2, 3))), "A: must be a square matrix (got shape (2, 3))"),
    (dict(A=np.zeros(4)), "A: must be a square matrix (got shape (4,))"),
    (dict(A=np.zeros((0, 0))), "A: must be a square matrix (got shape (0, 0))"),
    (dict(A=np.array([[0.0, 1.0], [math.nan, -3.0]])), "A: must be finite"),
    (dict(B=[0.0, 1.0, 0.0]), "B: must have 2 elements (got 3)"),
    (dict(B=[0.0, math.inf]), "B: must be finite (got [0.0, inf])"),
    (dict(k=[1.0]), "k: must have 2 elements (got 1)"),
    (dict(l=[0.0, math.nan]), "l: must be finite (got [0.0, nan])"),
    (dict(Q=[1.0, 2.0, 3.0]), "Q: must have 2 elements (got 3)"),
    (dict(Q=np.eye(3)), "Q: must be 2x2 or a vector of 2 diagonal entries (got shape (3, 3))"),
    (dict(Q=np.ones((2, 2, 1))), "Q: must be 2x2 or a vector of 2 diagonal entries (got shape (2, 2, 1))"),
    (dict(Q=np.array([[1.0, 0.0], [0.0, math.inf]])), "Q: must be finite"),
    (dict(Q=np.array([[1.0, 1e-9], [0.0, 1.0]])), "Q: not symmetric"),
    (dict(Q=np.array([[1.0, 0.0], [0.0, 0.0]])), "Q: not positive definite"),
    (dict(Q=[1.0, -2.0]), "Q: not positive definite"),
    (dict(q=0.0), "q: must be > 0 (got 0.0)"),
    (dict(P=-1.0), "P: must be > 0 (got -1.0)"),
    (dict(u0=0.0), "u0: must be > 0 (got 0.0)"),
    (dict(mu=1.0), "mu: must be in (0, 1) (got 1.0)"),
    (dict(mu=0.0), "mu: must be > 0 (got 0.0)"),
    (dict(mu0=1.0), "mu0: must be in (0, 1) (got 1.0)"),
    (dict(mu0=-0.5), "mu0: must be > 0 (got -0.5)"),
    # A0 = [[0, 1], [0, -1]]: eigenvalue exactly 0 (marginal) is refused
    (dict(A=np.array([[0.0, 1.0], [0.0, 0.0]]), k=[0.0, 1.0]),
     "k: A - B k^T is not Hurwitz (eigenvalue 0 has real part >= 0)"),
    # A0 = [[0, 1], [-5, 2]]: eigenvalues 1 +/- 2j
    (dict(A=np.array([[0.0, 1.0], [-5.0, 2.0]]), k=[0.0, 0.0]), None),
])
def test_bad_designs_raise_the_exact_message(change, message):
    with pytest.raises(ValueError) as exc:
        design2(**change)
    if message is None:
        assert str(exc.value) in ("k: A - B k^T is not Hurwitz (eigenvalue 1+2j has real part >= 0)",
                                  "k: A - B k^T is not Hurwitz (eigenvalue 1-2j has real part >= 0)")
    else:
        assert str(exc.value) == message


def test_designs_just_inside_the_limits_are_accepted():
    d = design2(Q=np.array([[1.0, 1e-13], [1e-13 * (1 + 1e-13), 1.0]]), mu=0.999999, mu0=1e-9, q=1e-300)
    assert d.mu == 0.999999 and d.mu0 == 1e-9
    d = design2(B=np.array([[0.0], [1.0]]), Q=np.diag([1.0, 2.0]))   # B as a column, Q as a matrix
    np.testing.assert_array_equal(d.B, B2)
    np.testing.assert_array_equal(d.Q, np.diag([1.0, 2.0]))


def test_error_model_is_the_table1_third_order_model():
    for mt in (25.0, 50.0):
        m = SystemParameters(mt=mt)
        A, B = error_model(m.a2, m.a3, m.b)
        A_ref, B_ref, _ = table1_model(m)
        np.testing.assert_allclose(A, A_ref, rtol=1e-12)
        np.testing.assert_allclose(B, B_ref, rtol=1e-12)


# --------------------------------------------------------------------------- frozen-law intervals
def _stable(A, B, k, l, p):
    return np.linalg.eigvals(A - np.outer(B, k + p * l)).real.max() < 0.0


def _edge(A, B, k, l, far):
    """The end of the Hurwitz set of p towards ``far`` by bisection on the eigenvalues (None: none there)."""
    if _stable(A, B, k, l, far):
        return None
    inside, outside = 0.0, far
    for _ in range(200):
        mid = 0.5 * (inside + outside)
        inside, outside = (mid, outside) if _stable(A, B, k, l, mid) else (inside, mid)
    return inside


_RNG = np.random.default_rng(25)
_CASES = [(_RNG.uniform(1.0, 50.0), _RNG.uniform(0.05, 0.95), _RNG.normal(size=3) * [30.0, 0.05, 1e-3])
          for _ in range(12)]
def _assert_bounds_are_the_bisection(A, B, k, l, lo, hi):
    """Each end of ``(lo, hi)`` is the bisection's edge towards +-1e6, or infinite on that side if none."""
    for bound, far in ((hi, 1e6), (lo, -1e6)):
        edge = _edge(A, B, k, l, far)
        if edge is None:
            assert math.isinf(bound) and (bound > 0) == (far > 0)
        else:
            assert bound == pytest.approx(edge, rel=1e-6)


_CASES += [(5.0, 0.3, np.array([-40.0, 0.0, 0.0])), (5.0, 0.3, np.array([0.0, -0.05, 0.0])),
           (5.0, 0.3, np.array([0.0, 0.0, 1e-3])), (5.0, 0.3, np.array([0.0, 0.0, -1e-3])),
           (5.0, 0.3, np.array([30.0, 0.0, 0.0]))]


@pytest.mark.parametrize("lam, zeta, l", _CASES)
def test_frozen_hurwitz_interval_is_the_eigenvalue_bisection(lam, zeta, l):
    A, B, w = table1_model(M)
    k = scipy_gain(A, B, pair(lam, zeta, w))
    lo, hi = frozen_hurwitz_interval(A, B, k, l)
    assert type(lo) is float and type(hi) is float and lo < 0.0 < hi
    _assert_bounds_are_the_bisection(A, B, k, l, lo, hi)


def test_frozen_hurwitz_interval_by_hand():
    """error_model(1, 1, 1), k = [-1, -1, -1]: s^3 + (1 - k3 - p l3) s^2 + (1 - k2 - p l2) s - (k1 + p l1)."""
    A, B = error_model(1.0, 1.0, 1.0)
    k = np.array([-1.0, -1.0, -1.0])                 # s^3 + 2 s^2 + 2 s + 1 at p = 0
    # l1 only: c = 1 - p l1 ... l1 = -1: c = 1 + p > 0 -> p > -1; a b - c = 3 - p > 0 -> p < 3
    assert frozen_hurwitz_interval(A, B, k, [-1.0, 0.0, 0.0]) == pytest.approx((-1.0, 3.0), rel=1e-9)
    # l1 = +1: c = 1 - p > 0 -> p < 1; a b - c = 3 + p > 0 -> p > -3
    assert frozen_hurwitz_interval(A, B, k, [1.0, 0.0, 0.0]) == pytest.approx((-3.0, 1.0), rel=1e-9)
    # l3 = 1: a = 2 - p > 0 -> p < 2; a b - c = 2 (2 - p) - 1 > 0 -> p < 1.5
    lo, hi = frozen_hurwitz_interval(A, B, k, [0.0, 0.0, 1.0])
    assert lo == -math.inf and hi == pytest.approx(1.5, rel=1e-9)
    # l3 = -1: a = 2 + p > 0 -> p > -2; 2 (2 + p) - 1 > 0 -> p > -1.5
    lo, hi = frozen_hurwitz_interval(A, B, k, [0.0, 0.0, -1.0])
    assert lo == pytest.approx(-1.5, rel=1e-9) and hi == math.inf
    # l2 = 1, l3 = 1: a = 2 - p, b = 2 - p, a b - c = (2 - p)^2 - 1 > 0 -> p < 1 (or p > 3, not connected)
    lo, hi = frozen_hurwitz_interval(A, B, k, [0.0, 1.0, 1.0])
    assert lo == -math.inf and hi == pytest.approx(1.0, rel=1e-9)
    # l2 = -1, l3 = -1: (2 + p)^2 - 1 > 0 and 2 + p > 0 -> p > -1
    lo, hi = frozen_hurwitz_interval(A, B, k, [0.0, -1.0, -1.0])
    assert lo == pytest.approx(-1.0, rel=1e-9) and hi == math.inf
    # l2 = 1, l3 = -1: a = 2 + p, b = 2 - p: 4 - p^2 - 1 > 0 -> |p| < sqrt(3); a > 0 -> p > -2
    assert frozen_hurwitz_interval(A, B, k, [0.0, 1.0, -1.0]) == pytest.approx((-math.sqrt(3), math.sqrt(3)),
                                                                             rel=1e-9)
    # l = 0: Hurwitz for every p
    assert frozen_hurwitz_interval(A, B, k, [0.0, 0.0, 0.0]) == (-math.inf, math.inf)
    # column B and list arguments
    assert frozen_hurwitz_interval(A.tolist(), B[:, None], k.tolist(), [-1, 0, 0]) == pytest.approx((-1.0, 3.0))


@pytest.mark.parametrize("k", [[1.0, -1.0, -1.0],     # c(0) = -1 < 0
                               [-1.0, -1.0, 2.0],     # a(0) = -1 < 0
                               [-2.0, 0.0, 0.0],      # a = b = 1, c = 2: a b - c = -1 < 0
                               [-1.0, 0.0, 0.0]])     # a = b = c = 1: a b - c = 0 (marginal)
def test_frozen_hurwitz_interval_refuses_a_non_hurwitz_k(k):
    A, B = error_model(1.0, 1.0, 1.0)
    assert not _stable(A, B, np.array(k), np.zeros(3), 0.0) or k == [-1.0, 0.0, 0.0]
    with pytest.raises(ValueError) as exc:
        frozen_hurwitz_interval(A, B, k, [1.0, 0.0, 0.0])
    assert str(exc.value) == "k: A - B k^T is not Hurwitz"


def test_frozen_hurwitz_interval_needs_three_states():
    with pytest.raises(ValueError) as exc:
        frozen_hurwitz_interval(A2, B2, K2, L2)
    assert str(exc.value) == "A: frozen_hurwitz_interval needs a 3x3 model (got shape (2, 2))"


# an unstable law whose worst eigenvalue peaks inside [-0.3, 0.3] (near p = -0.1), above both ends
_PA, _PB = error_model(4.0, 2.0, 3.0)
_PK, _PL = np.array([-0.7, 1.34, 0.58]), np.array([-1.75, 1.04, -1.07])


def _worst(A, B, k, l, ps):
    vals = [np.linalg.eigvals(A - np.outer(B, k + p * l)).real.max() for p in ps]
    i = int(np.argmax(vals))
    return float(vals[i]), float(ps[i])


@pytest.mark.parametrize("p_min, p_max, n, grid", [
    (-0.3, 0.3, 2, [-0.3, 0.0, 0.3]),          # 0 is added: the worst of the three is at p = 0
    (-0.3, 0.3, 201, np.linspace(-0.3, 0.3, 201)),
    (-0.5, 0.5, 11, np.linspace(-0.5, 0.5, 11)),
    (0.1, 0.5, 2, [0.1, 0.5]),                 # 0 outside: not added
    (-0.9, -0.4, 2, [-0.9, -0.4]),
    (-0.3, 0.0, 2, [-0.3, 0.0]),
])
def test_frozen_worst_real_is_the_worst_of_the_grid_and_the_ends(p_min, p_max, n, grid):
    want = _worst(_PA, _PB, _PK, _PL, np.sort(np.asarray(grid, float)))
    got = frozen_worst_real(_PA, _PB, _PK, _PL, p_min, p_max, n)
    assert type(got[0]) is float and type(got[1]) is float
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_frozen_worst_real_default_grid_and_a_column_b():
    ps = np.linspace(-0.3, 0.25, 201)
    want = _worst(_PA, _PB, _PK, _PL, np.unique(np.concatenate([ps, [0.0]])))
    assert frozen_worst_real(_PA.tolist(), _PB[:, None], _PK.tolist(), _PL.tolist(), -0.3, 0.25) == \
        pytest.approx(want, rel=1e-12)
    assert want[1] != 0.0 and want[1] != -0.3   # the peak of this law lies inside, off 0



def test_dsvsc_point_names_the_poles_to_six_decimals():
    A, B, w = table1_model(M)
    k = scipy_gain(A, B, [-1.23456789, -2.3456789, -3.456789123])
    l = scipy_gain(A, B, pair(40.0, 0.5, w)) - k
    with pytest.raises(ValueError) as exc:
        dsvsc_point(DSVSC(**_gains_of(k, l)))
    shown = np.round(np.linalg.eigvals(A - np.outer(B, DSVSC(**_gains_of(k, l)).k)), 6).tolist()
    assert str(exc.value) == (f"k: poles {shown} are not -lam and omega_h (-zeta +/- j sqrt(1 - zeta^2))")
    assert "1.234568" in str(exc.value) and "1.2345679" not in str(exc.value)


@pytest.mark.parametrize("e, shown", [(1e-12, "0"), (2e-12, "0+2e-12j"), (0.0, "0")])
def test_not_hurwitz_message_prints_a_nearly_real_eigenvalue_as_real(e, shown):
    """_fmt: |imag| <= 1e-12 max(1, |real|) prints the real part alone (A0 = [[0, e], [-e, 0]]: 0 +/- e j)."""
    A = np.array([[0.0, e], [-e, 0.0]])
    if e == 1e-12:  # exactly on the threshold 1e-12 max(1, 0)
        assert sorted(np.linalg.eigvals(A).imag.tolist()) == [-e, e]
    with pytest.raises(ValueError) as exc:
        design_dsvsc(A, [0.0, 1.0], [0.0, 0.0], [0.0, 0.0], np.eye(2), 1.0, 1.0, 1.0, 0.5, 0.5)
    assert str(exc.value) in (f"k: A - B k^T is not Hurwitz (eigenvalue {shown} has real part >= 0)",
                              f"k: A - B k^T is not Hurwitz (eigenvalue {shown.replace('+', '-')} has real "
                              "part >= 0)")


def _general_case(seed):
    """A random 3x3 A (no zero entries), B, a k placing random stable poles, a random l."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=3)
    k = scipy_gain(A, B, -rng.uniform(0.5, 3.0, size=3))
    l = rng.normal(size=3) * np.abs(k).max()
    return A, B, k, l


@pytest.mark.parametrize("seed", range(8))
def test_frozen_hurwitz_interval_of_a_general_model_is_the_eigenvalue_bisection(seed):
    A, B, k, l = _general_case(seed)
    lo, hi = frozen_hurwitz_interval(A, B, k, l)
    _assert_bounds_are_the_bisection(A, B, k, l, lo, hi)


def test_frozen_hurwitz_interval_skips_complex_roots_of_the_routh_quadratic():
    """error_model(1, 1, 1), k = [-1, -1, -1], l = [-5, -1, -1]: a = b = 2 + p, c = 1 + 5 p and
    a b - c = p^2 - p + 3 > 0 for every p (roots 0.5 +/- j sqrt(11)/2): only c > 0 bounds, p > -0.2."""
    A, B = error_model(1.0, 1.0, 1.0)
    lo, hi = frozen_hurwitz_interval(A, B, [-1.0, -1.0, -1.0], [-5.0, -1.0, -1.0])
    assert lo == pytest.approx(-0.2, rel=1e-12) and hi == math.inf
    assert _edge(A, B, np.array([-1.0, -1.0, -1.0]), np.array([-5.0, -1.0, -1.0]), 1e6) is None


def test_design_repr_leaves_out_a0_and_the_poles_and_x_is_checked_by_name():
    d = design2()
    text = repr(d)
    assert text.startswith("DSVSCDesign(A=") and "c_max=" in text
    assert "A0=" not in text and "poles=" not in text
    with pytest.raises(ValueError) as exc:
        d.V([1.0, 2.0, 3.0])
    assert str(exc.value) == "x: must have 2 elements (got 3)"
    with pytest.raises(ValueError) as exc:
        d.contains([math.nan, 0.0])
    assert str(exc.value) == "x: must be finite (got [nan, 0.0])"


@pytest.mark.parametrize("R, message", [
    (np.diag([1.0, -2.0]), "R: not positive definite (smallest eigenvalue -2); k: A0 = A - B k^T is too "
                           "ill-conditioned"),
    (np.diag([-0.5, 3.0]), "R: not positive definite (smallest eigenvalue -0.5); k: A0 = A - B k^T is too "
                           "ill-conditioned"),
    (np.array([[1.0, math.nan], [math.nan, 1.0]]),
     "R: the Lyapunov equation has no finite solution (k: A0 ill-conditioned)"),
])
def test_a_lyapunov_solution_that_is_not_positive_definite_is_refused(monkeypatch, R, message):
    """Fault injection: scipy's solver returning an indefinite or non-finite R (an ill-conditioned A0)."""
    import ehservo.control.dsvsc_design as mod

    monkeypatch.setattr(mod, "solve_continuous_lyapunov", lambda a, q: R.copy())
    with pytest.raises(ValueError) as exc:
        design2()
    assert str(exc.value) == message


def test_design_is_frozen():
    import dataclasses

    d = design2()
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.c_max = 1.0


def test_c_max_of_a_small_gain():
    """k^T R^-1 k < 1 (a small k on a stable A): still c_max = ub^2 / (k^T R^-1 k), finite."""
    A, B, k = np.diag([-1.0, -2.0]), np.array([1.0, 1.0]), np.array([0.1, 0.0])
    R = kron_lyapunov(A - np.outer(B, k), np.eye(2))
    kRk = k @ np.linalg.solve(R, k)
    assert 0.0 < kRk < 1.0
    d = design_dsvsc(A, B, k, [0.0, 0.0], np.eye(2), 1.0, 1.0, 2.0, 0.6, 0.5)
    assert d.c_max == pytest.approx((2.0 / 1.6) ** 2 / kRk, rel=1e-12)


def test_frozen_hurwitz_interval_with_a_small_routh_margin():
    """error_model(1, 1, 1), k = [-1, -0.5, 0]: s^3 + s^2 + 1.5 s + 1, a b - c = 0.5 at p = 0;
    l = [-1, 0, 0]: c = 1 + p > 0 and 1.5 - (1 + p) > 0: p in (-1, 0.5)."""
    A, B = error_model(1.0, 1.0, 1.0)
    assert frozen_hurwitz_interval(A, B, [-1.0, -0.5, 0.0], [-1.0, 0.0, 0.0]) == pytest.approx((-1.0, 0.5),
                                                                                             rel=1e-12)
