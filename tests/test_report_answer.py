"""Issue 21 on a real ``ehservo reproduce`` output: the Answer, the departures, the paper's own designs,
the ablation tables, peak |u| in every table, and the guaranteed step against an independent computation.

The report is the packaged study restricted to the cheapest cases that exercise every part
(``--cases fig8a,fig8b,g1_step``: the two Fig. 8 cases with the paper's numbers, linear3, no
limit, for ``ablation-fig8`` and the surface sweep; one bench step for ``ablation-table4``).
"""

from __future__ import annotations

import json
import math
import re
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from report_tables import PEAK, assert_every_table_shows_the_peak_command  # noqa: E402

from ehservo.cli import main
from ehservo.model.parameters import SystemParameters
from ehservo.study.scenarios import packaged_scenarios_path
from ehservo.study.tuned import packaged_tuned_path

CASES = ("fig8a", "fig8b", "g1_step")
LABELS = ("smc", "dsvsc", "smc_paper", "dsvsc_paper")


@pytest.fixture(scope="module")
def paper_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "report"
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--cases", ",".join(CASES), "--out", str(out), "--quiet"])
    assert exc.value.code == 0
    return out


def test_every_table_shows_the_peak_command(paper_report):
    n = assert_every_table_shows_the_peak_command(paper_report)
    rep = json.loads((paper_report / "report.json").read_text())
    ids = {t["id"] for t in rep["tables"]}
    assert {"claims-summary", "controllers", "regime", "effort", "metrics", "ablation-fig8", "ablation-table4",
            "surface-sweep"} <= ids and n == len(rep["tables"])
    # the controllers table's peak against the runs' time series: max |u| over the label's cases
    table = next(t for t in rep["tables"] if t["id"] == "controllers")
    col = table["header"].index(PEAK)
    for row in table["rows"]:
        label, cases = row[0], row[4].split(", ")
        peak = max(np.max(np.abs(np.loadtxt(paper_report / "runs" / c / label / "timeseries.csv", delimiter=",",
                                            skiprows=1, usecols=3))) for c in cases)
        assert float(row[col]) == pytest.approx(peak, rel=1e-3), label


def test_reproduce_writes_the_answer_departures_paper_designs_and_ablations(paper_report):
    text = (paper_report / "report.md").read_text()
    sections = re.findall(r"^## (.+)$", text, flags=re.M)
    assert sections[0] == "Answer"  # the report opens with the answer
    assert {"Departures from the paper", "Ablations: one departure changed at a time"} <= set(sections)
    rep = json.loads((paper_report / "report.json").read_text())
    assert len(rep["answer"]) == 5
    for a in rep["answer"]:
        assert set(a) == {"question", "verdict", "numbers", "cases", "would_change"}
        assert a["question"] in text and a["verdict"] and set(a["cases"]) <= set(CASES)
    assert rep["departures"] and all(set(d) == {"what", "paper", "ours", "effect"} for d in rep["departures"])
    # the paper's own designs ran on every case, Fig. 8 and the bench, and stand in the paper-layout tables
    for case in rep["cases"]:
        assert set(case["runs"]) == set(LABELS), case["id"]
        for label in ("dsvsc_paper", "smc_paper"):
            assert (paper_report / "runs" / case["id"] / label / "timeseries.csv").is_file()
    table4 = next(t for t in rep["tables"] if t["id"] == "table4")
    assert "DSVSC_PAPER ours" in table4["header"] and "SMC_PAPER ours" in table4["header"]
    # the ablations: one row per departure, the paper's designs among them
    tables = {t["id"]: t for t in rep["ablations"]["tables"]}
    assert set(tables) == {"ablation-fig8", "ablation-table4"}
    for t in tables.values():
        changes = {r["change"] for r in t["rows"]}
        assert any(c.startswith("the paper's designs") for c in changes) and len(changes) >= 5
    assert "DSVSC feedforward off (Eq. 26 as printed)" in {r["change"] for r in tables["ablation-fig8"]["rows"]}
    assert "no friction" in {r["change"] for r in tables["ablation-table4"]["rows"]}
    assert len(rep["ablations"]["sweep"]) >= 10 and rep["ablations"]["sweep_case"] == "fig8b"


# --------------------------------------------------------------------------- the guaranteed step
def _error_model(m: SystemParameters) -> tuple[np.ndarray, np.ndarray]:
    """The volt-scale error model of docs/equations.md §4-§5 from the Table 1 formulas (§2)."""
    omega_h = math.sqrt(4 * m.beta_e * m.Ap ** 2 / (m.mt * m.Vt))
    xi_h = ((m.Kc + m.Ctp) / m.Ap) * math.sqrt(m.beta_e * m.mt / m.Vt) + (
        m.Bp / (4 * m.Ap)) * math.sqrt(m.Vt / (m.beta_e * m.mt))
    kv = m.Ka * m.Ksv * m.Kf / m.Ap
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -omega_h ** 2, -2 * xi_h * omega_h]])
    return A, np.array([0.0, 0.0, -kv * omega_h ** 2])


def independent_max_step(gains: dict, m: SystemParameters) -> float:
    """The largest step from rest [m] inside {x^T R x <= c_max}, c_max the largest level inside the slab
    |k^T x| <= ub = u0 / (1 + mu): R from the Lyapunov equation by its Kronecker form, c_max by scipy's SLSQP
    (min x^T R x on the plane k^T x = ub), the step where the ray Kf h e1 leaves the ellipsoid."""
    from scipy.optimize import minimize

    k = np.array([gains["k1"], gains["k2"], gains["k3"]])
    Q = np.diag([gains["Q1"], gains["Q2"], gains["Q3"]])
    A, B = _error_model(m)
    A0 = A - np.outer(B, k)
    eye = np.eye(3)
    R = np.linalg.solve(np.kron(eye, A0.T) + np.kron(A0.T, eye), -Q.reshape(-1, order="F")).reshape(3, 3, order="F")
    R = 0.5 * (R + R.T)
    ub = m.u0 / (1.0 + gains["mu"])
    scale = np.sqrt(np.diag(R))  # z = scale * x is well conditioned
    res = minimize(lambda z: float((z / scale) @ R @ (z / scale)), x0=np.full(3, 0.1),
                   constraints=[{"type": "eq", "fun": lambda z: float(k @ (z / scale)) - ub}],
                   method="SLSQP", options={"ftol": 1e-15, "maxiter": 1000})
    assert res.success, res.message
    return math.sqrt(res.fun / R[0, 0]) / m.Kf


def test_regime_tables_guaranteed_step_agrees_with_an_independent_computation(paper_report):
    """Within 0.5 % for the shipped gains (tuned.toml) and the paper's (paper.toml), both read as TOML here."""
    shipped = tomllib.loads(packaged_tuned_path().read_text())["dsvsc"]["gains"]
    paper = tomllib.loads(packaged_scenarios_path().read_text())["controllers"]["dsvsc_paper"]["gains"]
    rep = json.loads((paper_report / "report.json").read_text())
    regime = next(t for t in rep["tables"] if t["id"] == "regime")
    col = regime["header"].index("Guaranteed step (mm)")
    seen = 0
    for label, gains in (("dsvsc", shipped), ("dsvsc_paper", paper)):
        expected = independent_max_step(gains, SystemParameters()) * 1e3
        for row in (r for r in regime["rows"] if r[2] == label):
            assert float(row[col].split()[0]) == pytest.approx(expected, rel=5e-3), (label, row[0], row[col])
            seen += 1
    assert seen == 2 * len(CASES)
    # the shipped gains hold a 27.4 mm step (issue 21), not the 30 mm they were tuned for
    assert 27.0 < independent_max_step(shipped, SystemParameters()) * 1e3 < 27.6
