"""The actuator-path stage (ehservo.sim.actuator): dead-band inverse and integral action.

Checked against hand formulas (the dead zone, its inverse's residual), a plain-Python loop
(``sim/reference_loop``), and closed forms of steady-state errors (final-value theorem of
the linear models, the dead-band rest condition).
"""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.control import PID
from ehservo.model.bench import BenchPlant
from ehservo.model.bench_parameters import BenchParameters
from ehservo.model.linear import Linear3Plant, Linear5Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.actuator import Actuator, deadband_inverse, lap_voltage
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import FullState
from ehservo.sim.reference_loop import simulate_python
from ehservo.sim.signals import SampledReference, Sine, Step
from ehservo.sim.simulation import simulate

P = SystemParameters()


def dead_zone(v: float, half_width: float) -> float:
    """An overlapped valve's effective command: nothing inside +/-half_width (hand formula)."""
    return math.copysign(max(abs(v) - half_width, 0.0), v)


# --------------------------------------------------------------------------- the static map
@settings(max_examples=200, deadline=None)
@given(u=st.floats(-12.0, 12.0), u_lap=st.floats(1e-3, 2.0), frac=st.floats(1e-3, 1.0))
def test_inverse_cancels_the_dead_zone_outside_its_band(u, u_lap, frac):
    band = frac * u_lap
    out = deadband_inverse(u, u_lap, band)
    assert deadband_inverse(-u, u_lap, band) == -out  # odd
    assert abs(out) >= abs(u)  # it only ever pushes outwards
    through = dead_zone(out, u_lap)
    if abs(u) >= band:  # exact inverse: the dead zone after it is the identity
        assert through == pytest.approx(u, rel=1e-12, abs=1e-12)
    else:  # a residual dead zone of half width band u_lap / (band + u_lap) is left
        residual = band * u_lap / (band + u_lap)
        expected = 0.0 if abs(u) <= residual else (abs(u) - residual) * (1 + u_lap / band) * math.copysign(1, u)
        assert through == pytest.approx(expected, rel=1e-9, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(a=st.floats(-5.0, 5.0), b=st.floats(-5.0, 5.0), u_lap=st.floats(1e-3, 1.0))
def test_inverse_is_monotone(a, b, u_lap):
    lo, hi = sorted((a, b))
    assert deadband_inverse(lo, u_lap, 0.1 * u_lap) <= deadband_inverse(hi, u_lap, 0.1 * u_lap)


def test_lap_voltage_is_the_fraction_of_the_rated_command():
    # Table 1: rated opening at Ka u0 = 0.04 A, i.e. 10 V; a 1 % lap is 0.1 V
    assert lap_voltage(0.01, 0.04, P.Ka) == pytest.approx(0.01 * P.u0)
    with pytest.raises(ValueError, match="Ka"):
        lap_voltage(0.01, 0.04, 0.0)


def test_actuator_validation_and_round_trip():
    stage = Actuator(deadband=0.1, band=0.02, ki=3.0, integral_limit=1.5)
    assert Actuator.from_dict(json.loads(json.dumps(stage.to_dict()))) == stage
    for bad, fragment in (({"deadband": -0.1}, "deadband"), ({"ki": -1.0}, "ki"),
                          ({"band": 0.0}, "band"), ({"integral_limit": -1.0}, "integral_limit"),
                          ({"ki": math.nan}, "ki")):
        with pytest.raises(ValueError, match=fragment):
            Actuator(**bad)
    with pytest.raises(ValueError, match="unknown"):
        Actuator.from_dict({"gain": 1.0})


# --------------------------------------------------------------------------- in the loop
def test_off_stage_changes_nothing():
    plant, ref = BenchPlant(), Sine(amplitude=0.02, omega=0.4 * math.pi)
    base = simulate(plant, PID(kp=5.0), ref, duration=1.0)
    off = simulate(plant, PID(kp=5.0), ref, duration=1.0, actuator=Actuator())
    np.testing.assert_array_equal(base.y, off.y)
    np.testing.assert_array_equal(base.u, off.u)
    assert "actuator" not in base.config and "actuator" not in off.config


def test_the_loop_applies_the_map_then_the_limit():
    """u_k = clip(inverse(kp Kf e_k), +/-u0): the map by hand on the logged error; the limit
    acts after the inverse (the command never exceeds u0)."""
    kp, u_lap = 2.0, 0.1
    stage = Actuator(deadband=u_lap)
    res = simulate(Linear3Plant(P), PID(kp=kp), Step(final=0.2, at=0.01), duration=0.5,
                   estimator=FullState(), actuator=stage)
    u_ctrl = kp * P.Kf * (res.r - res.y)
    band = 0.1 * u_lap
    hand = np.clip(u_ctrl + u_lap * np.clip(u_ctrl / band, -1, 1), -P.u0, P.u0)
    np.testing.assert_allclose(res.u, hand, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(res.u)) == P.u0  # a 200 mm step saturates ...
    assert res.signals["clamped"].any()
    big = u_ctrl > P.u0 - u_lap  # ... and inside the last u_lap below u0 the inverse is clipped too
    assert np.all(res.u[big] == P.u0)


@settings(max_examples=10, deadline=None)
@given(kp=st.floats(0.5, 10.0), ki=st.floats(0.5, 30.0), u_lap=st.floats(0.0, 0.5),
       limit=st.sampled_from([None, 0.3, 2.0]), delay=st.integers(0, 2), bits=st.sampled_from([0, 12]),
       noise=st.floats(0.0, 3e-3), order=st.sampled_from([3, 5]), step=st.booleans())
def test_compiled_stage_equals_plain_python(kp, ki, u_lap, limit, delay, bits, noise, order, step):
    plant = Linear3Plant(P) if order == 3 else Linear5Plant(P)
    stage = Actuator(deadband=u_lap, ki=ki, integral_limit=limit)
    daq = Daq(delay_samples=delay, noise_rms=noise, adc_bits=bits, dac_bits=bits)
    ref = Step(0.05, at=0.01) if step else Sine(amplitude=0.03, omega=6.0)
    rng = np.random.default_rng(3)
    res = simulate(plant, PID(kp=kp), ref, duration=0.5, daq=daq, rng=np.random.default_rng(3),
                   estimator=FullState(), actuator=stage)
    py = simulate_python(plant, PID(kp=kp), ref.evaluate(res.t), ts=1e-3, daq=daq, actuator=stage,
                         noise=rng.standard_normal(res.t.size) if noise > 0 else None)
    np.testing.assert_allclose(res.y, py["y"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.u, py["u"], rtol=1e-9, atol=1e-11)
    np.testing.assert_array_equal(res.signals["clamped"], py["clamped"])


# --------------------------------------------------------------------------- integral action
def _ramp(speed: float, duration: float) -> SampledReference:
    t = np.linspace(0.0, duration, 41)
    return SampledReference(t, speed * t)


def test_integral_action_removes_the_ramp_error_of_a_type_one_loop():
    """linear3 under P control is type 1: a ramp r = v t leaves e_ss = v / (kp Kv) (final-value
    theorem; Kv = Ka Ksv Kf / Ap, u = kp Kf e); the integrator makes it type 2: e_ss -> 0."""
    kp, v, duration = 2.0, 0.01, 10.0  # PI poles s^2 + kp Kv s + ki Kv: decay e^(-1.16 t)
    ref = _ramp(v, duration)
    plain = simulate(Linear3Plant(P), PID(kp=kp), ref, duration=duration, estimator=FullState())
    e_p = plain.r[-1] - plain.y[-1]
    assert e_p == pytest.approx(v / (kp * P.Kv), rel=1e-3)
    with_i = simulate(Linear3Plant(P), PID(kp=kp), ref, duration=duration, estimator=FullState(),
                      actuator=Actuator(ki=4.0))
    assert abs(with_i.r[-1] - with_i.y[-1]) < 1e-3 * e_p


def test_integral_action_removes_the_constant_load_error_on_the_bench():
    """The bench with its nonlinear effects off is linear5 with a load input: under P control a
    constant load F rests where the valve flow feeds the flow-pressure loss, Ksv Ka kp Kf e = Kce F / Ap,
    so e_ss = Kce F / (Ap Ksv Ka kp Kf) (closed form); with the integrator e_ss -> 0."""
    kp, force = 2.0, 2000.0
    plant = BenchPlant(P, bench=BenchParameters.linear())
    run = dict(duration=10.0, estimator=FullState(), daq=Daq(), load=force)  # PI decay e^(-1.16 t)
    plain = simulate(plant, PID(kp=kp), Step(0.01, at=0.1), **run)
    e_closed = P.Kce * force / (P.Ap * P.Ksv * P.Ka * kp * P.Kf)
    e_p = plain.r[-1] - plain.y[-1]
    assert abs(e_p) == pytest.approx(e_closed, rel=0.02)
    with_i = simulate(plant, PID(kp=kp), Step(0.01, at=0.1), **run, actuator=Actuator(ki=5.0))
    assert abs(with_i.r[-1] - with_i.y[-1]) < 0.01 * abs(e_p)


def test_anti_windup_clamp_bounds_the_integral_term():
    """A slow loop towards a far target: the error stays large; the integral term stays
    within its clamp, so the command is the P part plus at most the clamp."""
    kp, limit = 0.05, 0.5
    plant = BenchPlant(P)
    res = simulate(plant, PID(kp=kp), Step(0.15, at=0.01), duration=2.0, estimator=FullState(), daq=Daq(),
                   actuator=Actuator(ki=50.0, integral_limit=limit))
    p_part = kp * P.Kf * (res.r - res.y)
    assert np.all(res.u - p_part <= limit + 1e-9)
    assert res.u[-1] - p_part[-1] == pytest.approx(limit, rel=1e-6)  # wound up to the clamp, no further


# --------------------------------------------------------------------------- an overlapped valve
LAP = 0.02  # 2 % of the rated opening: u_lap = 0.2 V on Table 1


def _lapped(**changes) -> BenchPlant:
    # friction off: the rest condition is then the dead band's alone (no stiction band)
    return BenchPlant(P, bench=BenchParameters(spool_lap=LAP, friction=False, **changes))


def test_p_control_rests_at_the_dead_band_edge_and_the_inverse_removes_it():
    """Under P control the valve passes no flow once |kp Kf e| < u_lap: the position creeps to
    e_ss = u_lap / (kp Kf) (the flow ~ kp Kf e - u_lap, first order). The inverse with the same
    lap leaves only its residual dead zone, e_ss = band u_lap / (band + u_lap) / (kp Kf)."""
    kp = 1.0
    plant = _lapped()
    u_lap = lap_voltage(LAP, plant.bench.rated_current, P.Ka)
    run = dict(duration=12.0, estimator=FullState(), daq=Daq())
    plain = simulate(plant, PID(kp=kp), Step(0.02, at=0.1), **run)
    e_plain = plain.r[-1] - plain.y[-1]
    assert e_plain == pytest.approx(u_lap / (kp * P.Kf), rel=0.02)
    stage = Actuator(deadband=u_lap)
    inv = simulate(plant, PID(kp=kp), Step(0.02, at=0.1), **run, actuator=stage)
    band = stage.band_used
    e_inv = inv.r[-1] - inv.y[-1]
    assert e_inv == pytest.approx(band * u_lap / (band + u_lap) / (kp * P.Kf), rel=0.05)
    assert e_inv < 0.1 * e_plain


def _steady_error(controller: str, stage, duration: float = 4.0) -> float:
    """Mean |e| over the last second of a 20 mm step on the 2 %-lapped bench (its own DAQ and
    observer), with the shipped gains."""
    from ehservo.control import make_controller
    from ehservo.study.scenarios import load_tuned

    ctrl = make_controller(controller, load_tuned()[controller].gains)
    res = simulate(_lapped(), ctrl, Step(0.02, at=0.1), duration=duration, actuator=stage)
    return float(np.mean(np.abs(res.e[res.t > duration - 1.0])))


def test_the_inverse_and_the_integral_remove_most_of_the_dsvscs_dead_band_error():
    """The stage is generic: the DSVSC's soft law rests inside the dead band (the issue's
    steady error); the inverse removes most of it, integral action nearly all."""
    u_lap = lap_voltage(LAP, BenchParameters().rated_current, P.Ka)
    plain = _steady_error("dsvsc", None)
    assert plain > 0.3e-3  # the 2 % lap leaves tenths of a millimetre
    assert _steady_error("dsvsc", Actuator(deadband=u_lap)) < 0.5 * plain
    assert _steady_error("dsvsc", Actuator(ki=20.0)) < 0.05 * plain


def test_the_stage_leaves_the_smc_within_one_sensor_step():
    """The SMC's switching term already crosses the dead band (its command chatters by more
    than 2 u_lap), so its error is below one ADC step (2.44 mV / Kf = 49 um) without the stage,
    and stays there with either part of it."""
    u_lap = lap_voltage(LAP, BenchParameters().rated_current, P.Ka)
    step = Daq.bench().adc_range * 2 / 2 ** Daq.bench().adc_bits / P.Kf
    for stage in (None, Actuator(deadband=u_lap), Actuator(ki=20.0)):
        assert _steady_error("smc", stage) < step


def test_cli_auto_takes_the_benchs_lap_and_run_json_repeats_it(tmp_path, capsys):
    from ehservo.cli import main

    params = tmp_path / "p.toml"
    params.write_text(f"[bench]\nspool_lap = {LAP}\n")

    def cli(*args):
        with pytest.raises(SystemExit) as exc:
            main(list(args))
        out, err = capsys.readouterr()
        return exc.value.code, err

    code, err = cli("simulate", "--params", str(params), "--controller", "pid", "--gains", "kp=2",
                    "--deadband-inverse", "auto,band=30mV", "--integral", "ki=1,limit=0.5V", "--duration", "1",
                    "--out", str(tmp_path / "a"))
    assert code in (0, None), err
    run = json.loads((tmp_path / "a" / "run.json").read_text())
    assert run["actuator"] == {"deadband": pytest.approx(LAP * 0.04 / P.Ka), "band": pytest.approx(0.03),
                               "ki": 1.0, "integral_limit": 0.5}
    code, err = cli("simulate", "--config", str(tmp_path / "a" / "run.json"), "--out", str(tmp_path / "b"))
    assert code in (0, None), err
    a = (tmp_path / "a" / "timeseries.csv").read_text()
    assert a == (tmp_path / "b" / "timeseries.csv").read_text()
    code, err = cli("simulate", "--deadband-inverse", "auto", "--plant", "bench", "--out", str(tmp_path / "c"))
    assert code == 2 and "spool_lap is 0" in err and err.count("\n") == 1
    code, err = cli("simulate", "--deadband-inverse", "-1%", "--out", str(tmp_path / "c"))
    assert code == 2 and "(0, 1)" in err
    code, err = cli("simulate", "--integral", "kp=1", "--out", str(tmp_path / "c"))
    assert code == 2 and "unknown item" in err
    assert not (tmp_path / "c").exists()
