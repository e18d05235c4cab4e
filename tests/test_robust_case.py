"""The robust-tuning case of `ehservo reproduce`: nominal- vs robust-tuned gains on held-out plants."""

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ehservo.study.claims import robust_claims
from ehservo.study.robust_case import held_out_design, run_robust_case
from ehservo.study.tables import robust_tables
from ehservo.study.scenarios import load_scenarios, load_tuned, parse_scenarios

VARY = "beta_e=±30%,mt=20..60kg,Ps=4..6MPa,coulomb_force=50..250N"
RUN_CASE = {"id": "a", "plant": "linear3", "reference": "step:final=20mm,at=0.2s", "duration": "0.5s"}


def _robust(**over):
    raw = {"id": "r", "kind": "robust", "vary": VARY, "held_out": 3, "seed": 2027, "duration": "1s"}
    raw.update(over)
    return {k: v for k, v in raw.items() if v is not None}


def _parse(*cases):
    return parse_scenarios({"format": 1, "case": [RUN_CASE, *cases]}, source="s.toml")


def _tiny():
    return _parse(_robust()).robust[0]


def test_the_packaged_study_has_the_robust_case():
    sc = load_scenarios()
    (case,) = sc.robust
    assert case.id == "robust_heldout" and case.plant.name == "bench" and case.controllers == ("smc", "dsvsc")
    assert case.space.names == ("beta_e", "mt", "Ps", "coulomb_force") and case.stat in ("p95", "max")
    tuned = load_tuned()
    for kind in case.controllers:  # the held-out sample is not the tuning sample
        assert tuned[f"{kind}_robust"].tuning["robust_seed"] != case.seed
    assert all(c.id != case.id for c in sc.cases)
    assert sc.select(["fig8a"]).robust == () and sc.select([case.id]).robust == (case,)


@pytest.mark.parametrize("over, key", [
    ({"held_out": 0}, "case.r.held_out"), ({"held_out": 1}, "case.r.held_out"),
    ({"held_out": "64"}, "case.r.held_out"), ({"held_out": None}, "case.r.held_out"),
    ({"seed": -1}, "case.r.seed"), ({"seed": 1.5}, "case.r.seed"), ({"seed": None}, "case.r.seed"),
    ({"vary": "mt=20..60"}, "case.r.vary"), ({"vary": "nope=±3%"}, "case.r.vary"), ({"vary": None}, "case.r.vary"),
    ({"uncertainty": {"mt": 3.0}}, "case.r.uncertainty"), ({"uncertainty": "mt"}, "case.r.uncertainty"),
    ({"design": "grid"}, "case.r.design"), ({"stat": "mean"}, "case.r.stat"),
    ({"controllers": ["openloop"]}, "case.r.controllers"), ({"scenarios": "mine"}, "case.r.scenarios"),
    ({"duration": "0.3s"}, "case.r.duration"), ({"reference": "step:final=1mm"}, "case.r.reference"),
    ({"kind": "robustness"}, "case.r.kind"),
])
def test_bad_robust_case_values_name_the_field(over, key):
    with pytest.raises(ValueError, match=rf"^s\.toml: {key.replace('.', '[.]')}"):
        _parse(_robust(**over))


def test_uncertainty_table_and_vary_merge():
    case = _parse(_robust(vary="mt=20..60kg", uncertainty={"beta_e": "±10%", "mt": "±5%"})).robust[0]
    assert case.space.names == ("beta_e", "mt") and case.space.spec() == "beta_e=±10%,mt=20..60kg"


@pytest.fixture(scope="module")
def outcome():
    return run_robust_case(_tiny(), load_tuned())


def test_runner_returns_the_table_with_the_four_gain_sets(outcome, tmp_path):
    from ehservo.study.robust_case import write_robust_files

    assert [(s.kind, s.variant) for s in outcome.sets] == [
        ("smc", "nominal"), ("smc", "robust"), ("dsvsc", "nominal"), ("dsvsc", "robust")]
    assert len(outcome.values) == 3 and outcome.invalid == 0
    for s in outcome.sets:
        assert s.iae.shape == (3,) and np.all(np.isfinite(s.iae)) and np.all(s.iae > 0)
        assert s.stat("mean") <= s.stat("p95") <= s.stat("max")
    (table,) = robust_tables([outcome])
    assert len(table.rows) == 4 and table.header[3:7] == (
        "Nominal plant IAE [mm s]", "Held-out mean [mm s]", "Held-out p95 [mm s]", "Held-out max [mm s]")
    assert [r[:2] for r in table.rows] == [("SMC", "nominal-tuned"), ("SMC", "robust-tuned"),
                                           ("DSVSC", "nominal-tuned"), ("DSVSC", "robust-tuned")]
    files = write_robust_files([outcome], tmp_path)
    lines = (tmp_path / files["r"]["csv"]).read_text().splitlines()
    assert len(lines) == 1 + 4 * (1 + 3)
    summary = json.loads((tmp_path / files["r"]["summary"]).read_text())
    assert [s["p95_iae_m_s"] for s in summary["sets"]] == [s.stat("p95") for s in outcome.sets]


def test_held_out_design_is_not_the_tuning_design(outcome):
    from ehservo.robust.design import sample_design

    case = _tiny()
    tuned = load_tuned()
    seed = tuned["dsvsc_robust"].tuning["robust_seed"]
    tuning = sample_design(case.space, tuned["dsvsc_robust"].tuning["robust_samples"], seed=seed).values
    held = held_out_design(case).values
    assert seed != case.seed
    assert not any(np.allclose(h, t) for h in held for t in tuning)
    assert np.array_equal(outcome.values, held)
    with pytest.raises(ValueError, match="seed: 1 is the seed of the robust tuning sample"):
        run_robust_case(dataclasses.replace(case, seed=seed), tuned)


def test_same_seed_same_numbers_other_seed_other_plants(outcome):
    again = run_robust_case(_tiny(), load_tuned())
    for a, b in zip(outcome.sets, again.sets):
        assert np.array_equal(a.iae, b.iae) and np.array_equal(a.max_e, b.max_e) and a.nominal_iae == b.nominal_iae
    other = held_out_design(dataclasses.replace(_tiny(), seed=2028)).values
    assert not np.allclose(other, outcome.values)


def test_claim_is_computed_and_flips_with_swapped_gains(outcome):
    tuned = load_tuned()
    swapped = dict(tuned)
    for kind in ("smc", "dsvsc"):
        swapped[kind] = dataclasses.replace(tuned[f"{kind}_robust"], variant="")
        swapped[f"{kind}_robust"] = dataclasses.replace(tuned[kind], variant="robust",
                                                        tuning={**tuned[kind].tuning, "robust_seed": 1})
    flipped = run_robust_case(_tiny(), swapped)
    for a, b in zip(robust_claims([outcome]), robust_claims([flipped])):
        assert a.id == b.id and a.paper.verdict == "not checked"
        va, vb = a.ours.comparisons[0].values, b.ours.comparisons[0].values
        assert va["robust_iae_m_s"] == vb["nominal_iae_m_s"] and va["nominal_iae_m_s"] == vb["robust_iae_m_s"]
        assert va["robust_iae_m_s"] != va["nominal_iae_m_s"]
        assert {a.ours.verdict, b.ours.verdict} == {"supported", "not supported"}


def test_shipped_robust_gains_keep_their_controllers_constraints():
    from ehservo.control import make_controller
    from ehservo.model.bench import BenchPlant
    from ehservo.optimize.tuning import make_problem
    from ehservo.optimize.tuning.problem import holdout_scenarios
    from ehservo.robust.tuning import robust_problem
    from ehservo.robust.uncertainty import parse_vary

    tuned = load_tuned()
    plant = BenchPlant()
    for kind, names in (("dsvsc", {"guaranteed_step", "clamp_fraction"}), ("smc", {"switching_bound"})):
        entry = tuned[f"{kind}_robust"]
        assert entry.kind == kind and entry.variant == "robust"
        record = entry.tuning
        assert "--vary" in record["command"] and record["robust_stat"] in ("p95", "max")
        assert {c["name"] for c in record["constraints"]} == names  # the nominal tuning's constraints
        assert all(c["satisfied"] for c in record["constraints"])
        assert all(c["satisfied"] for c in record["nominal_plant_constraints"])
        problem = make_problem(kind, plant, scenarios=holdout_scenarios())
        ctrl = make_controller(kind, dict(entry.gains))
        robust = robust_problem(problem, parse_vary(VARY, plant.params, plant.bench), record["robust_samples"],
                                seed=record["robust_seed"], stat=record["robust_stat"])
        for con in (*problem.constraints, *robust.constraints):  # design constraints, from the shipped gains
            if con.stage == "design":  # (the SMC's bound over the tuning plants is the strictest)
                margin = con.margin(con.value(ctrl, plant.params))
                if con.name == "guaranteed_step":
                    # issue 21: the level from ub = u0 / (1 + mu) the law enforces; the gains were tuned with the
                    # level from u0, under which the recorded constraint held: it is violated now, by the factor
                    # 1 / (1 + mu) exactly, and the report says so
                    recorded = next(c for c in record["constraints"] if c["name"] == con.name)
                    assert margin + 1.0 == pytest.approx((recorded["margin"] + 1.0) / (1.0 + ctrl.mu), rel=1e-6)
                    assert margin < 0.0
                else:
                    assert margin >= 0.0, con.name


def test_report_shows_the_case_table_files_and_claims(tmp_path):
    from ehservo.study.report import reproduce

    sc = _parse(_robust())
    study, report = reproduce(sc, tmp_path / "rep")
    ids = [c["id"] for c in report["robust_claims"]]  # their own section, not claims of the paper (issue 21)
    assert "robust_dsvsc_r" in ids and "robust_smc_r" in ids
    assert not any(c["id"].startswith("robust_") for c in report["claims"])
    assert report["robust"][0]["held_out"] == 3 and len(report["robust"][0]["sets"]) == 4
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "Nominal vs robust tuning on held-out plants" in md and "robust-tuned DSVSC" in md
    assert (tmp_path / "rep" / "robust" / "r" / "held_out.csv").is_file()
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from report_tables import assert_every_table_shows_the_peak_command

    assert_every_table_shows_the_peak_command(tmp_path / "rep")  # the robust table too
    # its held-out peak is the largest per-plant peak |u| of the CSV
    rows = list(csv.DictReader((tmp_path / "rep" / "robust" / "r" / "held_out.csv").open()))
    table = report["robust_tables"][0]
    for row in table["rows"]:
        kind, variant = row[0].lower(), row[1].split("-")[0]
        peaks = [float(r["peak_abs_u [V]"]) for r in rows if r["controller"] == kind and r["gains"] == variant
                 and r["sample"] != "nominal"]
        assert float(row[-1]) == pytest.approx(max(peaks), rel=1e-3) and 0.0 < max(peaks) < 1e3


def test_tuned_variants_round_trip_and_are_checked(tmp_path):
    from ehservo.study.scenarios import write_tuned

    tuned = load_tuned()
    path = write_tuned({k: tuned[k] for k in ("dsvsc", "dsvsc_robust")}, tmp_path / "t.toml")
    again = load_tuned(path)
    assert set(again) == {"dsvsc", "dsvsc_robust"} and again["dsvsc_robust"].variant == "robust"
    assert dict(again["dsvsc_robust"].gains) == dict(tuned["dsvsc_robust"].gains)
    bad = tmp_path / "bad.toml"
    bad.write_text('[dsvsc_x]\nkind = "dsvsc"\nvariant = "robust"\n')
    with pytest.raises(ValueError, match=r"dsvsc_x\.variant"):
        load_tuned(bad)
