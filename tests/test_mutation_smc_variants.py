"""The SMC variants' steps by hand (issue 25, mutation testing): super-twisting, integral, terminal.

Each compiled step is called on hand-made numbers (dyadic where an equality must be exact)
with the packed array written out in the order the classes document, and every logged
signal, the returned command and the updated state are compared with the formulas of the
classes' docstrings evaluated by hand here. The conditional integration is checked at its
edges (a command exactly at ``u0``, either sign of the increment). The checks of the
gains are compared with their whole messages.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehservo.control import IntegralSMC, SuperTwistingSMC, TerminalSMC
from ehservo.control.ismc import ismc_step
from ehservo.control.stsmc import stsmc_step
from ehservo.control.tsmc import tsmc_step
from ehservo.model.parameters import SystemParameters

MODEL = SystemParameters()
#: r, r', r'', r''' and y, y', y'': e1 = 0.5, e2 = 1, e3 = 2
RD = (1.0, 2.0, 3.0, 0.5)
XH = (0.5, 1.0, 1.0)


def _call(step, cp, cs, rd=RD, xh=XH, ts=0.01):
    cs = np.asarray(cs, dtype=float)
    log = np.zeros(4)
    u = step(np.asarray(cp, dtype=float), cs, np.asarray(rd, float), np.asarray(xh, float), ts, log)
    return u, cs, log


def _surface(c1, c2, a2, a3, b, rd=RD, xh=XH):
    """s = c1 e1 + c2 e2 + e3 and u_eq = (c1 e2 + c2 e3 + a2 y' + a3 y'' + r''') / b (Eqs. 19, 23)."""
    e1, e2, e3 = rd[0] - xh[0], rd[1] - xh[1], rd[2] - xh[2]
    return c1 * e1 + c2 * e2 + e3, (c1 * e2 + c2 * e3 + a2 * xh[1] + a3 * xh[2] + rd[3]) / b


# --------------------------------------------------------------------------- super-twisting
def _st_cp(k1=4.0, k2=5.0, k3=6.0, u0=100.0, c1=2.0, c2=3.0, a2=0.5, a3=0.25, b=2.0):
    return [c1, c2, k1, k2, k3, a2, a3, b, u0]  # [c1, c2, k1, k2, k3, a2, a3, b, u0]


def test_super_twisting_step_by_hand():
    s, u_eq = _surface(2.0, 3.0, 0.5, 0.25, 2.0)
    assert (s, u_eq) == (2.0 * 0.5 + 3.0 * 1.0 + 2.0, (2.0 + 6.0 + 0.5 + 0.25 + 0.5) / 2.0)
    u, cs, log = _call(stsmc_step, _st_cp(), [0.3])
    u_reach = (4.0 * math.sqrt(s) + 6.0 * s - 0.3) / 2.0  # (k1 |s|^(1/2) sgn(s) + k3 s - v) / b
    assert log.tolist() == pytest.approx([s, 0.3, u_eq, u_reach], rel=1e-15)
    assert u == pytest.approx(u_eq + u_reach, rel=1e-15)
    assert cs[0] == pytest.approx(0.3 - 5.0 * 0.01, rel=1e-15)  # v' = -k2 sgn(s)
    # s < 0: sgn(s) = -1, |s|^(1/2) from |s|
    rd = (0.0, 0.0, 0.0, 0.5)
    s, u_eq = _surface(2.0, 3.0, 0.5, 0.25, 2.0, rd=rd)
    assert s == -5.0  # e = (-0.5, -1, -1)
    u, cs, log = _call(stsmc_step, _st_cp(), [0.3], rd=rd)
    assert log[3] == pytest.approx((-4.0 * math.sqrt(5.0) - 30.0 - 0.3) / 2.0, rel=1e-15)
    assert cs[0] == pytest.approx(0.3 + 0.05, rel=1e-15)
    # on the surface v stays
    rd = (0.5, 1.0, 1.0, 0.0)
    u, cs, log = _call(stsmc_step, _st_cp(), [0.3], rd=rd)
    assert log[0] == 0.0 and cs[0] == 0.3 and u == pytest.approx((0.5 + 0.25 - 0.3) / 2.0, rel=1e-15)


def test_super_twisting_integrator_freezes_only_past_u0_in_the_pushing_direction():
    # k1 = 0 keeps every number dyadic: u = u_eq + (k3 s - v) / b exactly
    s, u_eq = _surface(2.0, 3.0, 0.5, 0.25, 2.0)
    u_exact = u_eq + (6.0 * s - 0.5) / 2.0
    assert _call(stsmc_step, _st_cp(k1=0.0, u0=u_exact), [0.5])[0] == u_exact
    # at u = u0 exactly: not beyond, v integrates (dv < 0 would raise u)
    assert _call(stsmc_step, _st_cp(k1=0.0, u0=u_exact), [0.5])[1][0] == 0.5 - 0.05
    # just beyond: frozen
    assert _call(stsmc_step, _st_cp(k1=0.0, u0=u_exact - 0.25), [0.5])[1][0] == 0.5
    # beyond +u0 but dv > 0 (s < 0) lowers u: integrates
    rd = (0.0, 0.0, 0.0, 100.0)  # s = -5, u dominated by r''' / b = +50
    u, cs, _ = _call(stsmc_step, _st_cp(k1=0.0, u0=1.0), [0.5], rd=rd)
    assert u > 1.0 and cs[0] == 0.5 + 0.05
    # below -u0 with dv > 0 (s < 0): frozen; exactly at -u0: integrates
    rd = (0.0, 0.0, 0.0, 0.5)
    u, cs, _ = _call(stsmc_step, _st_cp(k1=0.0, u0=1.0), [0.5], rd=rd)
    assert u < -1.0 and cs[0] == 0.5
    assert _call(stsmc_step, _st_cp(k1=0.0, u0=-u), [0.5], rd=rd)[1][0] == 0.5 + 0.05
    # below -u0 with dv < 0 (s > 0) raises u: integrates
    rd = (1.0, 2.0, 3.0, -100.0)
    u, cs, _ = _call(stsmc_step, _st_cp(k1=0.0, u0=1.0), [0.5], rd=rd)
    assert u < -1.0 and cs[0] == 0.5 - 0.05


def test_super_twisting_class():
    c = SuperTwistingSMC(c1=2, c2=3, k1=4, k2=5, k3=6)
    assert all(type(getattr(c, g)) is float for g in ("c1", "c2", "k1", "k2", "k3"))
    assert c.pack(MODEL, 1e-3).tolist() == [2.0, 3.0, 4.0, 5.0, 6.0, MODEL.a2, MODEL.a3, MODEL.b, MODEL.u0]
    assert (c.name, c.kernel, c.n_state) == ("stsmc", "stsmc_step", 1)
    assert c.signal_names == ("s", "v", "u_eq", "u_reach") and c.signal_units == ("V/s^2", "V/s^3", "V", "V")
    d = SuperTwistingSMC()  # the documented defaults
    assert (d.c1, d.c2, d.k1, d.k2, d.k3) == (900.0, 60.0, 300.0, 1e5, 300.0)
    assert SuperTwistingSMC(k1=0.0, k3=1.0).k1 == 0.0 and SuperTwistingSMC(k1=1.0, k3=0.0).k3 == 0.0
    for gain in ("k1", "k2", "k3"):
        with pytest.raises(ValueError) as info:
            SuperTwistingSMC(**{gain: -1.0})
        assert str(info.value) == f"{gain}: must be >= 0 (got -1.0)"
    with pytest.raises(ValueError) as info:
        SuperTwistingSMC(k1=0.0, k3=0.0)
    assert str(info.value) == "k1, k3: at least one must be > 0 (otherwise s is not driven to 0)"
    with pytest.raises(ValueError, match=r"^c1, c2: p\^2"):
        SuperTwistingSMC(c1=-1.0)


# --------------------------------------------------------------------------- integral SMC
def _is_cp(k=4.0, eps=8.0, switching=1.0, phi=16.0, u0=100.0, c1=2.0, c2=3.0, a2=0.5, a3=0.25, b=2.0):
    return [c1, c2, k, eps, a2, a3, b, switching, phi, u0]  # [c1, c2, k, eps, a2, a3, b, switching, phi, u0]


def test_integral_smc_first_and_second_step_by_hand():
    s0, u_eq = _surface(2.0, 3.0, 0.5, 0.25, 2.0)  # s0 = 6
    u, cs, log = _call(ismc_step, _is_cp(), [0.0, 0.0])
    # first step: w = -s0, s = 0, u = u_eq + (k s0 + eps sat(0)) / b; then w += k s0 ts
    assert log.tolist() == [0.0, s0, u_eq, 4.0 * s0 / 2.0] and u == u_eq + 4.0 * s0 / 2.0
    assert cs.tolist() == [-s0 + 4.0 * s0 * 0.01, 1.0]
    # second step from another state: w is kept, s = s0 + w
    xh = (0.75, 1.5, 2.5)
    s0b, u_eqb = _surface(2.0, 3.0, 0.5, 0.25, 2.0, xh=xh)
    w = cs[0]
    u, cs, log = _call(ismc_step, _is_cp(), cs, xh=xh)
    s = s0b + w
    u_reach = (4.0 * s0b + 8.0 * max(-1.0, min(1.0, s / 16.0))) / 2.0
    assert log.tolist() == pytest.approx([s, s0b, u_eqb, u_reach], rel=1e-15)
    assert u == pytest.approx(u_eqb + u_reach, rel=1e-15)
    assert cs.tolist() == pytest.approx([w + 4.0 * s0b * 0.01, 1.0], rel=1e-15)


def test_integral_smc_started_state_is_not_reset():
    s0, _ = _surface(2.0, 3.0, 0.5, 0.25, 2.0)
    u, cs, log = _call(ismc_step, _is_cp(switching=0.0), [-2.0, 1.0])  # sign
    assert log[0] == s0 - 2.0 and log[3] == (4.0 * s0 + 8.0) / 2.0 and cs.tolist() == [-2.0 + 4.0 * 6.0 * 0.01, 1.0]
    u, cs, log = _call(ismc_step, _is_cp(switching=2.0), [-2.0, 1.0])  # tanh
    assert log[3] == pytest.approx((4.0 * s0 + 8.0 * math.tanh((s0 - 2.0) / 16.0)) / 2.0, rel=1e-15)


def test_integral_smc_freezes_w_only_past_u0_in_the_pushing_direction():
    s0, u_eq = _surface(2.0, 3.0, 0.5, 0.25, 2.0)
    u_exact = u_eq + 4.0 * s0 / 2.0  # the first step's command (s = 0, sat(0) = 0): dyadic
    dw = 4.0 * s0 * 0.01
    assert _call(ismc_step, _is_cp(u0=u_exact), [0.0, 0.0])[1][0] == -s0 + dw  # at u0: integrates
    assert _call(ismc_step, _is_cp(u0=u_exact - 0.25), [0.0, 0.0])[1][0] == -s0  # beyond, dw > 0: frozen
    # s0 < 0 (dw < 0) beyond +u0: integrates; below -u0: frozen, at -u0: integrates
    rd = (0.0, 0.0, 0.0, 200.0)
    s0n, u_eqn = _surface(2.0, 3.0, 0.5, 0.25, 2.0, rd=rd)
    assert s0n == -5.0
    u, cs, _ = _call(ismc_step, _is_cp(u0=1.0), [0.0, 0.0], rd=rd)
    assert u > 1.0 and cs[0] == 5.0 + 4.0 * -5.0 * 0.01
    rd = (0.0, 0.0, 0.0, 0.5)
    u, cs, _ = _call(ismc_step, _is_cp(u0=1.0), [0.0, 0.0], rd=rd)
    assert u < -1.0 and cs[0] == 5.0
    assert _call(ismc_step, _is_cp(u0=-u), [0.0, 0.0], rd=rd)[1][0] == 5.0 + 4.0 * -5.0 * 0.01
    # s0 > 0 (dw > 0) below -u0: integrates
    rd = (1.0, 2.0, 3.0, -200.0)
    u, cs, _ = _call(ismc_step, _is_cp(u0=1.0), [0.0, 0.0], rd=rd)
    assert u < -1.0 and cs[0] == -s0 + dw


def test_integral_smc_class():
    c = IntegralSMC(c1=2, c2=3, k=4, eps=8, switching="sat", phi=16)
    assert all(type(getattr(c, g)) is float for g in ("c1", "c2", "k", "eps", "phi"))
    assert c.pack(MODEL, 1e-3).tolist() == [2.0, 3.0, 4.0, 8.0, MODEL.a2, MODEL.a3, MODEL.b, 1.0, 16.0, MODEL.u0]
    assert IntegralSMC(switching="sign").pack(MODEL, 1e-3)[7] == 0.0
    assert IntegralSMC().pack(MODEL, 1e-3)[7] == 2.0
    assert (c.name, c.kernel, c.n_state) == ("ismc", "ismc_step", 2)
    assert c.signal_names == ("s", "s0", "u_eq", "u_reach") and c.signal_units == ("V/s^2", "V/s^2", "V", "V")
    d = IntegralSMC()
    assert (d.c1, d.c2, d.k, d.eps, d.switching, d.phi) == (900.0, 60.0, 300.0, 5e4, "tanh", 100.0)
    assert IntegralSMC(k=0.0, eps=0.0).k == 0.0
    for gains, message in (({"k": -1.0}, "k: must be >= 0 (got -1.0)"), ({"eps": -1.0}, "eps: must be >= 0 (got -1.0)"),
                           ({"phi": 0.0}, "phi: must be > 0 (got 0.0)"),
                           ({"switching": "x"}, "switching: must be one of sign, sat, tanh (got 'x')")):
        with pytest.raises(ValueError) as info:
            IntegralSMC(**gains)
        assert str(info.value) == message
    with pytest.raises(ValueError, match=r"^c1, c2: p\^2"):
        IntegralSMC(c2=0.0)


# --------------------------------------------------------------------------- terminal SMC
def _ts_cp(lam=2.0, beta=4.0, gamma=1.5, eta=8.0, switching=1.0, phi=16.0, a2=0.5, a3=0.25, b=2.0):
    return [lam, beta, gamma, eta, a2, a3, b, switching, phi]  # [lam, beta, gamma, eta, a2, a3, b, sw, phi]


def test_terminal_smc_step_by_hand():
    # e1 = 0.5, e2 = 1, e3 = 2: sigma = lam e1 + e2 = 2, sigma' = e3 + lam e2 = 4
    u, cs, log = _call(tsmc_step, _ts_cp(), [0.0])
    s = 2.0 + 4.0 ** 1.5 / 4.0  # sigma + sig(sigma')^gamma / beta = 2 + 8/4
    u_eq = (0.5 * 1.0 + 0.25 * 1.0 + 0.5 + 2.0 * 2.0) / 2.0  # (a2 y' + a3 y'' + r''' + lam e3) / b
    u_reach = ((4.0 / 1.5) * 4.0 ** 0.5 + 8.0 * (s / 16.0)) / 2.0  # ((beta/gamma) sig^(2-gamma) + eta sat) / b
    assert log.tolist() == pytest.approx([s, 2.0, u_eq, u_reach], rel=1e-15)
    assert u == pytest.approx(u_eq + u_reach, rel=1e-15) and cs.tolist() == [0.0]
    # sigma' = -4: the signed powers
    rd = (1.0, 2.0, -5.0, 0.5)  # e3 = -6: sigma' = -6 + 2 = -4
    u, cs, log = _call(tsmc_step, _ts_cp(switching=0.0), [0.0], rd=rd)
    s = 2.0 - 8.0 / 4.0
    assert log[0] == pytest.approx(s, abs=1e-15) and log[1] == 2.0
    u_eq = (0.5 + 0.25 + 0.5 + 2.0 * -6.0) / 2.0
    assert log[2] == u_eq
    assert log[3] == pytest.approx((-(4.0 / 1.5) * 2.0 + 8.0 * np.sign(log[0])) / 2.0, rel=1e-15)


def test_terminal_smc_class():
    c = TerminalSMC(lam=2, beta=4, gamma=1.5, eta=8, switching="tanh", phi=16)
    assert all(type(getattr(c, g)) is float for g in ("lam", "beta", "gamma", "eta", "phi"))
    assert c.pack(MODEL, 1e-3).tolist() == [2.0, 4.0, 1.5, 8.0, MODEL.a2, MODEL.a3, MODEL.b, 2.0, 16.0]
    assert TerminalSMC(switching="sat").pack(MODEL, 1e-3)[7] == 1.0
    assert (c.name, c.kernel, c.n_state) == ("tsmc", "tsmc_step", 0)
    assert c.signal_names == ("s", "sigma", "u_eq", "u_reach") and c.signal_units == ("V/s", "V/s", "V", "V")
    d = TerminalSMC()
    assert (d.lam, d.beta, d.gamma, d.eta, d.switching, d.phi) == (20.0, 1000.0, 5.0 / 3.0, 5e4, "tanh", 1.0)
    assert TerminalSMC(eta=0.0).eta == 0.0
    assert type(TerminalSMC(gamma=np.float64(1.5)).gamma) is float  # checked values are written back as floats
    for gains, message in (({"lam": 0.0}, "lam: must be > 0 (got 0.0)"), ({"beta": 0.0}, "beta: must be > 0 (got 0.0)"),
                           ({"gamma": -1.0}, "gamma: must be > 0 (got -1.0)"),
                           ({"gamma": 1.0}, "gamma: must lie in (1, 2) (got 1.0)"),
                           ({"gamma": 2.0}, "gamma: must lie in (1, 2) (got 2.0)"),
                           ({"eta": -1.0}, "eta: must be >= 0 (got -1.0)"), ({"phi": 0.0}, "phi: must be > 0 (got 0.0)"),
                           ({"switching": "x"}, "switching: must be one of sign, sat, tanh (got 'x')")):
        with pytest.raises(ValueError) as info:
            TerminalSMC(**gains)
        assert str(info.value) == message
