"""The rig closed-loop harness (tests/righarness.py) against the rig's own loop.

``righarness.run_on_rig`` drives the rig (tests/rigplant.py) with ehservo's compiled
controller and state-source kernels, DAQ and actuator stage. With ehservo's ``pid``
(kp 4, ki 0.5), the ``fd`` estimator and the rig's DAQ it must reproduce
``rigplant.simulate_rig``, whose PI, converters and delay are written independently
in plain Python: the same rig equations, the same noise draw, so the same samples.
The full hand-off check (identify -> tune SMC and DSVSC -> rig vs prediction vs
robustness) is ``python benchmarks/bench_identify_rig.py --mode handoff``
(minutes; results in docs/identify.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import righarness  # noqa: E402
import rigplant  # noqa: E402

from ehservo.control import make_controller  # noqa: E402
from ehservo.sim.actuator import Actuator  # noqa: E402
from ehservo.sim.config import RunSpec, build_plant, daq_for, read_params_file  # noqa: E402
from ehservo.sim.estimators import make_estimator  # noqa: E402
from ehservo.sim.signals import SampledReference  # noqa: E402


def _spec(tmp_path, reference: np.ndarray, ts: float, **changes) -> RunSpec:
    toml = tmp_path / "rig.toml"
    toml.write_text(rigplant.rig_toml())
    file = read_params_file(toml)
    plant = build_plant("bench", file["params"], None)
    t = np.arange(reference.size) * ts
    spec = RunSpec(plant=plant, controller=make_controller("pid", {"kp": 4.0, "ki": 0.5}),
                   reference=SampledReference(t, reference), duration=float(t[-1]), ts=ts,
                   estimator=make_estimator("fd"), daq=daq_for(plant, file["daq"]))
    return spec.replace(**changes)


def _reference(n: int) -> np.ndarray:
    t = np.arange(n) * 1e-3
    return rigplant.multisine(t, seed=3, amp=0.008)


def test_harness_with_ehservo_pid_reproduces_the_rigs_own_loop(tmp_path):
    ref = _reference(601)
    own = rigplant.simulate_rig(ref, seed=7)
    run = righarness.run_on_rig(_spec(tmp_path, ref, 1e-3), seed=7)
    assert run.t.size == ref.size
    np.testing.assert_allclose(run.r, ref, rtol=0, atol=1e-12)
    # the same commands sample by sample (the same quantised levels), so the same positions
    np.testing.assert_array_equal(run.u, own.u)
    np.testing.assert_allclose(run.y, own.x_true, rtol=0, atol=1e-12)
    assert np.max(np.abs(run.y)) > 1e-3  # the loop moved the rig
    e = np.abs(ref - own.x_true)
    assert run.iae == pytest.approx(np.trapezoid(e, run.t), rel=1e-12)


def test_harness_applies_the_actuator_stage(tmp_path):
    """An integral stage changes the command; a dead-band inverse of the rig's lap shrinks the
    tracking error of the lapped rig (the uncompensated lap leaves a dead zone of 2 % of u0)."""
    ref = _reference(601)
    base = righarness.run_on_rig(_spec(tmp_path, ref, 1e-3), seed=7)
    lap_v = rigplant.LAP * rigplant.RigTruth().rated_current / rigplant.RigTruth().Ka
    inverse = righarness.run_on_rig(_spec(tmp_path, ref, 1e-3, actuator=Actuator(deadband=lap_v)), seed=7)
    assert not np.array_equal(inverse.u, base.u)
    assert inverse.iae < base.iae
    # the inverse adds u_lap outside its band: where |u_base-side| is large the commands differ by ~u_lap
    differs = np.abs(inverse.u - base.u)
    assert np.max(differs) >= 0.9 * lap_v


def test_harness_refuses_the_true_state(tmp_path):
    ref = _reference(11)
    with pytest.raises(ValueError, match="only its position"):
        righarness.run_on_rig(_spec(tmp_path, ref, 1e-3, estimator=make_estimator("full")))


@pytest.mark.slow
def test_identified_toml_carries_the_rigs_daq_into_simulate(tmp_path, capsys):
    """identify --params with a [daq] table writes that DAQ (complete) into identified.toml, and a
    run on the identified plant uses it, not the bench's default DAQ (issue 20: "the DAQ as
    identified" for the controllers designed on the fit)."""
    import json

    from ehservo.cli import main
    from ehservo.model.bench import BenchPlant
    from ehservo.sim.simulation import default_daq

    t = np.arange(801) * 1e-3
    rec = rigplant.simulate_rig(rigplant.multisine(t, seed=4, amp=0.006), seed=9)
    data = rec.write_csv(tmp_path / "est.csv")
    toml = tmp_path / "rig.toml"
    toml.write_text(rigplant.rig_toml())
    rig_daq = read_params_file(toml)["daq"]
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--data", str(data), "--params", str(toml), "--free", "Ksv", "--controller", "pid",
              "--gains", "kp=4,ki=0.5", "--estimator", "fd", "--iterations", "0", "--max-evals", "3",
              "--no-pressures", "--quiet", "--out", str(tmp_path / "fit")])
    assert exc.value.code == 0, capsys.readouterr().err
    identified = read_params_file(tmp_path / "fit" / "identified.toml")
    expected = daq_for(BenchPlant(), rig_daq)
    assert identified["daq"] == expected.to_dict()
    assert expected != default_daq(BenchPlant())  # the rig's DAQ is not the bench's (1 mV noise)
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--params", str(tmp_path / "fit" / "identified.toml"), "--duration", "0.05",
              "--out", str(tmp_path / "S")])
    assert exc.value.code == 0
    run = json.loads((tmp_path / "S" / "run.json").read_text())
    assert run["daq"] == expected.to_dict()
