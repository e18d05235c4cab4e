"""Hand-made mutants of the kinds issue 25 names, each applied alone and run against the module's tests.

Usage (from the repository root, with the venv's python)::

    python scripts/hand_mutants.py                      # scripts/hand_mutants.json
    python scripts/hand_mutants.py CASES.json --only 5 26

``CASES.json`` is a list of ``[module, old, new]`` (a fourth entry: why the mutant is
equivalent, reported as such): ``old`` must occur exactly once in
``src/ehservo/<module>``; it is replaced by ``new``, the module's tests (the map
``TESTS`` of ``scripts/mutation.py``) run in a fresh interpreter, and the file is
restored whatever happens. A mutant is killed when a test fails. Where
``scripts/mutation.py`` runs mutmut's mechanical mutants, these are the mistakes a
person makes (a z value, a bandwidth rule, a sign, a dropped branch); the list and
its results are in docs/testing.md ("Hand-made mutants").
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tests_map() -> dict[str, list[str]]:
    spec = importlib.util.spec_from_file_location("mutation", ROOT / "scripts" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["mutation"] = module
    spec.loader.exec_module(module)
    return module.TESTS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cases", nargs="?", default=str(ROOT / "scripts" / "hand_mutants.json"))
    ap.add_argument("--only", type=int, nargs="+", help="run these case numbers only")
    args = ap.parse_args(argv)
    cases = json.loads(Path(args.cases).read_text())
    tests = _tests_map()
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "EHSERVO_COMPILE_NOTICE": "0",
           "PYTHONDONTWRITEBYTECODE": "1"}
    survived = []
    for i, (module, old, new, *why) in enumerate(cases):
        if args.only and i not in args.only:
            continue
        if module not in tests:
            print(f"#{i} {module}: not in scripts/mutation.py TESTS", flush=True)
            return 2
        path = ROOT / "src" / "ehservo" / module
        text = path.read_text()
        if text.count(old) != 1:
            print(f"#{i} {module}: {old!r} occurs {text.count(old)} times (needs 1)", flush=True)
            return 2
        stat = path.stat()
        try:
            path.write_text(text.replace(old, new))
            run = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-n", "0",
                                  *tests[module]], cwd=ROOT, env=env, capture_output=True, text=True)
        finally:
            path.write_text(text)
            os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        failed = [line for line in run.stdout.splitlines() if line.startswith("FAILED")][:1]
        status = "killed" if run.returncode != 0 else (why[0] if why else "SURVIVED")
        if run.returncode == 0 and not why:
            survived.append(i)
        print(f"#{i} {module}: {status}: {old!r} -> {new!r} {' '.join(failed)}", flush=True)
    print(f"survived: {survived}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
