"""Robust tuning cost: a statistic over sampled plants, nominal design, common random numbers."""

import numpy as np
import pytest

from ehservo.analysis.metrics import iae
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.optimize.tuning import Scenario, make_problem, tune
from ehservo.robust.tuning import RobustTuningProblem, robust_problem, sampled_plants
from ehservo.robust.uncertainty import parse_vary
from ehservo.sim.signals import Sine, Step
from ehservo.sim.simulation import simulate

P0 = SystemParameters()
SCENARIOS = (Scenario(Step(0.02, at=0.2), duration=1.0, name="step"),
             Scenario(Sine(amplitude=0.01, omega=6.0), duration=1.0, name="sine"))


def _base():
    return make_problem("smc", Linear3Plant(), scenarios=SCENARIOS)


@pytest.mark.parametrize("stat", ["mean", "p95", "max"])
def test_robust_cost_is_the_statistic_of_independent_runs(stat):
    base = _base()
    prob = robust_problem(base, parse_vary("mt=15..60kg,beta_e=±40%", P0), 4, seed=2, stat=stat)
    X = base.from_unit(np.array([[0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.1, 0.4]])[:, :base.dim])
    got = prob.cost(X)
    manual = np.zeros((2, 4))
    for i, x in enumerate(X):
        ctrl = base.to_controller(x)
        for j, plant in enumerate(prob.sampled):
            for scen in SCENARIOS:  # designed on the nominal model, same noise seed everywhere
                res = simulate(plant, ctrl, scen.reference, duration=scen.duration, model=P0, rng=0)
                manual[i, j] += iae(res.t, res.e)
    want = {"mean": manual.mean(axis=1), "p95": np.quantile(manual, 0.95, axis=1),
            "max": manual.max(axis=1)}[stat]
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    assert np.array_equal(prob.cost(X), got)  # common random numbers: deterministic in the gains


def _init_fields(problem) -> dict:
    """The constructor arguments of a problem (its init fields)."""
    import dataclasses

    return {f.name: getattr(problem, f.name) for f in dataclasses.fields(problem) if f.init}


def test_sampled_plants_skip_invalid_draws_and_keep_the_type():
    # a space that parse_vary would refuse (check_support): built from its factor
    from ehservo.robust.uncertainty import Factor, UncertaintySpace

    space = UncertaintySpace((Factor("mt", "plant", "normal", 25.0, 20.0),))
    plants = sampled_plants(Linear3Plant(), space, 32, seed=1)
    assert 20 < len(plants) < 32 and all(p.params.mt > 0 for p in plants)
    assert all(type(p) is Linear3Plant for p in plants)
    with pytest.raises(ValueError, match="stat"):
        RobustTuningProblem(**{**_init_fields(_base()), "sampled": plants, "stat": "median"})


def test_tune_accepts_the_robust_problem():
    prob = robust_problem(_base(), parse_vary("mt=15..60kg", P0), 3, seed=1, stat="max")
    res = tune(prob, "gwo", n_agents=4, n_iter=2, rng=1)
    assert res.nfev == 8 and res.controller is not None
    assert res.cost == pytest.approx(float(prob.cost(res.x)), rel=0, abs=0)
    assert "robust max over 3 sampled plants" in prob.describe()


def test_tune_cli_with_vary_writes_the_robust_optimum(tmp_path, capsys):
    from ehservo.cli import main
    from ehservo.control import make_controller
    from ehservo.sim.config import read_params_file

    out = tmp_path / "t"
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--controller", "pid", "--plant", "linear3", "--agents", "3", "--iterations", "2",
              "--duration", "1.5", "--vary", "mt=15..60kg,Ka=±30%", "--robust-samples", "3",
              "--robust-stat", "max", "--workers", "1", "--quiet", "--out", str(out)])
    text, err = capsys.readouterr()
    assert exc.value.code == 0, err
    assert "robust cost: max over 3 sampled plants" in text
    assert "--robust-stat max" in (out / "tuned.toml").read_text()
    gains = read_params_file(out / "tuned.toml")["controller"].gains()
    # the cost printed is the robust cost of the written gains, recomputed here in-process
    prob = robust_problem(make_problem("pid", Linear3Plant(), duration=1.5),
                          parse_vary("mt=15..60kg,Ka=±30%", P0), 3, seed=1, stat="max")
    cost = float(prob.evaluate([make_controller("pid", gains)]).total[0])
    assert f"iae cost {cost:.6g} m s" in text


def test_tune_cli_robust_options_need_vary(tmp_path, capsys):
    from ehservo.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["tune", "--controller", "pid", "--workers", "2", "--out", str(tmp_path / "t")])
    assert exc.value.code == 2 and "only for robust tuning" in capsys.readouterr().err


def test_robust_cost_applies_the_nominal_constraints_on_every_plant():
    """The robust problem keeps the controller's constraints: design margins as on the nominal
    model, run margins the smallest over the plants, and a constraint report (ehservo tune's
    tuned.toml) like the nominal problem's."""
    base = make_problem("dsvsc", Linear3Plant(), scenarios=SCENARIOS)
    assert {c.name for c in base.constraints} == {"guaranteed_step", "clamp_fraction"}
    prob = robust_problem(base, parse_vary("mt=15..60kg,Ka=±30%", P0), 3, seed=2, stat="max")
    assert prob.constraints == base.constraints
    x = base.to_unit(np.array([base.parameters[j].from_unit(0.0) for j in range(base.dim)]))
    X = base.from_unit(np.array([x, np.clip(x + 0.4, -1, 1)]))
    ctrls = prob.controllers(X)
    bd = prob.evaluate(ctrls)
    parts = prob.per_plant(ctrls)
    for name in ("guaranteed_step", "clamp_fraction"):
        want = np.fmin.reduce([p.margins[name] for p in parts])
        assert np.array_equal(bd.margins[name], want, equal_nan=True)
    assert np.array_equal(bd.margins["guaranteed_step"], base.evaluate(ctrls).margins["guaranteed_step"],
                          equal_nan=True)
    assert np.array_equal(bd.violated, np.logical_or.reduce([p.violated for p in parts]))
    report = prob.constraint_report(X[0])
    assert [r["name"] for r in report] == ["guaranteed_step", "clamp_fraction"]


def test_tune_cli_start_puts_a_wolf_at_the_given_tuned_point(tmp_path, capsys):
    """--start: the first pack holds the file's tuned point, so one iteration is at least as good."""
    import re
    import tomllib

    from ehservo.cli import main

    def run(out, *extra):
        with pytest.raises(SystemExit) as exc:
            main(["tune", "--controller", "pid", "--plant", "linear3", "--agents", "3", "--iterations", "1",
                  "--duration", "1.5", "--quiet", "--out", str(out), *extra])
        text, err = capsys.readouterr()
        assert exc.value.code == 0, err
        return float(re.search(r"iae cost (\S+) m s", text).group(1)), tomllib.loads((out / "tuned.toml").read_text())

    first, rec = run(tmp_path / "a", "--iterations", "4", "--seed", "3")
    again, rec2 = run(tmp_path / "b", "--seed", "5", "--start", str(tmp_path / "a" / "tuned.toml"))
    assert again <= first
    assert "--start" in rec2["tuning"]["command"]
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--controller", "smc", "--start", str(tmp_path / "a" / "tuned.toml"), "--out",
              str(tmp_path / "c")])
    assert exc.value.code == 2 and "no tuned point of 'smc'" in capsys.readouterr().err
    local, rec3 = run(tmp_path / "d", "--start", str(tmp_path / "a" / "tuned.toml"), "--start-spread", "0.05")
    assert local <= first and "--start-spread 0.05" in rec3["tuning"]["command"]
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--controller", "pid", "--start-spread", "0.1", "--out", str(tmp_path / "e")])
    assert exc.value.code == 2 and "--start-spread: needs --start" in capsys.readouterr().err


def test_robust_smc_switching_bound_covers_every_sampled_plant():
    """The SMC's defining property over the uncertainty set: its switching bound is the largest
    matched-disturbance bound of the sampled plants (friction up to 250 N), not the nominal plant's."""
    from ehservo.model.bench import BenchPlant
    from ehservo.optimize.tuning.constraints import SwitchingBound, bench_disturbance
    from ehservo.optimize.tuning.problem import holdout_scenarios

    plant = BenchPlant()
    base = make_problem("smc", plant, scenarios=holdout_scenarios())
    prob = robust_problem(base, parse_vary("coulomb_force=50..250N,mt=20..60kg", plant.params, plant.bench), 8,
                          seed=1, stat="max")
    (nominal,), (robust,) = base.constraints, prob.constraints
    assert isinstance(robust, SwitchingBound)
    want = max(bench_disturbance(p, base.scenarios).total_v for p in prob.sampled)
    assert robust.min_amplitude == pytest.approx(want, rel=1e-12) and robust.min_amplitude > 2 * nominal.min_amplitude
    light = robust_problem(base, parse_vary("coulomb_force=50..90N", plant.params, plant.bench), 4, seed=1)
    assert light.constraints == base.constraints  # never weaker than the nominal bound
