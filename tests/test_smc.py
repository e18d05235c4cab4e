"""Sliding mode controllers (issue 4, docs/equations.md §4, paper Eqs. 19-23).

Every control law is checked against an independent computation: the
derivative of the sliding variable is rebuilt from the plant's own state-space
matrices (``Linear3Plant.to_control()``, python-control) and must equal the
reaching law; the sliding dynamics are compared with python-control's solution
of ``[e1', e2'] = [[0, 1], [-c1, -c2]] [e1, e2]``; Hurwitz checks with
``numpy.roots``. Closed-loop numbers (chattering, sine tracking) are printed:
run ``pytest -s tests/test_smc.py`` to see them.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.sim.config import read_params_file
from ehservo.control import CONTROLLERS, make_controller, parse_gains
from ehservo.control.ismc import IntegralSMC, ismc_step
from ehservo.control.smc import SMC, smc_step
from ehservo.control.stsmc import SuperTwistingSMC, stsmc_step
from ehservo.control.tsmc import TerminalSMC, tsmc_step
from ehservo.sim.estimators import FiniteDifference
from ehservo.analysis.metrics import chattering_index, sine_metrics, step_metrics, total_variation
from ehservo.model.parameters import SystemParameters
from ehservo.model.linear import Linear3Plant
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import simulate, simulate_batch

P = SystemParameters()
KF = P.Kf
STEP_M = 0.02  # the paper's 20 mm step
SINE = Sine(amplitude=0.02, omega=0.4 * math.pi)  # the paper's sine


# --------------------------------------------------------------------------- helpers
def sw_ref(s: float, kind: str, phi: float) -> float:
    """Switching functions written independently of the module."""
    if kind == "sign":
        return float(np.sign(s))
    if kind == "sat":
        return float(np.clip(s / phi, -1.0, 1.0))
    return float(np.tanh(s / phi))


def sig(x: float, p: float) -> float:
    return float(np.sign(x) * np.abs(x) ** p)


def third_derivative(params: SystemParameters, xh: np.ndarray, u: float) -> float:
    """y''' [V/s^3] from python-control's state-space model of the plant at ``xh`` [V]."""
    sys = Linear3Plant(params).to_control()
    x = np.asarray(xh, dtype=float) / params.Kf  # SI state
    xdot = sys.A @ x + sys.B[:, 0] * u
    return params.Kf * xdot[2]


def call(step, cp, rd, xh, n_state=1, n_log=4, cs=None, ts=1e-3):
    cs = np.zeros(max(n_state, 1)) if cs is None else cs
    log = np.zeros(n_log)
    u = step(np.asarray(cp, float), cs, np.asarray(rd, float), np.asarray(xh, float), ts, log)
    return u, cs, log


finite = dict(allow_nan=False, allow_infinity=False)
volts = st.floats(-5.0, 5.0, **finite)
rates = st.floats(-20.0, 20.0, **finite)
accels = st.floats(-1e3, 1e3, **finite)
jerks = st.floats(-1e4, 1e4, **finite)
models = st.builds(
    SystemParameters,
    mt=st.floats(10.0, 50.0),
    Vt=st.floats(1e-4, 4e-4),
    Bp=st.floats(0.0, 2000.0),
    Ka=st.floats(0.002, 0.008),
)
switchings = st.sampled_from(["sign", "sat", "tanh"])


# --------------------------------------------------------------------------- validation
nonzero = st.floats(-1e6, 1e6, **finite).filter(lambda v: v == 0.0 or abs(v) > 1e-2)


@settings(max_examples=200, deadline=None)
@given(c1=nonzero, c2=nonzero)
def test_hurwitz_check_matches_numpy_roots(c1, c2):
    hurwitz = bool(np.all(np.roots([1.0, c2, c1]).real < 0.0))
    for cls in (SMC, SuperTwistingSMC, IntegralSMC):
        if hurwitz:
            assert cls(c1=c1, c2=c2).c1 == c1
        else:
            with pytest.raises(ValueError, match=r"c1, c2: p\^2 \+ c2 p \+ c1 must be Hurwitz"):
                cls(c1=c1, c2=c2)


@pytest.mark.parametrize(
    "cls, gains, match",
    [
        (SMC, {"c1": math.nan}, "c1: must be finite"),
        (SMC, {"eps": -1.0}, "eps: must be >= 0"),
        (SMC, {"k": math.inf}, "k: must be finite"),
        (SMC, {"phi": 0.0}, "phi: must be > 0"),
        (SMC, {"switching": "sigmoid"}, "switching: must be one of sign, sat, tanh"),
        (SMC, {"switching": 1}, "switching: must be one of"),
        (SuperTwistingSMC, {"k2": -1.0}, "k2: must be >= 0"),
        (SuperTwistingSMC, {"k1": 0.0, "k3": 0.0}, "k1, k3: at least one must be > 0"),
        (IntegralSMC, {"phi": -2.0}, "phi: must be > 0"),
        (TerminalSMC, {"gamma": 2.0}, r"gamma: must lie in \(1, 2\)"),
        (TerminalSMC, {"gamma": 1.0}, r"gamma: must lie in \(1, 2\)"),
        (TerminalSMC, {"lam": 0.0}, "lam: must be > 0"),
        (TerminalSMC, {"beta": -1.0}, "beta: must be > 0"),
        (TerminalSMC, {"eta": -1.0}, "eta: must be >= 0"),
    ],
)
def test_invalid_gains_raise_naming_the_gain(cls, gains, match):
    with pytest.raises(ValueError, match=match):
        cls(**gains)


def test_registry_cli_gains_and_toml(tmp_path):
    for name, cls in (("smc", SMC), ("stsmc", SuperTwistingSMC), ("ismc", IntegralSMC),
                      ("tsmc", TerminalSMC)):
        assert CONTROLLERS[name] is cls and cls.name == name
    c = make_controller("smc", parse_gains("c1=2500,c2=100,eps=1e4,k=200,switching=tanh,phi=50"))
    assert c == SMC(c1=2500.0, c2=100.0, eps=1e4, k=200.0, switching="tanh", phi=50.0)
    assert isinstance(c.c1, float) and c.to_dict()["gains"]["switching"] == "tanh"
    with pytest.raises(ValueError, match="unknown gain"):
        make_controller("smc", {"lambda": 1.0})
    f = tmp_path / "p.toml"
    f.write_text('[controller]\nkind = "ismc"\ngains = { c1 = 400.0, c2 = 40, switching = "sat" }\n')
    assert read_params_file(f)["controller"] == IntegralSMC(c1=400.0, c2=40.0, switching="sat")
    f.write_text('[controller]\nkind = "smc"\ngains = { c1 = -4.0 }\n')
    with pytest.raises(ValueError, match=r"\[controller\]: c1, c2: .* Hurwitz"):
        read_params_file(f)


def test_cli_smc_csv_carries_s(tmp_path, capsys):
    from ehservo.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--controller", "smc", "--gains",
              "c1=900,c2=60,eps=5e4,k=300,switching=tanh,phi=100",
              "--reference", "step:final=20mm,at=0.1s", "--duration", "0.5", "--out", str(tmp_path)])
    _, err = capsys.readouterr()
    assert exc.value.code == 0, err
    from ehservo.sim.timeseries import read_timeseries_csv

    cols, units = read_timeseries_csv(tmp_path / "timeseries.csv")
    assert list(cols)[:5] == ["t", "r", "y", "u", "e"] and {"s", "u_eq", "u_reach"} <= set(cols)
    assert units["s"] == "V/s^2" and units["u_eq"] == "V"  # volt scale: s = c1 Kf e1 + ...
    s = cols["s"]
    k = int(np.argmax(cols["t"] >= 0.1))
    assert s[k] == pytest.approx(900.0 * KF * STEP_M)  # s = c1 e1 at the step (e2 = e3 = 0)


# --------------------------------------------------------------------------- control laws
@settings(max_examples=150, deadline=None)
@given(model=models, c1=st.floats(1.0, 1e4), c2=st.floats(1.0, 500.0), eps=st.floats(0.0, 1e6),
       k=st.floats(0.0, 2e3), phi=st.floats(1e-3, 1e3), switching=switchings,
       y=volts, dy=rates, ddy=accels, r=volts, dr=rates, ddr=accels, dddr=jerks)
def test_smc_law_gives_the_reaching_law(model, c1, c2, eps, k, phi, switching,
                                        y, dy, ddy, r, dr, ddr, dddr):
    """s' from the plant model with the compiled u equals -eps sw(s) - k s (Eq. 22)."""
    c = SMC(c1=c1, c2=c2, eps=eps, k=k, switching=switching, phi=phi)
    xh, rd = np.array([y, dy, ddy]), np.array([r, dr, ddr, dddr])
    u, _, log = call(smc_step, c.pack(model, 1e-3), rd, xh, n_log=3)
    e1, e2, e3 = r - y, dr - dy, ddr - ddy
    s = c1 * e1 + c2 * e2 + e3  # Eq. 19
    ds = c1 * e2 + c2 * e3 + (dddr - third_derivative(model, xh, u))
    scale = model.a2 * abs(dy) + model.b * abs(u) + abs(dddr) + c1 * abs(e2) + c2 * abs(e3) + 1.0
    assert log[0] == pytest.approx(s, rel=1e-12, abs=1e-9)
    assert ds == pytest.approx(-eps * sw_ref(s, switching, phi) - k * s, abs=1e-10 * scale)
    # the logged split: u_eq makes s' = 0, u_reach is the reaching term / b
    assert log[1] + log[2] == pytest.approx(u, rel=1e-12, abs=1e-15)
    assert log[2] * model.b == pytest.approx(eps * sw_ref(s, switching, phi) + k * s,
                                             rel=1e-9, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(model=models, k1=st.floats(0.0, 2e3), k2=st.floats(0.0, 1e6), k3=st.floats(1.0, 2e3),
       v=st.floats(-1e5, 1e5), y=volts, dy=rates, ddy=accels, r=volts, dr=rates, ddr=accels,
       dddr=jerks)
def test_super_twisting_law_and_integrator(model, k1, k2, k3, v, y, dy, ddy, r, dr, ddr, dddr):
    c = SuperTwistingSMC(c1=900.0, c2=60.0, k1=k1, k2=k2, k3=k3)
    xh, rd = np.array([y, dy, ddy]), np.array([r, dr, ddr, dddr])
    ts = 1e-3
    u, cs, log = call(stsmc_step, c.pack(model, 1e-3), rd, xh, cs=np.array([v]), ts=ts)
    e1, e2, e3 = r - y, dr - dy, ddr - ddy
    s = 900.0 * e1 + 60.0 * e2 + e3
    ds = 900.0 * e2 + 60.0 * e3 + (dddr - third_derivative(model, xh, u))
    scale = model.a2 * abs(dy) + model.b * abs(u) + abs(dddr) + abs(v) + 1e5
    # s' = -k1 |s|^(1/2) sgn(s) - k3 s + v  (Levant 1993; Moreno & Osorio 2012)
    assert ds == pytest.approx(-k1 * sig(s, 0.5) - k3 * s + v, abs=1e-10 * scale)
    # v' = -k2 sgn(s) by forward Euler, frozen only when it would push u further past u0
    dv = -k2 * np.sign(s) * ts
    frozen = (u > model.u0 and dv < 0) or (u < -model.u0 and dv > 0)
    assert cs[0] == pytest.approx(v if frozen else v + dv, rel=1e-12, abs=1e-12)
    assert log[0] == pytest.approx(s, rel=1e-12, abs=1e-9) and log[1] == v


@settings(max_examples=100, deadline=None)
@given(model=models, k=st.floats(0.0, 1e3), eps=st.floats(0.0, 1e6), phi=st.floats(1e-2, 1e3),
       switching=switchings, y=volts, dy=rates, ddy=accels, y2=volts, dy2=rates, ddy2=accels,
       r=volts, dr=rates, ddr=accels, dddr=jerks)
def test_integral_smc_starts_on_its_surface(model, k, eps, phi, switching, y, dy, ddy, y2, dy2,
                                            ddy2, r, dr, ddr, dddr):
    """First call: w = -s0, so s = 0 and s0' = -k s0; second call: w advanced by k s0 ts."""
    c = IntegralSMC(c1=900.0, c2=60.0, k=k, eps=eps, switching=switching, phi=phi)
    cp, ts = c.pack(model, 1e-3), 1e-3
    rd = np.array([r, dr, ddr, dddr])
    cs = c.initial_state(model)
    s0s = []
    for xh in (np.array([y, dy, ddy]), np.array([y2, dy2, ddy2])):
        w = cs[0]
        u, cs, log = call(ismc_step, cp, rd, xh, cs=cs, ts=ts)
        e1, e2, e3 = r - xh[0], dr - xh[1], ddr - xh[2]
        s0 = 900.0 * e1 + 60.0 * e2 + e3
        s = 0.0 if not s0s else s0 + w
        ds0 = 900.0 * e2 + 60.0 * e3 + (dddr - third_derivative(model, xh, u))
        scale = model.a2 * abs(xh[1]) + model.b * abs(u) + abs(dddr) + 1e3
        assert log[0] == pytest.approx(s, abs=1e-9 * (abs(s0) + 1.0))
        assert log[1] == pytest.approx(s0, rel=1e-12, abs=1e-9)
        assert ds0 == pytest.approx(-k * s0 - eps * sw_ref(log[0], switching, phi),
                                    abs=1e-10 * scale + 1e-6 * eps)
        if not s0s:
            assert w == 0.0 and cs[1] == 1.0
            w1 = -s0
            dw = k * s0 * ts
            frozen = (u > model.u0 and dw > 0) or (u < -model.u0 and dw < 0)
            assert cs[0] == pytest.approx(w1 if frozen else w1 + dw, rel=1e-12, abs=1e-9)
        s0s.append(s0)


@settings(max_examples=150, deadline=None)
@given(model=models, lam=st.floats(1.0, 100.0), beta=st.floats(1.0, 1e4), gamma=st.floats(1.05, 1.95),
       eta=st.floats(0.0, 1e6), phi=st.floats(1e-3, 10.0), switching=switchings,
       y=volts, dy=rates, ddy=accels, r=volts, dr=rates, ddr=accels, dddr=jerks)
def test_terminal_smc_law(model, lam, beta, gamma, eta, phi, switching, y, dy, ddy, r, dr, ddr, dddr):
    """sigma'' = -(beta/gamma) sig(sigma')^(2-gamma) - eta sw(s) on the auxiliary double integrator."""
    c = TerminalSMC(lam=lam, beta=beta, gamma=gamma, eta=eta, switching=switching, phi=phi)
    xh, rd = np.array([y, dy, ddy]), np.array([r, dr, ddr, dddr])
    u, _, log = call(tsmc_step, c.pack(model, 1e-3), rd, xh, n_state=0)
    e1, e2, e3 = r - y, dr - dy, ddr - ddy
    sigma, dsigma = lam * e1 + e2, e3 + lam * e2
    s = sigma + sig(dsigma, gamma) / beta  # Feng, Yu & Man (2002)
    ddsigma = (dddr - third_derivative(model, xh, u)) + lam * e3
    scale = model.a2 * abs(dy) + model.b * abs(u) + abs(dddr) + lam * abs(e3) + 1.0
    assert log[0] == pytest.approx(s, rel=1e-9, abs=1e-9) and log[1] == pytest.approx(sigma)
    expected = -(beta / gamma) * sig(dsigma, 2.0 - gamma) - eta * sw_ref(s, switching, phi)
    assert ddsigma == pytest.approx(expected, abs=1e-10 * scale)


def test_pack_uses_the_design_model_not_the_plant():
    """a2, a3, b come from the model given to pack (the nominal design model)."""
    nominal, heavier = SystemParameters(), SystemParameters(mt=40.0)
    xh, rd = np.array([0.1, 2.0, 30.0]), np.array([0.3, 1.0, 5.0, 50.0])
    u_nom = call(smc_step, SMC().pack(nominal, 1e-3), rd, xh, n_log=3)[0]
    u_heavy = call(smc_step, SMC().pack(heavier, 1e-3), rd, xh, n_log=3)[0]
    assert u_nom != u_heavy
    res = simulate_batch(Linear3Plant(heavier), SMC(), Step(final=STEP_M, at=0.0), duration=0.01,
                         model=nominal, log=True)[0]
    assert res.signals["u_eq"][1] * nominal.b == pytest.approx(
        nominal.a2 * KF * res.signals["x_vel"][1] + nominal.a3 * KF * res.signals["x_acc"][1]
        + 900.0 * (-KF * res.signals["x_vel"][1]) + 60.0 * (-KF * res.signals["x_acc"][1]),
        rel=1e-9)


# --------------------------------------------------------------------------- must show
@pytest.mark.parametrize("ts, reach_rel_tol", [(1e-3, None), (1e-4, 0.25), (1e-5, 0.05)])
def test_finite_time_reaching_then_sliding_dynamics(ts, reach_rel_tol):
    """Reaching in finite time, then e1 follows [[0, 1], [-c1, -c2]] from the reaching state.

    Discrete-time band (stated): per sample ``s`` moves by at most ``ts (eps + k |s|)``
    plus the zero-order-hold residue of the hydraulic term, ``a2 ts^2 |y''| / 2``
    (u is held while ``a2 y'`` changes); after the first crossing ``|s_k|`` must stay
    within twice that step, ``2 ts (eps + a2 ts max|y''| / 2)``. Since
    ``e1'' + c2 e1' + c1 e1 = s`` holds exactly, ``e1`` may then deviate from the ideal
    sliding solution by at most ``||h||_1 sup|s(t)|`` (``h`` the impulse response of
    ``1 / (p^2 + c2 p + c1)``), with ``sup|s(t)|`` bounded by the largest sample plus
    one sample increment.
    """
    c, t0 = SMC(), 0.05
    res = simulate(Linear3Plant(), c, Step(final=STEP_M, at=t0), duration=0.3, ts=ts)
    s = res.signals["s"]
    k0 = int(np.argmax(res.t >= t0 - ts / 2))
    s0 = c.c1 * KF * STEP_M
    assert s[k0] == pytest.approx(s0)  # s = c1 e1 right at the step
    assert not np.any(res.signals["clamped"])
    # finite-time reaching: the first crossing of s = 0
    crossed = np.flatnonzero(s[k0:] <= 0.0)
    assert crossed.size, "never reached the surface"
    kr = k0 + int(crossed[0])
    t_reach = res.t[kr] - t0
    t_theory = math.log(1.0 + c.k * s0 / c.eps) / c.k  # s' = -eps - k s from s0 to 0
    assert t_reach < 0.1
    if reach_rel_tol is not None:
        assert t_reach == pytest.approx(t_theory, rel=reach_rel_tol)
    # quasi-sliding band after the crossing
    ypp = KF * res.signals["x_acc"][kr:]
    band = 2.0 * ts * (c.eps + 0.5 * P.a2 * ts * np.max(np.abs(ypp)))
    s_after = s[kr:]
    assert np.max(np.abs(s_after)) <= band
    # sliding dynamics from the state at reaching (python-control)
    e1 = KF * res.e[kr:]
    e2 = -KF * res.signals["x_vel"][kr:]  # r' = 0 after the step
    sliding = control.ss([[0.0, 1.0], [-c.c1, -c.c2]], [[0.0], [0.0]], [[1.0, 0.0]], [[0.0]])
    tt = res.t[kr:] - res.t[kr]
    ideal = control.initial_response(sliding, T=tt, X0=[e1[0], e2[0]]).outputs
    h = control.impulse_response(control.tf([1.0], [1.0, c.c2, c.c1]), T=np.linspace(0, 2.0, 200001))
    h_l1 = np.trapezoid(np.abs(h.outputs), h.time)
    sup_s = np.max(np.abs(s_after)) + np.max(np.abs(np.diff(s_after)))
    dev = np.max(np.abs(e1 - ideal))
    print(f"\nts={ts:g}: reached after {t_reach * 1e3:.2f} ms (continuous law {t_theory * 1e3:.2f} ms);"
          f" max|s| after {np.max(np.abs(s_after)):.3g} (band {band:.3g}, s0 {s0:.0f});"
          f" max|e1 - sliding solution| {dev / KF * 1e3:.4f} mm (bound {h_l1 * sup_s / KF * 1e3:.4f} mm)")
    assert dev <= h_l1 * sup_s
    assert dev <= 0.05 * KF * STEP_M * (ts / 1e-3)  # shrinks with ts: 5 % of the step at 1 ms


@pytest.mark.parametrize("ts", [1e-5, 1e-6])
def test_reaching_law_identity_between_samples(ts):
    """s' + eps sgn(s) + k s ~ 0 on a finely sampled run before s reaches 0 (no saturation).

    s' is the finite difference of the logged s. Its mean over one sample differs from the
    law (exact right after the sample instant) by about ``ts/2 * s''``, i.e. O(ts): the
    relative residual must be below 2 % at ts = 1e-6 s and 20 % at 1e-5 s.
    """
    c, t0 = SMC(), 10 * ts
    res = simulate(Linear3Plant(), c, Step(final=STEP_M, at=t0), duration=0.006 + t0, ts=ts)
    s, clamped = res.signals["s"], res.signals["clamped"]
    k0 = int(np.argmax(res.t >= t0 - ts / 2))
    idx = np.arange(k0, s.size - 1)
    idx = idx[(s[idx] > 0) & (s[idx + 1] > 0) & (clamped[idx] == 0)]  # before reaching
    assert idx.size > 0.9 * (0.006 / ts)
    ds = (s[idx + 1] - s[idx]) / ts
    residual = ds + c.eps * np.sign(s[idx]) + c.k * s[idx]
    rel = np.max(np.abs(residual) / (c.eps + c.k * np.abs(s[idx])))
    print(f"\nts={ts:g}: max |s' + eps sgn(s) + k s| / (eps + k|s|) = {rel:.3g} over {idx.size} samples")
    assert rel < (0.02 if ts <= 1e-6 else 0.2)


def _step_effort(controller):
    res = simulate(Linear3Plant(), controller, Step(final=STEP_M, at=0.5), duration=3.0)
    dt = res.t[1] - res.t[0]
    return res, float(total_variation(res.u)), float(chattering_index(res.u, dt))


def test_chattering_sign_exceeds_boundary_layer_tanh_and_super_twisting():
    base = SMC()
    runs = {
        "sign": SMC(switching="sign"),
        "sat": SMC(switching="sat", phi=base.phi),
        "tanh": SMC(switching="tanh", phi=base.phi),
        "super-twisting": SuperTwistingSMC(c1=base.c1, c2=base.c2),
    }
    table = {}
    print("\n20 mm step, linear3, ts = 1 ms: switching, control TV [V], chattering index, "
          "overshoot [%], settling [s]")
    for name, ctrl in runs.items():
        res, tv, ci = _step_effort(ctrl)
        m = step_metrics(res.t, res.y, final_value=STEP_M, t0=0.5)
        table[name] = (tv, ci)
        print(f"  {name:15s} {tv:9.2f} {ci:10.5f} {m.overshoot_pct:6.2f} {m.settling_time_s:.4f}")
        assert m.settling_time_s is not None and m.settling_time_s < 0.3
    tv_sign, ci_sign = table["sign"]
    for name in ("sat", "tanh", "super-twisting"):
        tv, ci = table[name]
        assert tv_sign > 2.0 * tv, name
        assert ci_sign > 2.0 * ci, name


ALL_DEFAULTS = [SMC(), SMC(switching="sat"), SMC(switching="tanh"), SuperTwistingSMC(),
                IntegralSMC(), IntegralSMC(switching="sign"), TerminalSMC(),
                TerminalSMC(switching="sign")]


@pytest.mark.parametrize("controller", ALL_DEFAULTS, ids=repr)
def test_each_controller_tracks_the_paper_sine(controller):
    res = simulate(Linear3Plant(), controller, SINE, duration=10.0)
    m = sine_metrics(res.t, res.y, amplitude=SINE.amplitude, omega=SINE.omega)
    print(f"\n{controller!r}: attenuation {m.amplitude_attenuation_pct:+.4f} %, "
          f"phase lag {m.phase_lag_deg:+.5f} deg")
    assert abs(m.amplitude_attenuation_pct) <= 1.0
    assert abs(m.phase_lag_deg) <= 1.0
    assert not np.any(res.signals["clamped"])


# the terminal law with plain sign switching is left out: at 1 ms it settles into a
# limit cycle of about 0.3 mm peak to peak (|sigma'|^(1/3) has unbounded gain at 0;
# docs/smc.md); it still tracks the sine above.
@pytest.mark.parametrize("controller", ALL_DEFAULTS[:-1], ids=repr)
def test_defaults_give_a_good_step_within_the_actuator_limit(controller):
    res = simulate(Linear3Plant(), controller, Step(final=STEP_M, at=0.5), duration=3.0)
    m = step_metrics(res.t, res.y, final_value=STEP_M, t0=0.5)
    assert not np.any(res.signals["clamped"])  # |u| < u0 throughout
    assert m.overshoot_pct < 5.0 and m.settling_time_s < 0.4
    assert abs(m.steady_state_error_m) < 1e-6


# --------------------------------------------------------------------------- more behaviour
@pytest.mark.parametrize("ts", [1e-3, 1e-4])
def test_integral_smc_has_no_reaching_phase(ts):
    """From an initial offset and a smooth reference, s = 0 at the first sample and stays small.

    What remains of s is the zero-order-hold residue of the nominal law, O(ts): the stated
    band is half the initial |s0| at 1 ms, scaled with ts.
    """
    c, x0 = IntegralSMC(), np.array([0.005, 0.0, 0.0])
    res = simulate(Linear3Plant(), c, SINE, duration=0.5, ts=ts, x0=x0)
    s, s0 = res.signals["s"], res.signals["s0"]
    s0_start = c.c1 * KF * (0.0 - 0.005) + c.c2 * KF * SINE.amplitude * SINE.omega  # e3(0) = 0
    assert s[0] == 0.0 and s0[0] == pytest.approx(s0_start, rel=1e-9)
    print(f"\nts={ts:g}: ISMC max|s| = {np.max(np.abs(s)):.3g} with |s0(0)| = {abs(s0_start):.3g}")
    assert np.max(np.abs(s)) < 0.5 * abs(s0_start) * (ts / 1e-3)
    # the plain SMC from the same state starts with s = s0 and has to reach
    res_smc = simulate(Linear3Plant(), SMC(), SINE, duration=0.5, ts=ts, x0=x0)
    assert res_smc.signals["s"][0] == pytest.approx(s0_start, rel=1e-9)


def test_super_twisting_command_is_continuous():
    """The sign enters through v' only: after reaching, u moves by far less than eps/b per sample."""
    st_res = simulate(Linear3Plant(), SuperTwistingSMC(), Step(final=STEP_M, at=0.1), duration=1.0)
    sg_res = simulate(Linear3Plant(), SMC(), Step(final=STEP_M, at=0.1), duration=1.0)
    tail = st_res.t > 0.6
    assert np.max(np.abs(np.diff(st_res.u[tail]))) < 0.05 * np.max(np.abs(np.diff(sg_res.u[tail])))


def test_finite_difference_fallback_tracks_a_step():
    """Position-only feedback through estimators.FiniteDifference (no noise) still works."""
    res = simulate(Linear3Plant(), SMC(switching="tanh"), Step(final=STEP_M, at=0.2), duration=2.0,
                   estimator=FiniteDifference())
    m = step_metrics(res.t, res.y, final_value=STEP_M, t0=0.2)
    assert m.settling_time_s is not None and m.settling_time_s < 0.4
    assert abs(m.steady_state_error_m) < 1e-6


def test_batch_of_gain_sets_equals_single_runs():
    """A tuner maps vectors onto the float gain fields and runs them as one batch."""
    ctrls = [SMC(c1=c1, c2=c2, eps=e, k=k) for c1, c2, e, k in
             [(400.0, 40.0, 1e4, 200.0), (900.0, 60.0, 5e4, 300.0), (1600.0, 80.0, 2e4, 400.0)]]
    ref = Step(final=STEP_M, at=0.1)
    batch = simulate_batch(Linear3Plant(), ctrls, ref, duration=0.5)
    for i, c in enumerate(ctrls):
        single = simulate(Linear3Plant(), c, ref, duration=0.5)
        np.testing.assert_array_equal(batch.y[i], single.y)
        np.testing.assert_array_equal(batch.u[i], single.u)
