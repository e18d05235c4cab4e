"""How the model reproduces a record, pinned (issue 25, mutation testing): ``identify/experiment.py``.

``fit_percent`` by hand (MATLAB's ``compare``), the DAQ of the simulation and the position
noise by hand, the RK4 sub-steps from the bench's own stiffness, and ``simulate_experiment``:
open loop against python-control's ZOH response with the least-squares offset computed here,
closed loop against ``simulate`` called directly with the start position taken by hand from
the leading samples at rest. Records of 0.1-0.2 s on the linear plant.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

import ehservo.identify.experiment as ex
from ehservo.control import PID
from ehservo.identify.data import dataset_from_arrays
from ehservo.model.bench import RK4_LIMIT, BenchPlant
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.sim.daq import Daq
from ehservo.sim.signals import SampledReference
from ehservo.sim.simulation import simulate_batch


def test_fit_percent_by_hand():
    y, yhat = [0.0, 2.0, 4.0, 2.0], [1.0, 2.0, 3.0, 2.0]  # ||y - yhat|| = sqrt 2, ||y - 2|| = sqrt 8
    assert ex.fit_percent(y, yhat) == pytest.approx(50.0, rel=1e-15)
    assert ex.fit_percent(np.array(y), np.array(y)) == 100.0
    assert ex.fit_percent(y, [0.0, 2.0, 4.0, math.inf]) == -math.inf
    assert math.isnan(ex.fit_percent([3.0, 3.0, 3.0], [1.0, 2.0, 3.0]))
    assert ex.fit_percent(y, [2.0] * 4) == 0.0


def test_the_daq_of_the_simulation_and_the_position_noise():
    plant = Linear3Plant()
    rig = Daq(delay_samples=2, noise_rms=0.01, adc_bits=12, adc_range=5.0)
    e = ex.Experiment(plant, daq=rig)
    assert e.rig_daq() is rig and e.noiseless_daq() == Daq(delay_samples=2)
    q = 2.0 * 5.0 / 4096.0
    assert e.position_noise() == pytest.approx(math.sqrt(0.01**2 + q * q / 12.0) / plant.params.Kf, rel=1e-15)
    assert ex.Experiment(plant, daq=Daq(noise_rms=0.02)).position_noise() == pytest.approx(0.02 / 50.0, rel=1e-15)
    assert ex.Experiment(plant).rig_daq() == Daq()  # the linear plant's default: ideal
    assert ex.Experiment(BenchPlant()).rig_daq() == Daq.bench()
    assert not ex.Experiment(plant).closed_loop and ex.Experiment(plant, controller=PID()).closed_loop
    e = ex.Experiment(plant)
    assert (e.controller, e.estimator, e.daq, e.model, e.substeps) == (None, None, None, None, None)


def test_rk4_substeps_from_the_stiffest_member():
    assert ex.rk4_substeps([Linear3Plant()], 1e-3) is None
    nominal = BenchPlant()
    stiff = BenchPlant(nominal.params.replace(beta_e=7e10))
    for plants in ([nominal], [nominal, stiff], [stiff, nominal]):
        lam = max(p.stiffness(1, 1.0)["h_lambda_max"] for p in plants)
        want = max(10, int(math.ceil(1.1 * lam * 1e-3 / RK4_LIMIT)))
        assert ex.rk4_substeps(plants, 1e-3) == want
    assert ex.rk4_substeps([nominal, stiff], 1e-3) > 10  # the stiff member needs more than the default
    assert ex.rk4_substeps([nominal], 1e-3) == 10
    assert ex.stable_substeps(ex.Experiment(nominal, substeps=3), [stiff], 1e-3) == 3
    assert ex.stable_substeps(ex.Experiment(nominal), [stiff], 1e-3) == ex.rk4_substeps([stiff], 1e-3)


def _open_record():
    t = np.arange(101) * 1e-3
    u = np.sin(2 * np.pi * 20 * t)
    y = 0.004 + 0.001 * np.cos(2 * np.pi * 7 * t)  # the measurement: anything
    return dataset_from_arrays({"t": t, "u": u, "y": y}, source="open.csv")


def test_open_loop_is_the_zoh_response_plus_the_best_offset():
    plant = Linear3Plant(SystemParameters())
    data = _open_record()
    out, failed = ex.simulate_experiment(ex.Experiment(plant), data, [plant, Linear3Plant(SystemParameters(mt=40.0))])
    assert failed.tolist() == [False, False] and out["y"].shape == (2, 101)
    for row, p in zip(out["y"], (SystemParameters(), SystemParameters(mt=40.0))):
        dsys = control.c2d(Linear3Plant(p).to_control("position"), 1e-3, method="zoh")
        ref = np.squeeze(control.forced_response(dsys, T=data.t, U=data.u).outputs)
        ref = ref + np.mean(data.y - ref)  # the offset that best matches the data
        np.testing.assert_allclose(row, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    # no reference is needed open loop; closed loop needs one
    with pytest.raises(ValueError) as info:
        ex.simulate_experiment(ex.Experiment(plant, controller=PID()), data, [plant])
    assert str(info.value) == "open.csv: closed-loop data needs the reference column r"


def _closed_record(n0=12, y_rest=0.003):
    t = np.arange(201) * 1e-3
    r = np.where(np.arange(201) < n0, y_rest, y_rest + 0.002)
    y = np.full(201, y_rest) + 1e-5 * np.sin(np.arange(201))  # a noisy measurement at rest
    return dataset_from_arrays({"t": t, "u": np.zeros(201), "y": y, "r": r}, source="closed.csv")


def _run(plant, pid, data, y0, model=None, **kw):
    """The closed loop run directly (one plant, the record's reference and grid)."""
    batch = simulate_batch([plant], pid, SampledReference(data.t, data.r), duration=0.2, ts=1e-3,
                           x0=plant.initial_state(y0)[None, :], model=model or plant.params, log=True, **kw)
    return batch.y[0], batch.runs[0].signals


def test_closed_loop_starts_at_the_mean_of_the_samples_at_rest():
    plant = Linear3Plant()
    pid = PID(kp=4.0)
    for n0 in (12, 25):  # the reference moves at sample n0 (at most the first 20 count)
        data = _closed_record(n0)
        out, failed = ex.simulate_experiment(ex.Experiment(plant, controller=pid), data, [plant],
                                             channels=("y", "x_vel"))
        y0 = float(np.mean(data.y[:min(n0, 20)]))
        y_run, signals = _run(plant, pid, data, y0, daq=Daq())
        np.testing.assert_array_equal(out["y"][0], y_run)
        np.testing.assert_array_equal(out["x_vel"][0], signals["x_vel"])
        assert failed.tolist() == [False]
    # a start beyond the stroke is clipped to it
    data = _closed_record(12, y_rest=0.0999)
    data = dataset_from_arrays({"t": data.t, "u": data.u, "y": data.y + 0.0052, "r": data.r}, stroke=0.11)
    out, _ = ex.simulate_experiment(ex.Experiment(plant, controller=pid), data, [plant])
    y_run, _ = _run(plant, pid, data, plant.params.stroke, daq=Daq())
    np.testing.assert_array_equal(out["y"][0], y_run)


def test_a_noisy_simulation_measures_with_the_rig_daq():
    plant = Linear3Plant()
    pid = PID(kp=4.0)
    rig = Daq(noise_rms=0.01, delay_samples=1)
    data = _closed_record(12)
    e = ex.Experiment(plant, controller=pid, daq=rig)
    out, _ = ex.simulate_experiment(e, data, [plant], noisy=True, rng=4)
    y0 = float(np.mean(data.y[:12]))
    _, signals = _run(plant, pid, data, y0, daq=rig, rng=4)
    np.testing.assert_array_equal(out["y"][0], signals["y_meas"])
    quiet, _ = ex.simulate_experiment(e, data, [plant])  # the rig's delay, no noise: the true position
    y_run, _ = _run(plant, pid, data, y0, daq=Daq(delay_samples=1))
    np.testing.assert_array_equal(quiet["y"][0], y_run)


def _with_r(r, **extra):
    y = np.full(201, 0.003) + 1e-5 * np.sin(np.arange(201))
    return dataset_from_arrays({"t": np.arange(201) * 1e-3, "u": np.zeros(201), "y": y, "r": r, **extra},
                               source="closed.csv")


def test_the_samples_at_rest_by_the_reference_threshold_of_one_micrometre():
    plant, pid = Linear3Plant(), PID(kp=4.0)
    base = np.r_[np.zeros(15), np.full(186, 0.002)]
    cases = []
    r = base.copy()
    r[1:15] = 1e-6  # exactly 1 um: not a move; the move is at 15 (beyond 20: capped at 20 otherwise)
    cases.append((r, 15))
    r = base.copy()
    r[3:15] = 1.5e-6  # more than 1 um: a move at 3
    cases.append((r, 3))
    r = base.copy()
    r[1], r[2:15] = 0.6e-6, 1.5e-6  # relative to the first sample: a move at 2
    cases.append((r, 2))
    cases.append((np.r_[0.0, np.full(200, 0.002)], 1))  # a move at the first step: one sample
    for r, n0 in cases:
        data = _with_r(r)
        out, _ = ex.simulate_experiment(ex.Experiment(plant, controller=pid), data, [plant])
        y_run, _ = _run(plant, pid, data, float(np.mean(data.y[:n0])), daq=Daq())
        np.testing.assert_array_equal(out["y"][0], y_run)


def test_the_load_and_the_design_model_reach_the_simulation():
    plant, pid = Linear3Plant(), PID(kp=4.0)
    r = np.r_[np.zeros(10), np.full(191, 0.002)]
    y0 = float(np.mean(_with_r(r).y[:10]))
    # the SMC is designed on the model (a2, a3, b), not on the plant
    from ehservo.control import SMC

    heavy = SystemParameters(mt=60.0)
    data = _with_r(r)
    out, _ = ex.simulate_experiment(ex.Experiment(plant, controller=SMC(), model=heavy), data, [plant])
    y_heavy = _run(plant, SMC(), data, y0, model=heavy, daq=Daq())[0]
    np.testing.assert_array_equal(out["y"][0], y_heavy)
    assert not np.array_equal(y_heavy, _run(plant, SMC(), data, y0, daq=Daq())[0])
    # the logged load force drives the bench (the linear plant has no load input)
    bench = BenchPlant()
    load = np.linspace(0.0, 3000.0, 201)
    data = _with_r(r, F_L=load)
    out, _ = ex.simulate_experiment(ex.Experiment(bench, controller=pid), data, [bench])
    quiet = Daq(delay_samples=Daq.bench().delay_samples)
    y_run, _ = _run(bench, pid, data, y0, daq=quiet, substeps=10, load=lambda t: np.interp(t, data.t, load))
    np.testing.assert_array_equal(out["y"][0], y_run)
    y_free, _ = _run(bench, pid, data, y0, daq=quiet, substeps=10)
    assert np.max(np.abs(y_run - y_free)) > 1e-7  # the load moves the piston


def test_an_experiment_is_frozen_and_noise_is_seeded_with_zero():
    from dataclasses import FrozenInstanceError

    plant, pid = Linear3Plant(), PID(kp=4.0)
    e = ex.Experiment(plant, controller=pid, daq=Daq(noise_rms=0.01))
    with pytest.raises(FrozenInstanceError):
        e.substeps = 3
    data = _closed_record(12)
    a, _ = ex.simulate_experiment(e, data, [plant], noisy=True)
    b, _ = ex.simulate_experiment(e, data, [plant], noisy=True, rng=0)
    c, _ = ex.simulate_experiment(e, data, [plant], noisy=True, rng=1)
    np.testing.assert_array_equal(a["y"], b["y"])
    assert not np.array_equal(a["y"], c["y"])


def test_open_loop_on_the_bench_starts_at_the_first_sample():
    """Open loop the start position is the first sample (the offset is then fitted; on the bench the
    start also sets the chamber volumes)."""
    from ehservo.control.openloop import OpenLoop
    from ehservo.sim.signals import Step

    bench = BenchPlant()
    data = _open_record()
    assert data.y[0] != data.y[1]
    out, _ = ex.simulate_experiment(ex.Experiment(bench), data, [bench])
    batch = simulate_batch([bench], OpenLoop(u=tuple(data.u)), Step(0.0), duration=0.1, ts=1e-3, substeps=10,
                           daq=Daq(delay_samples=Daq.bench().delay_samples), model=bench.params,
                           x0=bench.initial_state(float(data.y[0]))[None, :])
    y = batch.y[0]
    np.testing.assert_array_equal(out["y"][0], y + np.mean(data.y - y))
