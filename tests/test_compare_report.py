"""benchmarks/compare_report.py: the check that a refactoring keeps report.json's numbers."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "compare_report.py"
_spec = importlib.util.spec_from_file_location("compare_report", _PATH)
compare_report = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_report)

BASE = {
    "created": "2026-01-01T00:00:00+00:00",
    "elapsed_s": 12.5,
    "cases": [{"id": "fig8a", "runs": {"smc": {"failed": False, "metrics": {"iae": 1.25e-3, "rise_time_s": None,
                                                                            "overshoot_pct": 0.0}}}}],
    "claims": [{"id": "overshoot", "ours": {"verdict": "supported", "score": "2/2"}}],
}


def _write(folder: Path, tree) -> Path:
    folder.mkdir()
    (folder / "report.json").write_text(json.dumps(tree), encoding="utf-8")
    return folder


def _changed(**edits):
    tree = json.loads(json.dumps(BASE))
    metrics = tree["cases"][0]["runs"]["smc"]["metrics"]
    for key, value in edits.items():
        if key == "verdict":
            tree["claims"][0]["ours"]["verdict"] = value
        elif key in ("created", "elapsed_s"):
            tree[key] = value
        else:
            metrics[key] = value
    return tree


def test_equal_reports_agree_and_run_records_are_skipped(tmp_path, capsys):
    same = _changed(iae=1.25e-3 * (1 + 5e-13), created="2027-02-02T00:00:00+00:00", elapsed_s=99.0)
    base, new = _write(tmp_path / "base", BASE), _write(tmp_path / "new", same)
    assert compare_report.compare_reports(base, new) == []
    assert compare_report.main([str(base), str(new)]) == 0
    assert "0 difference(s)" in capsys.readouterr().out


@pytest.mark.parametrize("edit, where", [
    ({"iae": 1.25e-3 * (1 + 1e-11)}, "$.cases[0].runs.smc.metrics.iae"),  # beyond 1e-12 relative
    ({"overshoot_pct": 1e-300}, "$.cases[0].runs.smc.metrics.overshoot_pct"),  # a zero must stay zero
    ({"rise_time_s": 0.5}, "$.cases[0].runs.smc.metrics.rise_time_s"),  # null -> number
    ({"verdict": "partly"}, "$.claims[0].ours.verdict"),  # strings must be equal
    ({"extra_key": 1.0}, "$.cases[0].runs.smc.metrics.extra_key"),  # keys must match
])
def test_a_differing_report_is_reported_with_its_path(tmp_path, capsys, edit, where):
    base, new = _write(tmp_path / "base", BASE), _write(tmp_path / "new", _changed(**edit))
    diffs = compare_report.compare_reports(base, new)
    assert len(diffs) == 1 and diffs[0].startswith(where + ":")
    assert compare_report.main([str(base), str(new)]) == 1
    assert where in capsys.readouterr().out


def test_list_lengths_and_default_ignore_switch():
    short = json.loads(json.dumps(BASE))
    short["claims"] = []
    assert compare_report.compare_trees(BASE, short) == ["$.claims: 1 items != 0 items"]
    assert compare_report.compare_trees(BASE, _changed(elapsed_s=1.0)) == ["$.elapsed_s: 12.5 != 1.0 (relative 0.92)"]
    assert compare_report.compare_trees(BASE, _changed(elapsed_s=1.0), ignore=("elapsed_s",)) == []


def test_missing_report_is_exit_status_2(tmp_path, capsys):
    base = _write(tmp_path / "base", BASE)
    assert compare_report.main([str(base), str(tmp_path / "absent")]) == 2
    assert capsys.readouterr().err.startswith("error: ")
