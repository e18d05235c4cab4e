"""Issue 20's bad input, across the commands of the rig workflow: one ``error:`` line, exit 2, nothing written.

The items: a ``--free`` name that does not exist, a bound with the wrong unit,
estimation records with different sample rates or columns (tests/test_identify_cli.py
has the exact messages), an overlap outside (-1, 1) wherever a lap enters (a parameter
file's ``[bench] spool_lap``, a ``--vary`` range, ``--bounds``, ``--deadband-inverse``),
and a ``--vary`` range that reaches impossible values (``mt=-5..10kg``, also from an
uncertainty file through ``tune --vary @FILE``). Each case runs in an empty folder
and must leave only the inputs it was given there.
"""

from __future__ import annotations

import pytest

from ehservo.cli import main
from test_identify_cli import _record as identify_record


def _record(path, *, ts=1e-3, n=600, pressures=True):
    """test_identify_cli's record, by its name (the commands run inside its folder)."""
    return identify_record(path, ts=ts, n=n, pressures=pressures).name


def _file(path, text):
    path.write_text(text)
    return path.name


ID = ["identify", "--plant", "bench", "--controller", "pid", "--gains", "kp=4,ki=0.5", "--estimator", "fd",
      "--quiet"]

CASES = {
    # a --free name that does not exist (also one differing only in case)
    "free-unknown": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--free", "beta_e,Spool_lap"],
                     "--free", "Spool_lap: not a parameter"),
    # a bound with the wrong unit, and a bound with a unit on one end only
    "bound-unit": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--free", "beta_e,mt", "--bounds",
                              "beta_e=0.3..1.5kg"], "--bounds", "unknown pressure unit 'kg'"),
    "bound-half-unit": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--free", "mt", "--bounds", "mt=10kg..60"],
                        "--bounds", "has no unit"),
    # estimation records with different sample rates or columns
    "records-rate": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--data", _record(d / "b.csv", ts=2e-3),
                                "--free", "mt"], "estimation records", "must share the sample rate"),
    "records-columns": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--data",
                                   _record(d / "b.csv", pressures=False), "--free", "mt"],
                        "estimation records", "must log the same columns"),
    # a validation record that does not run the same loop (it used to run on, unchecked)
    "validate-rate": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--validate", _record(d / "v.csv", ts=2e-3),
                                 "--free", "mt"], "--validate", "the validation record must share the sample rate"),
    "validate-columns": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--validate",
                                    _record(d / "v.csv", pressures=False), "--free", "mt"],
                         "--validate", "the validation record must log the same columns"),
    # an overlap outside (-1, 1): in a parameter file, for every command that reads one
    "lap-file-identify": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--free", "mt", "--params",
                                     _file(d / "p.toml", "[bench]\nspool_lap = 1.5\n")],
                          "p.toml [bench]", "spool_lap: must be in (-1, 1)"),
    "lap-file-simulate": (lambda d: ["simulate", "--params", _file(d / "p.toml", "[bench]\nspool_lap = -1.0\n")],
                          "p.toml [bench]", "spool_lap: must be in (-1, 1)"),
    "lap-file-tune": (lambda d: ["tune", "--controller", "pid", "--params",
                                 _file(d / "p.toml", "[bench]\nspool_lap = 1.0\n")],
                      "p.toml [bench]", "spool_lap: must be in (-1, 1)"),
    "lap-file-robustness": (lambda d: ["robustness", "--params", _file(d / "p.toml", "[bench]\nspool_lap = 2\n")],
                            "p.toml [bench]", "spool_lap: must be in (-1, 1)"),
    # ... in a --vary range, in --bounds, in the dead-band inverse
    "lap-vary-robustness": (lambda d: ["robustness", "--plant", "bench", "--samples", "4", "--vary",
                                       "spool_lap=-2..0.5"], "--vary", "spool_lap: must be in (-1, 1)"),
    "lap-vary-tune": (lambda d: ["tune", "--controller", "smc", "--plant", "bench", "--vary", "spool_lap=0..1"],
                      "--vary", "spool_lap: must be in (-1, 1)"),
    "lap-bounds": (lambda d: [*ID, "--data", _record(d / "a.csv"), "--free", "mt,spool_lap", "--bounds",
                              "spool_lap=-0.1..1.0"], "--bounds", "spool_lap: need -1 < low < high < 1"),
    "lap-inverse": (lambda d: ["simulate", "--plant", "bench", "--deadband-inverse", "150%"],
                    "--deadband-inverse", "must lie in (0, 1)"),
    # a --vary range with physically impossible values, on the bench, from the option and from a file
    "vary-mass-robustness": (lambda d: ["robustness", "--plant", "bench", "--samples", "10", "--vary",
                                        "mt=-5..10kg"], "--vary", "mt: must be > 0"),
    "vary-mass-tune-file": (lambda d: ["tune", "--controller", "dsvsc", "--plant", "bench", "--vary",
                                       "@" + _file(d / "u.toml", "[uncertainty]\nmt = \"-5..10kg\"\n")],
                            "", "mt: must be > 0"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_one_error_line_nothing_written(tmp_path, monkeypatch, capsys, case):
    build, where, rule = CASES[case]
    monkeypatch.chdir(tmp_path)
    args = build(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", "OUT"])
    out, err = capsys.readouterr()
    assert exc.value.code == 2, (case, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), (case, err)
    assert where in lines[0] and rule in lines[0], (case, lines[0])
    assert "Traceback" not in out + err
    assert sorted(p.name for p in tmp_path.iterdir()) == before, case  # no output folder, no partial
