"""The sliding surface's Hurwitz check at its edges (issue 25): c1 = 0, c2 = 0, non-finite;
the PID law, the SMC defaults and ``paper_surface`` (Eqs. 19, 23) by hand.

``p^2 + c2 p + c1`` has both roots in the open left half-plane iff c1 > 0 and c2 > 0; the
roots are checked here with numpy, independently of the check in ``control/sliding.py``.
"""

import math

import numpy as np
import pytest

from ehservo.control import SMC


def _hurwitz(c1, c2):
    return bool(np.all(np.real(np.roots([1.0, c2, c1])) < 0.0))


@pytest.mark.parametrize("c1, c2", [(0.0, 60.0), (900.0, 0.0), (0.0, 0.0), (-1.0, 60.0), (900.0, -1e-12),
                                    (-0.0, 60.0)])
def test_a_surface_on_or_past_the_stability_edge_is_refused(c1, c2):
    assert not _hurwitz(c1, c2)  # c1 = 0: a root at p = 0; c2 = 0: roots on the imaginary axis
    with pytest.raises(ValueError) as exc:
        SMC(c1=c1, c2=c2)
    assert str(exc.value) == (f"c1, c2: p^2 + c2 p + c1 must be Hurwitz, i.e. c1 > 0 and c2 > 0 "
                              f"(got c1={float(c1)!r}, c2={float(c2)!r})")


@pytest.mark.parametrize("c1, c2", [(1e-300, 1e-300), (900.0, 60.0), (1.0, 1e-6)])
def test_a_hurwitz_surface_is_accepted(c1, c2):
    assert _hurwitz(c1, c2)
    smc = SMC(c1=c1, c2=c2)
    assert (smc.c1, smc.c2) == (c1, c2) and type(smc.c1) is float


@pytest.mark.parametrize("c1, c2, name", [(math.nan, 60.0, "c1"), (900.0, math.inf, "c2")])
def test_non_finite_surface_coefficients_name_the_coefficient(c1, c2, name):
    with pytest.raises(ValueError, match=f"^{name}"):
        SMC(c1=c1, c2=c2)


# --------------------------------------------------------------------------- PID (control/pid.py)
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from ehservo.control import PID  # noqa: E402
from ehservo.model.parameters import SystemParameters  # noqa: E402


def _pid_call(ctrl, model, r, dr, y, dy, integral, ts=1e-3):
    from ehservo.control.pid import pid_step

    cs, log = np.array([integral]), np.zeros(1)
    u = pid_step(np.asarray(ctrl.pack(model, ts), float), cs, np.array([r, dr, 0.0, 0.0]),
                 np.array([y, dy, 0.0]), ts, log)
    return u, cs[0], log[0]


_finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(kp=st.floats(0.0, 20.0), ki=st.floats(0.0, 50.0), kd=st.floats(0.0, 0.1),
       r=st.floats(-10.0, 10.0, **_finite), dr=st.floats(-50.0, 50.0, **_finite),
       y=st.floats(-10.0, 10.0, **_finite), dy=st.floats(-50.0, 50.0, **_finite),
       integral=st.floats(-2.0, 2.0, **_finite), u0=st.sampled_from([10.0, 2.5]))
def test_pid_step_by_hand(kp, ki, kd, r, dr, y, dy, integral, u0):
    """u = Kp e1 + Ki int(e1) + Kd e2; the integral moves by e1 ts unless u is past +-u0 in e1's direction."""
    if kp == ki == kd == 0.0:
        kp = 1.0
    model, ts = SystemParameters(u0=u0), 1e-3
    u, new, logged = _pid_call(PID(kp=kp, ki=ki, kd=kd), model, r, dr, y, dy, integral, ts)
    e1, e2 = r - y, dr - dy
    expected = kp * e1 + ki * integral + kd * e2
    assert u == pytest.approx(expected, rel=1e-12, abs=1e-12)
    frozen = (expected > u0 and e1 > 0.0) or (expected < -u0 and e1 < 0.0)
    assert new == pytest.approx(integral if frozen else integral + e1 * ts, rel=1e-12, abs=1e-15)
    assert logged == new


@pytest.mark.parametrize("r, integral, frozen", [
    (3.0, 0.0, True),     # u = 30 > u0 = 10, e1 > 0: held
    (-3.0, 0.0, True),    # u = -30 < -u0, e1 < 0: held
    (0.5, -10.0, False),  # u = 5 - 100 < -u0 but e1 > 0: the integral unwinds
    (-0.5, 10.0, False),  # u = -5 + 100 > u0 but e1 < 0: unwinds
    (1.0, 0.0, False),    # u = 10 = u0 exactly: not beyond, integrates
    (-1.0, 0.0, False),   # u = -10 = -u0 exactly
])
def test_pid_conditional_integration_edges(r, integral, frozen):
    u, new, _ = _pid_call(PID(kp=10.0, ki=10.0), SystemParameters(), r, 0.0, 0.0, 0.0, integral, ts=0.01)
    assert u == pytest.approx(10.0 * r + 10.0 * integral)
    assert new == pytest.approx(integral if frozen else integral + r * 0.01, rel=1e-15)


def test_pid_gains_packing_and_checks():
    import ehservo.control.pid as pid_module
    from ehservo.control import CONTROLLERS

    model = SystemParameters(u0=7.5)
    ctrl = PID(kp=2, ki=0.5, kd=0.01)
    assert ctrl.packed(model, 1e-3) == {"kp": 2.0, "ki": 0.5, "kd": 0.01, "u0": 7.5}
    assert type(ctrl.kp) is float and type(ctrl.ki) is float and type(ctrl.kd) is float
    np.testing.assert_array_equal(ctrl.pack(model, 1e-3), [2.0, 0.5, 0.01, 7.5])
    assert PID() == PID(kp=5.0, ki=0.0, kd=0.0)
    assert PID(kp=0.0, ki=1.0).ki == 1.0 and PID(kp=0.0, kd=0.1).kd == 0.1  # one gain is enough
    for gains, message in [({"kp": -1.0}, "kp: must be >= 0 (got -1.0)"), ({"ki": -2.0}, "ki: must be >= 0 (got -2.0)"),
                           ({"kd": -0.5}, "kd: must be >= 0 (got -0.5)"),
                           ({"kp": 0.0}, "kp, ki, kd: at least one gain must be > 0")]:
        with pytest.raises(ValueError) as exc:
            PID(**gains)
        assert str(exc.value) == message
    assert CONTROLLERS["pid"] is PID and PID.name == "pid"
    assert getattr(pid_module, PID.kernel) is pid_module.pid_step
    assert (PID.n_state, PID.signal_names, PID.signal_units) == (1, ("integral",), ("V s",))
    np.testing.assert_array_equal(PID().initial_state(model), [0.0])


def test_pid_search_box_is_the_documented_one_below_the_p_only_stability_limit():
    """docs/tuning.md: kp [0.5, 19], ki [1e-3, 10], kd [1e-4, 0.05]; kp stays below the limit at which
    the P loop on Table 1's third-order model loses stability (python-control's closed-loop poles)."""
    import control

    from ehservo.model.linear import Linear3Plant

    box = {p.name: (p.low, p.high) for p in PID.search_space.parameters}
    assert box == {"kp": (0.5, 19.0), "ki": (1e-3, 10.0), "kd": (1e-4, 0.05)}
    model = SystemParameters()
    loop = Linear3Plant(model).to_control()  # u [V] -> Uf = Kf y [V]

    def stable(kp):
        return bool(np.all(np.real(control.poles(control.feedback(kp * loop, 1))) < 0.0))

    limit = 2.0 * model.xi_h * model.omega_h / model.Kv  # Routh-Hurwitz on s^3 + a3 s^2 + a2 s + b kp
    assert stable(box["kp"][1]) and stable(0.98 * limit) and not stable(1.02 * limit)
    assert box["kp"][1] < limit < 1.05 * box["kp"][1]


# --------------------------------------------------------------------------- SMC defaults and the switching functions
def test_smc_defaults_are_the_documented_design():
    """docs/smc.md: a double root at -30 rad/s, eps / b = 0.077 V, k ts = 0.3 at 1 ms, in-layer gain 800 1/s."""
    import ehservo.control.smc as smc_module
    from ehservo.control import CONTROLLERS

    c, b = SMC(), SystemParameters().b
    np.testing.assert_allclose(np.roots([1.0, c.c2, c.c1]), [-30.0, -30.0], rtol=1e-6)
    assert c.eps / b == pytest.approx(0.077, abs=5e-4) and c.k * 1e-3 == pytest.approx(0.3)
    assert (c.switching, c.k + c.eps / c.phi) == ("sign", pytest.approx(800.0))
    assert CONTROLLERS["smc"] is SMC and getattr(smc_module, SMC.kernel) is smc_module.smc_step
    assert (SMC.n_state, SMC.signal_names, SMC.signal_units) == (0, ("s", "u_eq", "u_reach"), ("V/s^2", "V", "V"))
    packed = SMC(c1=400.0, c2=50.0, eps=1e3, k=20.0, switching="tanh", phi=5.0).packed(SystemParameters(), 1e-3)
    model = SystemParameters()
    assert packed == {"c1": 400.0, "c2": 50.0, "eps": 1e3, "k": 20.0, "a2": model.a2, "a3": model.a3,
                      "b": model.b, "switching": 2.0, "phi": 5.0}
    for gain, value in (("c1", 400), ("c2", 60), ("eps", 3), ("k", 3), ("phi", 3)):
        assert type(getattr(SMC(**{gain: value}), gain)) is float


def test_smc_search_box_is_the_documented_one():
    """docs/tuning.md: c1 [10, 1e7], c2 [1, 1e4], eps [1, 1e8], k [0.1, 1e4]; phi [0.01, 1e5] not with sign."""
    space = SMC.search_space
    assert {p.name: (p.low, p.high) for p in space.parameters} == {
        "c1": (10.0, 1e7), "c2": (1.0, 1e4), "eps": (1.0, 1e8), "k": (0.1, 1e4), "phi": (0.01, 1e5)}
    assert space.unless == (("phi", "switching", "sign"),)


def test_switching_functions_at_zero_and_at_the_layer_edge():
    from ehservo.control.sliding import SWITCHING, _sig, _sign, switch_function

    assert SWITCHING == {"sign": 0, "sat": 1, "tanh": 2}
    assert switch_function(0.0, 0, 1.0) == 0.0  # sign(0) = 0: no switching on the surface
    assert (switch_function(1e-300, 0, 1.0), switch_function(-1e-300, 0, 1.0)) == (1.0, -1.0)
    assert (switch_function(2.0, 1, 2.0), switch_function(-2.0, 1, 2.0)) == (1.0, -1.0)
    assert (switch_function(3.0, 1, 2.0), switch_function(-3.0, 1, 2.0), switch_function(1.0, 1, 2.0)) == (1.0, -1.0, 0.5)
    assert switch_function(1.0, 2, 2.0) == pytest.approx(math.tanh(0.5), rel=1e-15)
    assert (_sign(0.0), _sign(-0.5), _sign(4.0)) == (0.0, -1.0, 1.0)
    assert (_sig(0.0, 0.5), _sig(-4.0, 0.5), _sig(9.0, 0.5)) == (0.0, -2.0, 3.0)


@pytest.mark.parametrize("ctrl, gain", [(SMC(), "c1"), (PID(), "kp")])
def test_controllers_are_frozen(ctrl, gain):
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(ctrl, gain, 1.0)


def test_an_unknown_switching_function_is_one_exact_message():
    with pytest.raises(ValueError) as exc:
        SMC(switching="sigmoid")
    assert str(exc.value) == "switching: must be one of sign, sat, tanh (got 'sigmoid')"


def test_paper_surface_by_hand():
    """Eq. 19 and Eq. 23 (docs/equations.md §4) on integers: e = rd - xh = (12, 15, 15)."""
    from ehservo.control.sliding import paper_surface

    s, u_eq = paper_surface(2.0, 3.0, 5.0, 7.0, 11.0, np.array([13.0, 17.0, 19.0, 23.0]), np.array([1.0, 2.0, 4.0]))
    assert s == 2 * 12 + 3 * 15 + 15  # c1 e1 + c2 e2 + e3
    assert u_eq == pytest.approx((2 * 15 + 3 * 15 + 5 * 2 + 7 * 4 + 23) / 11, rel=1e-15)


_num = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(c=st.tuples(st.floats(0.1, 1e3), st.floats(0.1, 1e2)), a=st.tuples(st.floats(0.0, 1e3), st.floats(0.0, 1e2)),
       b=st.floats(0.5, 1e3), rd=st.tuples(_num, _num, _num, _num), xh=st.tuples(_num, _num, _num))
def test_paper_equivalent_control_holds_the_sliding_variable(c, a, b, rd, xh):
    """On the design model y''' = -a2 y' - a3 y'' + b u (§3.2), u = u_eq gives s' = 0, with
    s' = c1 e1' + c2 e2' + e3' = c1 e2 + c2 e3 + r''' - y''' (the errors' derivatives of §1)."""
    from ehservo.control.sliding import paper_surface

    (c1, c2), (a2, a3) = c, a
    s, u_eq = paper_surface(c1, c2, a2, a3, b, np.array(rd), np.array(xh))
    e1, e2, e3 = rd[0] - xh[0], rd[1] - xh[1], rd[2] - xh[2]
    assert s == pytest.approx(c1 * e1 + c2 * e2 + e3, rel=1e-12, abs=1e-9)
    y3 = -a2 * xh[1] - a3 * xh[2] + b * u_eq
    scale = abs(c1 * e2) + abs(c2 * e3) + abs(rd[3]) + abs(a2 * xh[1]) + abs(a3 * xh[2]) + 1.0
    assert abs(c1 * e2 + c2 * e3 + rd[3] - y3) <= 1e-12 * scale
