"""Claims that can fail (issue 21): no claim counts a comparison whose verdict cannot change.

``test_no_claim_is_counted_where_its_verdict_cannot_change`` enumerates every claim of
``ehservo.study.claims.CLAIMS`` on a study with cases of each kind the rules of
``ehservo.study.claim_rules`` distinguish, and fails if a counted comparison involves a run
the rules call forced. The rules' premises are checked by simulation, independently of the
claims: on the exact design model the steady-state error is below the claims' resolution and
the sine error after the first period vanishes (unless the DSVSC's feedforward is off), and a
step shifted in time gives the same run.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ehservo.study.claim_rules import exact_model, forced_metric, forced_switching
from ehservo.study.claims import CLAIMS, check_claims, switching_threshold
from ehservo.study.run import run_study
from ehservo.study.scenarios import load_scenarios

DATA = Path(__file__).parent / "data" / "claims_rules.toml"

#: the metric each claim's comparisons are about, where the comparison's values do not say
_IMPLICIT_KEY = {"overshoot": "overshoot_pct", "smooth": "output_steady_variation_m",
                 "phase_unchanged_sim": "phase_lag_deg"}


@pytest.fixture(scope="module")
def study():
    return run_study(load_scenarios(DATA))


def _counted_runs(claim_id, comparison, sc):
    """(case, label, key) of every run a counted comparison rests on."""
    v = comparison.values
    ids = [v["case"]] if "case" in v else list(v.get("cases", []))
    labels = [v["label"]] if "label" in v else [sc.claims.smc, sc.claims.dsvsc]
    key = v.get("key", _IMPLICIT_KEY.get(claim_id))
    if claim_id == "phase_unchanged_sim":
        ids = [c.id for c in sc.cases if c.study == "simulation" and c.kind == "sine"]
        labels = [v["label"]]
    return [(sc.case(i), label, key) for i in ids for label in labels]


def test_no_claim_is_counted_where_its_verdict_cannot_change(study):
    sc = study.scenarios
    claims = {c.id: c for c in check_claims(study)}
    # every claim is enumerated here: a new claim must be looked at by this test
    assert set(claims) == {spec.id for spec in CLAIMS} == {
        "overshoot", "chattering", "smooth", "sine_amplitude", "sine_frequency", "phase_unchanged_sim",
        "phase_grows_bench", "step_amplitude", "step_time", "step_times_unchanged", "sim_vs_bench", "tracking"}
    thr = switching_threshold(sc.cases)
    assert thr is not None
    excluded_somewhere = 0
    for cid, claim in claims.items():
        assert claim.refutation, f"{cid}: states no refutation"
        excluded_somewhere += len(claim.ours.excluded)
        for comp in claim.ours.comparisons:
            for case, label, key in _counted_runs(cid, comp, sc):
                run = study.run(case.id, label)
                if cid == "chattering":  # the SMC's side: its switching and the TV ratio
                    if f": {sc.claims.smc} steady" in comp.text or "control total variation" in comp.text:
                        smc = study.run(case.id, sc.claims.smc).controller
                        assert forced_switching(smc, thr, case.plant.params.b) is None, comp.text
                    continue
                if cid == "step_time":
                    assert not (exact_model(case) and math.isinf(case.u_limit or 0.0)), comp.text
                if key is not None:
                    assert forced_metric(case, key, run.controller) is None, f"{cid}: {comp.text}"
    assert excluded_somewhere > 0  # the study has forced comparisons, and they were excluded
    # the phase claim has only exact-model sines here: nothing left to count
    assert claims["phase_unchanged_sim"].ours.verdict == "not checked"
    assert claims["phase_unchanged_sim"].ours.excluded
    # the chattering claim keeps the DSVSC's side
    assert claims["chattering"].ours.comparisons and claims["chattering"].ours.excluded


def test_the_rules_premises_hold_on_the_simulation(study):
    """Exact model: zero steady-state error, vanishing sine error; the feedforward off breaks the latter."""
    from ehservo.sim.simulation import simulate_batch

    sc = study.scenarios
    for cid in ("step20", "step30", "step20_late"):
        for label in ("smc", "dsvsc"):
            assert abs(study.run(cid, label).metrics["steady_state_error_m"]) < 1e-6  # the claims' resolution
    case = sc.case("sine20")
    period = 2 * math.pi / case.reference.omega
    for label in ("smc", "dsvsc"):  # scale invariance: the relative sine errors of 20 and 30 mm are equal
        a, b = study.run("sine20", label).metrics, study.run("sine30", label).metrics
        assert abs(a["amplitude_error_pct"] - b["amplitude_error_pct"]) < 1e-3  # the claims' resolution
        assert abs(a["phase_lag_deg"] - b["phase_lag_deg"]) < sc.claims.phase_unchanged_deg  # the phase claim's tolerance
    dsvsc = study.run("sine20", "dsvsc").controller
    off = simulate_batch(case.plant, replace(dsvsc, feedforward=False), case.reference, duration=case.duration,
                         ts=case.ts, u_limit=case.u_limit, log=True)[0]
    on = study.run("sine20", "dsvsc").result
    tail = off.t >= off.t[-1] - period
    # the feedforward, not the feedback, keeps the sine error small: 100x larger without it
    assert np.max(np.abs(off.e[tail])) > 1e-2 * case.reference.amplitude
    assert np.max(np.abs(off.e[tail])) > 100.0 * np.max(np.abs(on.e[tail]))
    assert forced_metric(case, "amplitude_error_pct", replace(dsvsc, feedforward=False)) is None
    # a step shifted in time on the noise-free linear model: the same run
    a, b = study.run("step20", "smc").metrics, study.run("step20_late", "smc").metrics
    for key in ("rise_time_s", "overshoot_pct", "settling_time_s"):
        assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12)


def test_a_boundary_layer_makes_the_smc_side_of_chattering_count(study):
    """The physics changed (sign -> tanh): the SMC's switching comparisons are made again, and fail."""
    from ehservo.study.scenarios import ControllerSpec

    sc = load_scenarios(DATA).select(["b_step20", "b_step30"])
    specs = dict(sc.controllers)
    specs["smc"] = ControllerSpec("smc", "smc", {"switching": "tanh", "phi": 1e5})
    sc = replace(sc, controllers=specs)
    claims = {c.id: c for c in check_claims(run_study(sc))}
    chat = claims["chattering"].ours
    assert not chat.excluded
    smc_side = [c for c in chat.comparisons if c.text.split(": ", 1)[1].startswith("smc steady")]
    assert smc_side and not any(c.holds for c in smc_side)
    assert chat.verdict == "partly"


def _one_study(cases, controllers=None):
    """A study of some cases of the rules' file, with controller specs replaced (the physics changed)."""
    from ehservo.study.scenarios import ControllerSpec

    sc = load_scenarios(DATA)
    specs = dict(sc.controllers)
    for label, (kind, gains) in (controllers or {}).items():
        specs[label] = ControllerSpec(label, kind, gains)
    sc = replace(sc, cases=tuple(cases), tables=(), controllers=specs)
    return {c.id: c for c in check_claims(run_study(sc))}


def test_overshoot_verdict_flips_when_the_controllers_change():
    """Rerun, not edited: a critically damped SMC surface and the paper's DSVSC gains on a 50 mm step."""
    from ehservo.control import DSVSC
    from ehservo.study.tuned import load_tuned

    from ehservo.sim.signals import parse_reference

    base = load_scenarios(DATA).case("step20")
    big = replace(base, id="step50", reference=parse_reference("step:final=50mm,at=0.1s"), duration=1.5)
    assert _one_study([big])["overshoot"].ours.verdict == "supported"  # shipped gains: DSVSC 0 %, SMC 9.5 %
    smc = load_tuned(None)["smc"].gains
    wn = math.sqrt(smc["c1"])
    paper = {k: v for k, v in DSVSC.paper_preset().gains().items()}
    flipped = _one_study([big], {"smc": ("smc", {"c2": 2.0 * wn}), "dsvsc": ("dsvsc", paper)})["overshoot"]
    assert flipped.ours.verdict == "not supported", flipped.ours.comparisons[0].text


def test_phase_claim_counts_once_the_plant_is_not_the_design_model():
    """The exact-model sines are excluded; the same sines on linear5 (valve lag, observer) are counted."""
    from ehservo.model.registry import make_plant

    sc = load_scenarios(DATA)
    sines = [replace(sc.case(i), plant=make_plant("linear5")) for i in ("sine20", "sine30")]
    claim = _one_study(sines)["phase_unchanged_sim"]
    assert claim.ours.verdict != "not checked" and not claim.ours.excluded
    assert len(claim.ours.comparisons) == 2


def test_answer_and_departures_are_computed_from_the_run(study):
    """Each answer's verdict is its claim's verdict on the run; every entry has the documented keys."""
    from ehservo.study.answer import answer, departures

    claims = check_claims(study)
    by_id = {c.id: c for c in claims}
    entries = answer(study, claims)
    assert [set(e) for e in entries] == [{"question", "verdict", "numbers", "cases", "would_change"}] * 5
    words = {"supported": "yes", "not supported": "no", "partly": "partly"}
    for entry, cid in zip(entries, ("overshoot", "chattering", "smooth", "tracking", "sim_vs_bench")):
        claim = by_id[cid]
        assert entry["verdict"].startswith(words.get(claim.ours.verdict, "not decidable")), (cid, entry["verdict"])
        assert claim.ours.score in entry["verdict"]
        assert set(entry["cases"]) <= {c.id for c in study.scenarios.cases}
    deps = departures(study)
    assert deps and all(set(d) == {"what", "paper", "ours", "effect"} for d in deps)
    assert any(d["what"] == "DSVSC tracking feedforward" for d in deps)
