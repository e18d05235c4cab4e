"""`ehservo identify`: recovery of bench parameters from noisy closed-loop data, identifiability
flags, and the identified file in `simulate` / `tune`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ehservo.cli import main
from ehservo.control import PID
from ehservo.identify import Experiment, dataset_from_result, fit
from ehservo.identify.data import write_dataset
from ehservo.identify.excite import design
from ehservo.identify.experiment import stable_substeps
from ehservo.identify.report import validate
from ehservo.model.bench import BenchParameters, BenchPlant
from ehservo.model.linear import Linear3Plant
from ehservo.sim.daq import Daq
from ehservo.sim.signals import SampledReference
from ehservo.sim.simulation import simulate

FREE = ["beta_e", "mt", "Ksv", "Bp", "coulomb_force"]
PID_RIG = PID(kp=4.0, ki=0.5)


def _reference(kind, duration, band, amp=0.012):
    sig = design(kind, amplitude=amp, band=band, duration=duration)
    return SampledReference(sig.t, sig.values)


def _rig(rng):
    """Table 1 / bench defaults, each free parameter 10-40 % off (random sign)."""
    f = {n: 1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.4) for n in FREE}
    nominal = BenchPlant()
    params = nominal.params.replace(beta_e=7e8 * f["beta_e"], mt=25.0 * f["mt"], Ksv=0.00579 * f["Ksv"],
                                    Bp=400.0 * f["Bp"])
    bench = BenchParameters(coulomb_force=100.0 * f["coulomb_force"], static_force=130.0 * f["coulomb_force"])
    return BenchPlant(params, bench)


def _true(plant, name):
    return getattr(plant.params, name) if name in plant.params.to_dict() else getattr(plant.bench, name)


def _record(rig, ref, duration, seed):
    """What the rig logs: bench DAQ noise and 12-bit ADC on y, pressure sensors 5 kPa rms, 12 bit."""
    nominal = BenchPlant()
    res = simulate(rig, PID_RIG, ref, duration=duration, model=nominal.params, rng=seed,
                   substeps=stable_substeps(Experiment(rig), [rig], 1e-3))
    return dataset_from_result(res, pressure_noise=5e3, pressure_bits=12, rng=seed)


def test_recovers_five_bench_parameters_from_noisy_closed_loop_data():
    rng = np.random.default_rng(2024)
    est_ref = _reference("multisine", 3.0, (0.3, 8.0))
    val_ref = _reference("chirp", 3.0, (0.2, 5.0), amp=0.01)
    inside = {n: 0 for n in FREE}
    draws = 3
    for draw in range(draws):
        rig = _rig(rng)
        data = _record(rig, est_ref, 3.0, seed=draw)
        result = fit(data, Experiment(plant=BenchPlant(), controller=PID_RIG), FREE, rng=draw)
        for name in FREE:
            true, est = _true(rig, name), result.estimate[name]
            tol = 0.05 if name in ("beta_e", "mt", "Ksv") else 0.20
            assert abs(est / true - 1.0) < tol, (draw, name, est, true)
            inside[name] += int(result.ci_low[name] <= true <= result.ci_high[name])
        val = validate(result, _record(rig, val_ref, 3.0, seed=100 + draw))
        assert val["y"] > 90.0, (draw, val)
        assert result.fit_percent["y"] > 90.0
        assert result.nsim > 0 and 0 < result.sim_time <= result.wall_time
    for name in FREE:
        assert inside[name] >= 2, (name, inside)  # inside its 95 % interval in most draws


def test_open_loop_linear_fit_and_the_beta_vt_combination_is_flagged():
    true = Linear3Plant(Linear3Plant().params.replace(mt=30.0, Ksv=0.0065))
    sig = design("prbs", amplitude=0.5, band=(2.0, 250.0), duration=1.0, column="u")
    from ehservo.control.openloop import OpenLoop

    u = np.concatenate([np.zeros(200), sig.values])  # at rest for 0.2 s, as a rig record starts
    t = np.arange(u.size) * 1e-3
    res = simulate(true, OpenLoop(u=tuple(u)), SampledReference(t, 0 * t), duration=float(t[-1]),
                   daq=Daq(noise_rms=2e-4), rng=3)
    data = dataset_from_result(res)
    assert data.y_column == "y_meas"
    # Kv = Ka Ksv Kf / Ap from the mean velocity, omega_h from the ringing of the lightly damped
    # resonance; xi_h = 0.015 makes the minimum in mt a narrow well (+/- 1.5 kg) in a plateau,
    # which the Grey Wolf start finds in a box of 20..40 kg
    ok = fit(data, Experiment(plant=Linear3Plant(), daq=Daq(noise_rms=2e-4)), ["Ksv", "mt"], rng=1,
             bounds={"mt": (20.0, 40.0)})
    for name, true_value in (("Ksv", 0.0065), ("mt", 30.0)):
        assert ok.estimate[name] == pytest.approx(true_value, rel=2e-3)
        assert ok.ci_low[name] < true_value < ok.ci_high[name]
    assert not ok.unidentifiable and ok.fit_percent["y"] > 95.0
    start = Linear3Plant(Linear3Plant().params.replace(Ksv=0.0065))
    flat = fit(data, Experiment(plant=start, daq=Daq(noise_rms=2e-4)), ["beta_e", "Vt"], rng=1)
    # omega_h^2 = 4 beta_e Ap^2 / (mt Vt), and xi_h too, see beta_e / Vt only: with mt held at 25 kg
    # the fit finds the ratio that matches the rig's 30 kg
    assert flat.estimate["beta_e"] / flat.estimate["Vt"] == pytest.approx(7e8 / 2e-4 * 25.0 / 30.0, rel=1e-2)


def test_identified_file_runs_in_simulate_and_tune(tmp_path, capsys):
    rig = BenchPlant(BenchPlant().params.replace(beta_e=8e8, mt=20.0, Ksv=0.0062, Bp=500.0),
                     BenchParameters(coulomb_force=120.0, static_force=156.0))
    ref = _reference("multisine", 2.0, (0.3, 8.0))
    data = dataset_from_result(simulate(rig, PID_RIG, ref, duration=2.0, model=BenchPlant().params, rng=1))
    est = write_dataset(data, tmp_path / "est.csv")
    out = tmp_path / "fit"
    base = ["identify", "--data", str(est), "--plant", "bench", "--free", "beta_e,mt,Ksv,coulomb_force",
            "--bounds", "mt=10..60kg", "--controller", "pid", "--gains", "kp=4,ki=0.5",
            "--agents", "6", "--iterations", "3", "--max-evals", "15", "--quiet", "--out", str(out)]
    with pytest.raises(SystemExit) as code:
        main(base)
    assert code.value.code == 0, capsys.readouterr().err
    fitted = json.loads((out / "fit.json").read_text())
    assert set(fitted["parameters"]) == {"beta_e", "mt", "Ksv", "coulomb_force"}
    assert fitted["parameters"]["Ksv"]["estimate"] == pytest.approx(0.0062, rel=0.02)
    assert (out / "fit.png").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.csv", "fit"]  # no partial folder left
    params = str(out / "identified.toml")
    for argv in (["simulate", "--plant", "bench", "--params", params, "--duration", "1.5s",
                  "--out", str(tmp_path / "sim")],
                 ["tune", "--controller", "pid", "--plant", "bench", "--params", params, "--agents", "2",
                  "--iterations", "1", "--duration", "1.5s", "--quiet", "--out", str(tmp_path / "tune")]):
        with pytest.raises(SystemExit) as code:
            main(argv)
        assert code.value.code == 0, capsys.readouterr().err
    # a folder identify did not write is never replaced
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit) as code:
        main(base[:-1] + [str(tmp_path / "other")])
    assert code.value.code == 2 and "was not written by ehservo identify" in capsys.readouterr().err
    with pytest.raises(SystemExit) as code:  # its own folder is replaced
        main(base)
    assert code.value.code == 0 and (out / "fit.json").exists()


def test_calibrate_to_metric_targets_recovers_a_valve_gain():
    from ehservo.analysis.metrics import step_metrics
    from ehservo.identify.calibrate import MetricRun, calibrate
    from ehservo.sim.signals import Step

    ref = Step(0.02, at=0.1)

    def metrics(res):
        return {"rise_time_s": step_metrics(res.t, res.y, final_value=0.02, t0=0.1).rise_time_s}

    true = Linear3Plant(Linear3Plant().params.replace(Ksv=0.0075))
    target = metrics(simulate(true, PID(kp=5.0), ref, duration=1.5))["rise_time_s"]
    run = MetricRun(name="step", controller=PID(kp=5.0), reference=ref, duration=1.5, metrics=metrics,
                    targets={"rise_time_s": target}, scales={"rise_time_s": 1e-3})
    res = calibrate(Linear3Plant(), [run], ["Ksv"], bounds={"Ksv": (0.003, 0.012)}, n_agents=6, n_iter=5)
    # the rise time of this loop is ~2.2 / (Kv kp), Kv = Ka Ksv Kf / Ap: one Ksv per rise time
    assert res.estimate["Ksv"] == pytest.approx(0.0075, rel=0.02)
    assert res.table[0]["value"] == pytest.approx(target, abs=2e-3)
    assert res.start_table[0]["value"] > target + 0.05  # Table 1's valve is slower
