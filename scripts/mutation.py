"""Mutation testing of one module with its own tests (mutmut's mutants; docs/testing.md).

Usage (from the repository root, with the venv's python)::

    python scripts/mutation.py robust/design.py
    python scripts/mutation.py identify/uncertainty.py --out .mutation
    python scripts/mutation.py core/atomic.py --only 12 40    # re-run two mutants
    python scripts/mutation.py --list                         # module -> tests

The mutants are mutmut's (``mutmut.list_mutations`` / ``mutmut.mutate``, the
operators of ``mutmut run``: numbers, comparisons, operators, keywords,
strings, arguments, assignments ...). Each one is written into
``src/ehservo/<MODULE>`` alone, the module's tests (``TESTS`` below, plus the
module's own doctests) are run on it with ``pytest -x``, and the mutant is
*killed* when they fail or time out (10 x the clean run + 30 s).

Why not ``mutmut run`` itself: it starts a new interpreter per mutant, and
importing numpy/scipy/numba/dask costs 10-20 s of wall time per mutant on
this (shared, 2-core) machine, hours per module. Here one parent process
imports the heavy third-party packages once and *forks* a child per mutant;
the child forgets every ``ehservo`` module and runs ``pytest.main``, so
ehservo (the mutated file included) is imported from disk as in a fresh
process. No bytecode is written while mutants are on disk, and the original
file (with its timestamp) is restored at the end whatever happens, also
after an interrupted run (``<out>/<module>.py.orig``).

Output: ``<out>/<module>.json`` (every mutant: id, line, status, diff; the
survivors marked equivalent when ``scripts/mutation_equivalent.json`` lists
them, with the reason) and ``<out>/<module>.txt`` (the survivors' diffs)::

    kill rate = killed / (mutants - equivalent)

None of the listed modules holds a numba kernel; a mutant of a
``@njit(cache=True)`` kernel would recompile in every child (tens of
seconds): run such a module with ``NUMBA_DISABLE_JIT=1`` in the environment.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "ehservo"
EQUIVALENT_FILE = Path(__file__).with_name("mutation_equivalent.json")

_ROBUST = ["tests/test_mutation_robust.py",
           *(f"tests/test_robust.py::{t}" for t in (
               "test_vary_forms_give_the_stated_distributions", "test_vary_errors_name_the_parameter",
               "test_bench_parameter_needs_the_bench", "test_bench_units_cover_every_numeric_bench_field",
               "test_uniform_range_round_trips", "test_uncertainty_table_and_vary_override",
               "test_static_force_follows_coulomb_force", "test_design_is_the_scipy_sobol_sample_and_repeatable",
               "test_noise_seeds_are_a_design_factor"))]
_CONTROL = ["tests/test_smc.py", "tests/test_dsvsc.py"]

#: module (under src/ehservo) -> the test files or node ids that guard it
TESTS: dict[str, list[str]] = {
    "core/atomic.py": ["tests/test_mutation_atomic.py",
                       "tests/test_cli_hardening.py::test_atomic_output_cleans_up_on_error_and_keeps_the_old_folder",
                       "tests/test_cli_hardening.py::test_concurrent_outputs_never_mix",
                       *(f"tests/test_cli_hardening.py::test_bad_input_table[{i}]" for i in (
                           "23-simulate", "24-simulate", "25-simulate", "26-tune", "27-simulate", "28-reproduce"))],
    "identify/uncertainty.py": ["tests/test_uncertainty_pinned.py",
                                "tests/test_identify_data.py::test_hac_covariance_matches_the_direct_sum"],
    "robust/uncertainty.py": _ROBUST,
    "robust/design.py": _ROBUST,
    "analysis/metrics.py": ["tests/test_mutation_metrics.py", "tests/test_metrics.py"],
    **{f"control/{name}": _CONTROL for name in (
        "base.py", "defaults.py", "dsvsc.py", "dsvsc_design.py", "ismc.py", "openloop.py", "pid.py",
        "poles.py", "registry.py", "sliding.py", "smc.py", "space.py", "stsmc.py", "tsmc.py")},
}

#: third-party packages the parent imports once (children inherit them)
_WARM = ("numpy", "scipy.stats", "scipy.optimize", "scipy.signal", "scipy.linalg", "scipy.integrate",
         "scipy.stats.qmc", "numba", "control", "matplotlib", "click", "rich", "tomli_w", "pyarrow",
         "dask", "distributed", "SALib", "hypothesis", "pytest", "statsmodels.api")


@dataclass(frozen=True)
class Mutant:
    """One mutant and what the tests did to it."""

    id: int
    line_number: int
    line: str
    status: str  # "killed", "timeout", "survived", "equivalent"
    diff: str
    reason: str = ""  # why it is equivalent


@dataclass(frozen=True)
class ModuleResult:
    """Outcome of one module's run."""

    module: str
    tests: list[str]
    mutants: int
    killed: int
    survived: int
    equivalent: int
    kill_rate: float
    clean_run_s: float
    wall_time_s: float
    results: list[Mutant]


def _changed(diff: str) -> tuple[str, str]:
    old = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("-") and not ln.startswith("---")]
    new = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return " ".join(old), " ".join(new)


def _equivalent_reason(module: str, diff: str) -> str:
    """The reason ``scripts/mutation_equivalent.json`` gives for this mutant, or ''."""
    if not EQUIVALENT_FILE.is_file():
        return ""
    old, new = _changed(diff)
    for entry in json.loads(EQUIVALENT_FILE.read_text(encoding="utf-8")).get(module, []):
        if entry["from"].strip() == old and entry["to"].strip() == new:
            return entry["reason"]
    return ""


def _warm() -> None:
    import importlib
    import warnings

    os.environ.setdefault("MPLBACKEND", "Agg")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in _WARM:
            try:
                importlib.import_module(name)
            except ImportError:
                pass


def _run_tests(args: list[str], timeout: float) -> tuple[str, float]:
    """Run pytest on ``args`` in a forked child: ("killed" | "timeout" | "survived", seconds)."""
    start = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # child
        code = 3
        try:
            for name in [m for m in sys.modules if m == "ehservo" or m.startswith("ehservo.")]:
                del sys.modules[name]
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            import pytest

            code = int(pytest.main(args))
        finally:
            os._exit(code)
    deadline = start + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            code = os.waitstatus_to_exitcode(status)
            return ("survived" if code == 0 else "killed"), time.perf_counter() - start
        if time.perf_counter() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return "timeout", time.perf_counter() - start
        time.sleep(0.05)


def run_module(module: str, out: Path, *, only: list[int] | None = None,
               extra_tests: list[str] | None = None) -> ModuleResult:
    """Mutate ``src/ehservo/<module>`` mutant by mutant; write ``<out>/<slug>.json`` and ``.txt``."""
    from mutmut import ALL, Context, list_mutations, mutate

    if module not in TESTS:
        raise SystemExit(f"error: module: no tests mapped for {module!r}; known: {', '.join(TESTS)}")
    source = SRC / module
    missing = [t for t in TESTS[module] if not (ROOT / t.split("::")[0]).exists()]
    tests = [t for t in TESTS[module] + list(extra_tests or []) if t not in missing]
    if missing:
        print(f"note: not there (yet), left out: {' '.join(missing)}", file=sys.stderr)
    args = ["-x", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", "-p", "no:randomly",
            *tests, str(source.relative_to(ROOT))]
    slug = module.replace("/", "__").removesuffix(".py")
    out.mkdir(parents=True, exist_ok=True)
    backup = out / f"{slug}.py.orig"
    if backup.exists():  # an earlier run was killed while a mutant was on disk
        shutil.copy2(backup, source)
        print(f"restored {source} from {backup}", file=sys.stderr)
    shutil.copy2(source, backup)
    original = source.read_text(encoding="utf-8")
    rel = str(source.relative_to(ROOT))
    ids = list_mutations(Context(source=original, mutation_id=ALL, filename=rel, dict_synonyms=[]))
    sys.dont_write_bytecode = True
    os.chdir(ROOT)
    sys.path.insert(0, str(ROOT / "src"))
    os.environ.update(PYTHONPATH=str(ROOT / "src"), EHSERVO_COMPILE_NOTICE="0", PYTHONDONTWRITEBYTECODE="1")
    _warm()
    start = time.perf_counter()
    status, clean = _run_tests(args, timeout=3600.0)
    if status != "survived":
        raise SystemExit(f"error: the tests fail on the unmutated {module}: {' '.join(args)}")
    timeout = 10.0 * clean + 30.0
    results: list[Mutant] = []
    previous = {}
    if only:
        old = out / f"{slug}.json"
        if old.is_file():
            previous = {m["id"]: Mutant(**m) for m in json.loads(old.read_text())["results"]}
    try:
        for number, mid in enumerate(ids, start=1):
            if only and number not in only and number in previous:
                results.append(previous[number])
                continue
            mutated, count = mutate(Context(source=original, mutation_id=mid, filename=rel, dict_synonyms=[]))
            if count == 0:
                continue
            diff = "".join(difflib.unified_diff(original.splitlines(True), mutated.splitlines(True),
                                                fromfile=rel, tofile=rel, n=1))
            source.write_text(mutated, encoding="utf-8")
            got, seconds = _run_tests(args, timeout)
            reason = _equivalent_reason(module, diff) if got == "survived" else ""
            results.append(Mutant(number, mid.line_number + 1, mid.line.strip(),
                                  "equivalent" if reason else got, diff, reason))
            print(f"{number}/{len(ids)} line {mid.line_number + 1}: {results[-1].status} ({seconds:.1f} s)",
                  file=sys.stderr, flush=True)
    finally:
        shutil.copy2(backup, source)  # content and timestamp: the original .pyc stays valid
        backup.unlink()
    killed = sum(m.status in ("killed", "timeout") for m in results)
    survived = sum(m.status == "survived" for m in results)
    equivalent = sum(m.status == "equivalent" for m in results)
    counted = len(results) - equivalent
    result = ModuleResult(module=module, tests=tests, mutants=len(results), killed=killed, survived=survived,
                          equivalent=equivalent, kill_rate=killed / counted if counted else 1.0,
                          clean_run_s=round(clean, 1), wall_time_s=round(time.perf_counter() - start, 1),
                          results=results)
    (out / f"{slug}.json").write_text(json.dumps(asdict(result), indent=1) + "\n", encoding="utf-8")
    (out / f"{slug}.txt").write_text(_text(result), encoding="utf-8")
    return result


def _text(r: ModuleResult) -> str:
    lines = [f"{r.module}: {r.killed} killed of {r.mutants} mutants, {r.equivalent} equivalent, "
             f"{r.survived} survived: kill rate {100 * r.kill_rate:.1f} %", f"tests: {' '.join(r.tests)}", ""]
    for m in r.results:
        if m.status in ("survived", "equivalent"):
            tag = f"EQUIVALENT: {m.reason}" if m.reason else "SURVIVED"
            lines += [f"--- mutant {m.id}, line {m.line_number}: {tag}", m.diff.rstrip(), ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("module", nargs="?", help="module under src/ehservo, e.g. robust/design.py")
    parser.add_argument("--out", type=Path, default=ROOT / ".mutation", help="folder of the results")
    parser.add_argument("--only", type=int, nargs="+", help="re-run only these mutant ids (others kept)")
    parser.add_argument("--list", action="store_true", help="print the module -> tests mapping")
    args = parser.parse_args(argv)
    if args.list or not args.module:
        for module, tests in TESTS.items():
            print(f"{module}: {' '.join(tests)}")
        return 0
    result = run_module(args.module, args.out.resolve(), only=args.only)
    print(_text(result).splitlines()[0])
    print(f"every mutant: {args.out / (args.module.replace('/', '__').removesuffix('.py') + '.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
