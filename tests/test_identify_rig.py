"""identify on data of an independent rig (tests/rigplant.py, not ehservo's bench).

(a) the default structure is reported not adequate; (b) a ladder with the lap picks a
lapped structure, reported adequate; (c) with it beta_e and mt within 10 %, Ksv within
5 % of the rig's values and inside their 95 % intervals. The full ``--structures
auto`` ladder and the 10-draw coverage are benchmarks
(``benchmarks/bench_identify_rig.py``; results in docs/identify.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import rigplant  # noqa: E402

from ehservo.cli import main  # noqa: E402
from ehservo.sim.config import read_params_file  # noqa: E402

TRUTH = rigplant.truth_values()
CHOSEN = "lap+friction+spool"


@pytest.fixture(scope="session")
def rig_data(tmp_path_factory):
    """Estimation (multisine) and validation (chirp) records of two draws, 7 s each."""
    folder = tmp_path_factory.mktemp("rig")
    t = np.arange(7001) * 1e-3
    out = {}
    for draw in (1, 2):
        est = rigplant.simulate_rig(rigplant.multisine(t, seed=draw), seed=100 + draw)
        val = rigplant.simulate_rig(rigplant.chirp(t), seed=200 + draw)
        out[draw] = (est.write_csv(folder / f"est_{draw}.csv"), val.write_csv(folder / f"val_{draw}.csv"))
    toml = folder / "rig.toml"
    toml.write_text(rigplant.rig_toml())
    return out, toml


def _identify(tmp_path, est, val, toml, structures):
    out = tmp_path / "fit"
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--data", str(est), "--validate", str(val), "--params", str(toml),
              "--free", "beta_e,mt,Bp,Ksv,coulomb_force", "--structures", structures, "--controller", "pid",
              "--gains", "kp=4,ki=0.5", "--estimator", "fd", "--quiet", "--out", str(out)])
    assert exc.value.code == 0
    return out


@pytest.mark.slow
def test_rig_default_not_adequate_lap_structure_adequate_and_right(tmp_path, rig_data, capsys):
    (est, val), toml = rig_data[0][1], rig_data[1]
    out = _identify(tmp_path, est, val, toml, f"default,{CHOSEN}")
    stdout = capsys.readouterr().out
    report = json.loads((out / "fit.json").read_text())
    by_name = {s["name"]: s for s in report["structures"]}
    # (a) the default structure is not adequate: its residual is correlated with the reference
    assert by_name["default"]["adequate"] is False
    assert any("correlated with the input" in f for f in by_name["default"]["failures"])
    # (b) the lapped structure is adequate and chosen; fit.json and identified.toml hold it
    assert by_name[CHOSEN]["adequate"] is True
    assert report["structure"] == CHOSEN and report["adequate"] is True
    assert "lap" in report["structure"]
    assert by_name[CHOSEN]["validation_fit"] > by_name["default"]["validation_fit"]
    assert stdout.count("verdict: adequate") == 1
    params = report["parameters"]
    # (c) errors and intervals against the rig's values
    for name, tol in (("beta_e", 0.10), ("mt", 0.10), ("Ksv", 0.05)):
        est_value = params[name]["estimate"]
        assert abs(est_value / TRUTH[name] - 1) < tol, (name, est_value, TRUTH[name])
        low, high = params[name]["ci95"]
        assert low <= TRUTH[name] <= high, (name, low, high, TRUTH[name])
    assert abs(params["spool_lap"]["estimate"] - TRUTH["spool_lap"]) < 0.005
    file = read_params_file(out / "identified.toml")
    assert file["bench"].spool_lap == pytest.approx(params["spool_lap"]["estimate"])
    assert file["params"].mt == pytest.approx(params["mt"]["estimate"])
    # the diagnostics of both records are in fit.json, the whiteness and independence tests with bands
    roles = [d["role"] for d in report["diagnostics"]]
    assert roles == ["estimation", "validation"]
    for d in report["diagnostics"]:
        assert d["independence"]["passed"] and len(d["independence"]["band"]) == len(d["independence"]["lags"])


@pytest.mark.slow
def test_rig_second_draw_intervals_cover(rig_data):
    """A second seeded draw, through the Python API: estimates and 95 % intervals."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    from bench_identify_rig import fit_structure

    (est, val), toml = rig_data[0][2], rig_data[1]
    res, adequacy = fit_structure(est, val, toml, CHOSEN)
    assert adequacy.adequate, adequacy.failures
    for name, tol in (("beta_e", 0.10), ("mt", 0.10), ("Ksv", 0.05)):
        assert abs(res.estimate[name] / TRUTH[name] - 1) < tol
        assert res.ci_low[name] <= TRUTH[name] <= res.ci_high[name], name
    # the model-error part widens the noise-only interval, never narrows it
    for name in res.names:
        lo_c, hi_c = res.ci_conditional[name]
        assert res.ci_low[name] <= lo_c + 1e-12 * abs(lo_c) and res.ci_high[name] >= hi_c - 1e-12 * abs(hi_c)
