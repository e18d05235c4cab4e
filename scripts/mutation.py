"""Mutation testing of one module with its own tests (mutmut's mutants; docs/testing.md).

Usage (from the repository root, with the venv's python)::

    python scripts/mutation.py robust/design.py
    python scripts/mutation.py identify/uncertainty.py --out .mutation
    python scripts/mutation.py core/atomic.py --only 12 40    # re-run two mutants
    python scripts/mutation.py core/atomic.py --resume        # go on after an interrupted run
    python scripts/mutation.py --list                         # module -> tests

The mutants are mutmut's (``mutmut.list_mutations`` / ``mutmut.mutate``, the
operators of ``mutmut run``: numbers, comparisons, operators, keywords,
strings, arguments, assignments ...). Each one is written into
``src/ehservo/<MODULE>`` alone, the module's tests (``TESTS`` below, plus the
module's own doctests) are run on it, all of them, and the mutant is
*killed* when one fails (or the run times out: 10 x the clean run + 30 s).
The failing tests are recorded, so one run gives two kill rates: with every
mapped test ("after") and with the tests that existed before issue 25
(``NEW_TESTS`` left out: "before"; a timeout counts for both).

Why not ``mutmut run`` itself: it starts a new interpreter per mutant, and
importing numpy/scipy/numba/dask costs 10-20 s of wall time per mutant on
this (shared, 2-core) machine, hours per module. Here one parent process
imports the third-party packages (and every ehservo module, for the
third-party modules they pull in) once and *forks* a child per mutant; the
child drops every ehservo module (so all are imported from disk, the mutant
included, as in a fresh process) and runs ``pytest.main``. No bytecode is written while
mutants are on disk, and the original file (with its timestamp) is restored
at the end whatever happens, also after an interrupted run
(``<out>/<module>.py.orig``).

Output: ``<out>/<module>.json`` (every mutant: id, line, status with all
tests and before, the first failing tests, diff; survivors marked equivalent
when ``scripts/mutation_equivalent.json`` lists them, with the reason) and
``<out>/<module>.txt`` (the survivors' diffs)::

    kill rate = killed / (mutants - equivalent)

A module that holds ``@njit`` kernels (``control/smc.py``, ``sliding.py``,
``pid.py``, ``analysis/metrics.py`` ...) is refused unless ``NUMBA_DISABLE_JIT=1``
is in the environment: the kernels then run as Python. With the JIT on, the
children would keep the parent's numba cache folder (``core/cache.py`` names
it by a hash of the kernel sources taken once, at import), load the loop
compiled around the *original* kernel from it, and report mutants that never
ran as survivors.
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
#: the grammar's older tests in test_handoff.py (the sources combined, the supports checked)
_GRAMMAR = [*_ROBUST, *(f"tests/test_handoff.py::{t}" for t in (
    "test_uncertainty_sources_combine_the_explicit_one_wins", "test_merged_sources_are_checked_together",
    "test_a_mass_range_parses_exactly_when_every_value_is_positive",
    "test_a_normal_parses_exactly_when_its_truncated_support_is_valid", "test_valid_ranges_still_give_no_failed_rows"))]
# the control kernels run as Python under NUMBA_DISABLE_JIT=1 (module docstring): the closed-loop runs of
# seconds of simulated time are left out, the laws (each compiled step called on hand-made states), the
# checks and the short loops stay
_SMC_LAWS = ["tests/test_mutation_control.py",
             *(f"tests/test_smc.py::{t}" for t in (
                 "test_hurwitz_check_matches_numpy_roots", "test_invalid_gains_raise_naming_the_gain",
                 "test_registry_cli_gains_and_toml", "test_smc_law_gives_the_reaching_law",
                 "test_pack_uses_the_design_model_not_the_plant",
                 "test_finite_time_reaching_then_sliding_dynamics[0.001-None]"))]
_SLIDING = [*_SMC_LAWS, *(f"tests/test_smc.py::{t}" for t in (
    "test_super_twisting_law_and_integrator", "test_integral_smc_starts_on_its_surface", "test_terminal_smc_law"))]
_DSVSC_DESIGN = ["tests/test_mutation_dsvsc.py", "tests/test_mutation_dsvsc_law.py",
                 *(f"tests/test_dsvsc.py::{t}" for t in (
    "test_default_gains_are_the_documented_pole_placement", "test_design_lyapunov_solution_and_ellipsoid_level",
    "test_contains_and_warning_for_steps_inside_and_outside", "test_bad_designs_name_the_violated_condition",
    "test_design_on_random_stable_placements", "test_guaranteed_level_is_the_largest_ellipsoid_inside_the_enforced_slab",
    "test_frozen_hurwitz_interval_matches_an_eigenvalue_scan"))]
_POLES = [*_DSVSC_DESIGN, *(f"tests/test_tuning.py::{t}" for t in (
    "test_dsvsc_parameters_place_the_closed_loop_poles", "test_dsvsc_default_lies_in_the_search_box_and_fixed_parameters"))]
#: the DSVSC's laws (run as Python): the hand cases of test_mutation_dsvsc_law.py, the Lyapunov identity on
#: random states and the 300-sample loop against an independent Python loop. Left out: the 10 s closed-loop
#: runs, the 300-example property tests of the bounds and r (10-40 s each as Python: the hand cases cover
#: their branches) and test_compiled_step_equals_its_python_body (no .py_func without the JIT)
_DSVSC_LAWS = ["tests/test_mutation_dsvsc_law.py", *(f"tests/test_dsvsc.py::{t}" for t in (
    "test_default_gains_are_the_documented_pole_placement", "test_design_lyapunov_solution_and_ellipsoid_level",
    "test_contains_and_warning_for_steps_inside_and_outside", "test_controller_field_validation_and_gain_encodings",
    "test_lyapunov_identity_on_random_states", "test_compiled_loop_matches_an_independent_python_loop",
    "test_paper_gains_on_the_pair_e1_e2_in_si", "test_feedforward_off_is_the_papers_eq26"))]
#: the search spaces (control/space.py): the Parameter maps and checks, the "unless" rule, the declared
#: boxes; and the controller interface, registry and plant defaults (small modules, cheap direct tests)
_SPACE = ["tests/test_mutation_control_api.py", *(f"tests/test_tuning.py::{t}" for t in (
    "test_parameter_round_trip_and_range", "test_parameter_rejects_invalid",
    "test_a_new_controller_is_tunable_from_its_class_declaration", "test_smc_problem_tunes_phi_only_with_a_boundary_layer",
    "test_dsvsc_default_lies_in_the_search_box_and_fixed_parameters"))]
_CONTROL_API = ["tests/test_mutation_control_api.py", *(f"tests/test_smc.py::{t}" for t in (
    "test_registry_cli_gains_and_toml", "test_integral_smc_starts_on_its_surface")),
    "tests/test_mutation_control.py::test_pid_gains_packing_and_checks"]
#: OpenLoop plays back its commands: the short open-loop runs against an ODE solver and a delay
_OPENLOOP = [*_CONTROL_API, "tests/test_plants.py::test_zoh_is_exact_against_an_ode_solver",
             "tests/test_simulation.py::test_delay_shifts_the_applied_command"]
#: the SMC variants' laws as Python (each step on hand-made and random states), checks and packing
_SMC_VARIANTS = ["tests/test_mutation_smc_variants.py",
                 "tests/test_mutation_control_api.py::test_variant_search_boxes_are_the_documented_ones",
                 *(f"tests/test_smc.py::{t}" for t in (
    "test_hurwitz_check_matches_numpy_roots", "test_invalid_gains_raise_naming_the_gain",
    "test_registry_cli_gains_and_toml", "test_super_twisting_law_and_integrator",
    "test_integral_smc_starts_on_its_surface", "test_terminal_smc_law"))]
_PID = ["tests/test_mutation_control.py", "tests/test_simulation.py::test_p_loop_matches_python_control_closed_loop",
        "tests/test_simulation.py::test_p_stability_limit_is_routh_bound",
        "tests/test_simulation.py::test_compiled_loop_equals_plain_python"]

#: the study's chunks, failures, assembly and run_study on a serial executor (robust/study.py)
_STUDY = ["tests/test_mutation_robust_study.py", *(f"tests/test_robust.py::{t}" for t in (
    "test_controller_is_designed_on_the_nominal_model", "test_failed_samples_keep_their_parameters_and_reason",
    "test_a_lost_task_fails_its_samples_and_nothing_else"))]

#: module (under src/ehservo) -> the test files or node ids that guard it
TESTS: dict[str, list[str]] = {
    "core/atomic.py": ["tests/test_mutation_atomic.py", "tests/test_mutation_atomic_files.py",
                       "tests/test_cli_hardening.py::test_atomic_output_cleans_up_on_error_and_keeps_the_old_folder",
                       "tests/test_cli_hardening.py::test_concurrent_outputs_never_mix"],
    "identify/uncertainty.py": ["tests/test_uncertainty_pinned.py",
                                "tests/test_identify_data.py::test_hac_covariance_matches_the_direct_sum"],
    "identify/envelope.py": ["tests/test_envelope.py", "tests/test_mutation_envelope.py"],
    # the identification's cheap parts (no fit): the --bounds grammar and the free parameters
    "identify/parameters.py": ["tests/test_mutation_identify_parameters.py",
                               "tests/test_identify_data.py::test_parse_bounds_units",
                               "tests/test_identify_cli.py::test_signed_bounds_and_units"],
    "identify/structures.py": ["tests/test_mutation_identify_structures.py", *(
        f"tests/test_identify_adequacy.py::{t}" for t in (
            "test_information_criteria_by_hand", "test_rank_puts_adequate_first_then_bic",
            "test_parse_structures_names_and_errors", "test_extensions_add_each_missing_element_once"))],
    "identify/excite.py": ["tests/test_mutation_identify_excite.py",
                           "tests/test_identify_data.py::test_excitation_peak_band_and_ends",
                           "tests/test_identify_data.py::test_excite_cli_writes_reference_and_refuses_beyond_stroke"],
    # the data contract: the reading, checking and writing of records (the end-to-end identify run left out)
    "identify/data.py": ["tests/test_mutation_identify_data.py", *(f"tests/test_identify_data.py::{t}" for t in (
        "test_read_dataset_reads_columns_and_restarts_time", "test_bad_files_name_file_column_row",
        "test_pressures_in_bar_and_too_few_samples", "test_dataset_from_arrays_rejects_length_mismatch",
        "test_headers_with_units_are_read_and_wrong_units_refused"))],
    # the residual tests by hand and against statsmodels; check_record on an injected simulation
    "identify/adequacy.py": ["tests/test_mutation_identify_adequacy.py", *(
        f"tests/test_identify_adequacy.py::{t}" for t in (
            "test_covariances_match_the_direct_sum", "test_whiteness_statistic_is_ljungs_with_statsmodels_acf",
            "test_whiteness_rejects_white_noise_about_one_percent_of_the_time",
            "test_independence_cross_covariance_matches_statsmodels_ccf",
            "test_independence_band_is_the_coloured_variance_of_ljung",
            "test_independence_holds_its_level_for_coloured_residuals",
            "test_independence_detects_a_residual_driven_by_the_input",
            "test_rest_pressures_checked_against_the_model_and_ps"))],
    # the record's simulation on the linear plant (0.1-0.2 s runs), the fit, the DAQ, the sub-steps
    "identify/experiment.py": ["tests/test_mutation_identify_experiment.py",
                               "tests/test_identify_data.py::test_fit_percent_is_matlab_compare"],
    # the model-error part on a duck-typed joint fit (no plant is fitted)
    "identify/model_error.py": ["tests/test_mutation_identify_model_error.py", *(
        f"tests/test_identify_adequacy.py::{t}" for t in (
            "test_block_covariance_is_the_cluster_sandwich", "test_validation_step_is_the_gauss_newton_step"))],
    # the calibration to metric targets with simulate_batch replaced by a recorder (no simulation)
    "identify/calibrate.py": ["tests/test_mutation_identify_calibrate.py",
                              "tests/test_identify.py::test_calibrate_to_metric_targets_recovers_a_valve_gain"],
    # the output-error fit on a closed-form stand-in of simulate_experiment (the plant fits left out)
    "identify/output_error.py": ["tests/test_mutation_identify_output_error.py", *(
        f"tests/test_identify_cli.py::{t}" for t in (
            "test_records_with_different_sample_rates_refused", "test_records_with_different_columns_refused"))],
    # identify's outputs from a hand-built fit result (the CLI's end-to-end runs left out: fits)
    "identify/report.py": ["tests/test_mutation_identify_report.py"],
    "robust/uncertainty.py": _GRAMMAR,
    "robust/design.py": _ROBUST,
    # the rest of robust/ (sixth session): chunks of a few runs on the linear plant, hand-built
    # results, a serial executor in place of Dask (the real clusters of test_robust_dask.py left out)
    "robust/study.py": _STUDY,
    "robust/tuning.py": ["tests/test_mutation_robust_tuning.py", *(f"tests/test_robust_tuning.py::{t}" for t in (
        "test_robust_cost_is_the_statistic_of_independent_runs", "test_sampled_plants_skip_invalid_draws_and_keep_the_type",
        "test_tune_accepts_the_robust_problem", "test_robust_cost_applies_the_nominal_constraints_on_every_plant",
        "test_robust_smc_switching_bound_covers_every_sampled_plant"))],
    "robust/report.py": ["tests/test_mutation_robust_report.py", *(f"tests/test_robust.py::{t}" for t in (
        "test_rbd_fast_finds_the_parameter_a_metric_depends_on", "test_write_study_files_and_worst_case_replays_exactly"))],
    "robust/handoff.py": ["tests/test_mutation_robust_handoff.py", *(f"tests/test_identify_handoff.py::{t}" for t in (
        "test_a_range_parses_back_to_its_bounds", "test_items_of_bench_and_plant_fields_with_their_units",
        "test_unidentifiable_and_impossible_intervals_are_left_out_or_clipped"))],
    # fakes of distributed's Client, LocalCluster and as_completed; the real clusters (seconds each) left out
    "robust/executor.py": ["tests/test_mutation_robust_executor.py"],
    # duck types of the FMU and of simulate_fmu_plant; the real FMUs (a C build each) left out
    "robust/fmu.py": ["tests/test_mutation_robust_fmu.py"],
    "robust/interactive.py": ["tests/test_mutation_robust_interactive.py", *(f"tests/test_interactive.py::{t}" for t in (
        "test_shown_samples_replay_command_and_hover", "test_every_shown_sample_has_a_replay_that_reproduces_it"))],
    # analysis/metrics.py was split (issue 24): step.py, sine.py and _inputs.py share its tests
    **{f"analysis/{name}": ["tests/test_mutation_metrics.py", "tests/test_metrics.py"]
       for name in ("metrics.py", "step.py", "sine.py", "_inputs.py")},
    "control/space.py": _SPACE,
    **{f"control/{name}": _CONTROL_API for name in ("base.py", "registry.py", "defaults.py")},
    "control/openloop.py": _OPENLOOP,
    **{f"control/{name}": _SMC_VARIANTS for name in ("ismc.py", "stsmc.py", "tsmc.py")},
    "control/dsvsc.py": _DSVSC_LAWS,
    "control/dsvsc_design.py": _DSVSC_DESIGN,
    "control/poles.py": _POLES,
    "control/smc.py": _SMC_LAWS,
    "control/sliding.py": _SLIDING,
    "control/pid.py": _PID,
    # the tuner's pruning (issue 23): bounds, stop values and the stopped rows, against unpruned runs
    "optimize/tuning/pruning.py": ["tests/test_tuning_prune.py", "tests/test_mutation_tuning_pruning.py"],
    # the optimizer (issue 23's pruning): the GWO's own tests and the pruned-run identity
    "optimize/gwo.py": ["tests/test_gwo.py", "tests/test_mutation_gwo.py",
                        "tests/test_tuning_prune.py::test_gwo_pruned_run_is_the_unpruned_run",
                        "tests/test_tuning_prune.py::test_gwo_without_prune_calls_fun_without_bound_and_checks_the_flag"],
    # dp54's carried last stage and the spool's acceleration (issue 23, seventh session): the
    # period-level tests (the closed-loop ones run 10-s bench runs, too slow as Python); a sample of
    # the lines changed then: --only with the ids of those lines (docs/testing.md)
    "model/bench_adaptive.py": ["tests/test_bench_fsal.py"],
    "model/bench_equations.py": ["tests/test_bench_fsal.py"],
    # the tuning problem (integrator_used and TUNING_TOL, issue 23): the problem's own tests
    "optimize/tuning/problem.py": ["tests/test_tuning.py", "tests/test_tuning_prune.py",
                                   "tests/test_fmu_plant.py::test_simulate_and_tune_with_the_toy_fmu"],
}

#: test files added by issue 25: a mutant only they kill counts as a survivor of the "before" tests
NEW_TESTS = ("tests/test_mutation_", "tests/test_uncertainty_pinned.py")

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
    status: str  # with every mapped test: "killed", "timeout", "survived" or "equivalent"
    before: str  # with the tests that existed before issue 25 alone (same values)
    diff: str
    reason: str = ""  # why it is equivalent
    failed: tuple[str, ...] = ()  # the first failing tests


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
    killed_before: int
    kill_rate_before: float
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


class _Failures:
    """pytest plugin of the child: the node ids that failed, written to ``path`` at session end."""

    def __init__(self, path: str) -> None:
        self.path, self.failed = path, set()

    def pytest_runtest_logreport(self, report) -> None:
        if report.failed:
            self.failed.add(report.nodeid)

    def pytest_collectreport(self, report) -> None:
        if report.failed:
            self.failed.add(f"collect:{report.nodeid}")

    def pytest_sessionfinish(self, session, exitstatus) -> None:
        with open(self.path, "w", encoding="utf-8") as fh:
            json.dump({"failed": sorted(self.failed), "status": int(exitstatus)}, fh)
        os._exit(0)  # skip pytest's unconfigure (seconds on a loaded machine): nothing to keep


def _ehservo_modules() -> set[str]:
    """Every loaded ehservo module: the child drops them all, so all are imported from disk.

    Dropping only the mutated module and the modules that hold one of its
    functions, classes or modules (what this runner did before the fourth
    session) missed modules that hold something of it inside a container: the
    tuning problem's ``CONTROLLERS`` (a dict of the controller classes) kept the
    original ``DSVSC`` class with the original ``DSVSC_SPACE`` and ``dsvsc_gains``
    of ``control/poles.py``, so a mutant of ``hydraulic_poles`` never ran in the
    tuning tests and survived. Re-importing every ehservo module costs about
    0.6 s per child (the third-party packages stay imported).
    """
    return {name for name in sys.modules if name == "ehservo" or name.startswith("ehservo.")}


def _quiet_hypothesis() -> None:
    """Hypothesis in a child: no shrinking and no example database.

    A mutant that fails a property test would otherwise be shrunk to a minimal
    example (seconds to minutes; only the failure matters here), and the failing
    examples of mutants would be saved to ``.hypothesis`` and replayed by every
    later run. ``derandomize``: each mutant meets the same examples.
    """
    try:
        from hypothesis import Phase, settings
    except ImportError:
        return
    settings.register_profile("mutation", database=None, derandomize=True,
                              phases=(Phase.explicit, Phase.generate))
    settings.load_profile("mutation")


def _run_tests(args: list[str], timeout: float, forget: set[str]) -> tuple[str, float, list[str]]:
    """Run pytest on ``args`` in a forked child: (status, seconds, failed node ids).

    ``forget``: the ehservo modules the child drops so that they are imported from disk.
    """
    import tempfile

    fd, report = tempfile.mkstemp(suffix=".json")
    os.close(fd)
    start = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # child
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        try:
            for name in forget:
                sys.modules.pop(name, None)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            import pytest

            _quiet_hypothesis()
            pytest.main(args, plugins=[_Failures(report)])
        finally:
            os._exit(3)  # only reached when the session did not finish
    deadline = start + timeout
    done = 0
    try:
        while True:
            done, _ = os.waitpid(pid, os.WNOHANG)
            if done:
                with open(report, encoding="utf-8") as fh:
                    text = fh.read()
                if not text:
                    return "killed", time.perf_counter() - start, ["crash"]
                data = json.loads(text)
                failed = data["failed"] or ([] if data["status"] in (0, 5) else [f"exit:{data['status']}"])
                return ("killed" if failed else "survived"), time.perf_counter() - start, failed
            if time.perf_counter() > deadline:
                os.kill(pid, signal.SIGKILL)
                done, _ = os.waitpid(pid, 0)
                return "timeout", time.perf_counter() - start, ["timeout"]
            time.sleep(0.05)
    except BaseException:  # interrupted (SIGTERM, Ctrl-C): the child must not go on testing the restored source
        if not done:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        raise
    finally:
        os.unlink(report)


def _is_new(nodeid: str) -> bool:
    return any(nodeid.removeprefix("collect:").startswith(p) for p in NEW_TESTS)


def _warm_ehservo() -> None:
    """Import every ehservo module once in the parent: the third-party modules they use stay loaded.

    The children drop the ehservo modules themselves (:func:`_ehservo_modules`).
    """
    import importlib
    import pkgutil
    import warnings

    import ehservo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for info in pkgutil.walk_packages(ehservo.__path__, "ehservo."):
            if info.name.endswith("__main__"):
                continue  # runs the CLI
            try:
                importlib.import_module(info.name)
            except Exception:  # noqa: BLE001 - a module that cannot load alone is imported by the tests
                pass


def run_module(module: str, out: Path, *, only: list[int] | None = None, resume: bool = False,
               shuffle: int | None = None, extra_tests: list[str] | None = None, limit: int | None = None,
               pause_file: Path | None = None) -> ModuleResult:
    """Mutate ``src/ehservo/<module>`` mutant by mutant; write ``<out>/<slug>.json`` and ``.txt``."""
    from mutmut import ALL, Context, list_mutations, mutate

    if module not in TESTS:
        raise SystemExit(f"error: module: no tests mapped for {module!r}; known: {', '.join(TESTS)}")
    source = SRC / module
    if "@njit" in source.read_text(encoding="utf-8") and os.environ.get("NUMBA_DISABLE_JIT") != "1":
        # the forked children keep the parent's numba cache folder (core/cache.py hashes the kernel
        # sources once, at import): a loop compiled around the original kernel would be loaded
        # from it and the mutant never run, and each mutant would rewrite the cache's index
        raise SystemExit(f"error: {module} holds @njit kernels: run it with NUMBA_DISABLE_JIT=1")
    missing = [t for t in TESTS[module] if not (ROOT / t.split("::")[0]).exists()]
    tests = [t for t in TESTS[module] + list(extra_tests or []) if t not in missing]
    if missing:
        print(f"note: not there, left out: {' '.join(missing)}", file=sys.stderr)
    rel = str(source.relative_to(ROOT))
    args = ["-q", "--tb=no", "-p", "no:cacheprovider", "-n", "0", "-p", "no:randomly", *tests, rel]
    if "@njit" in source.read_text(encoding="utf-8"):
        # the kernels run as Python here: numpy scalars warn on a float overflow (a subnormal l^T x
        # dividing ub) where the compiled kernel silently gives inf, and pyproject.toml turns
        # RuntimeWarnings of ehservo into errors: ignore them for the kernels' module alone
        dotted = "ehservo." + module.removesuffix(".py").replace("/", ".")
        args[:0] = ["-W", f"ignore::RuntimeWarning:{dotted}"]  # -W takes the module name literally
    slug = module.replace("/", "__").removesuffix(".py")
    out.mkdir(parents=True, exist_ok=True)
    backup = out / f"{slug}.py.orig"
    if backup.exists():  # an earlier run was killed while a mutant was on disk
        shutil.copy2(backup, source)
        print(f"restored {source} from {backup}", file=sys.stderr)
    shutil.copy2(source, backup)
    original = source.read_text(encoding="utf-8")
    ids = list_mutations(Context(source=original, mutation_id=ALL, filename=rel, dict_synonyms=[]))
    sys.dont_write_bytecode = True
    os.chdir(ROOT)
    sys.path.insert(0, str(ROOT / "src"))
    os.environ.update(PYTHONPATH=str(ROOT / "src"), EHSERVO_COMPILE_NOTICE="0", PYTHONDONTWRITEBYTECODE="1")
    _warm()
    _warm_ehservo()
    forget = _ehservo_modules()
    start = time.perf_counter()
    status, clean, failed = _run_tests(args, 3600.0, forget)
    if status != "survived":
        raise SystemExit(f"error: the tests fail on the unmutated {module}: {failed[:5]}")
    timeout = 10.0 * clean + 30.0
    results: list[Mutant] = []
    previous = {}
    if only or resume:
        old = out / f"{slug}.json"
        if old.is_file():
            previous = {m["id"]: Mutant(**{**m, "failed": tuple(m["failed"])})
                        for m in json.loads(old.read_text())["results"]}
    # a SIGTERM (or a Ctrl-C of a run started in the background, where SIGINT is ignored) still puts
    # the source back: the handler turns it into SystemExit, so the ``finally`` below runs
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        order = list(enumerate(ids, start=1))
        if shuffle is not None:  # a partial run is then a uniform sample of the mutants
            import random

            random.Random(shuffle).shuffle(order)
        ran = 0
        for number, mid in order:
            if (only and number not in only) or (resume and number in previous) or (
                    limit is not None and ran >= limit):
                if number in previous:
                    results.append(previous[number])
                continue
            while pause_file is not None and pause_file.exists():  # another job takes a timing alone
                time.sleep(2.0)
            ran += 1
            mutated, count = mutate(Context(source=original, mutation_id=mid, filename=rel, dict_synonyms=[]))
            if count == 0:
                continue
            diff = "".join(difflib.unified_diff(original.splitlines(True), mutated.splitlines(True),
                                                fromfile=rel, tofile=rel, n=1))
            source.write_text(mutated, encoding="utf-8")
            got, seconds, failed = _run_tests(args, timeout, forget)
            before = got if got != "killed" or any(not _is_new(f) for f in failed) else "survived"
            reason = _equivalent_reason(module, diff) if got == "survived" else ""
            if reason:
                got = before = "equivalent"
            results.append(Mutant(number, mid.line_number + 1, mid.line.strip(), got, before, diff, reason,
                                  tuple(failed[:3])))
            print(f"{number}/{len(ids)} line {mid.line_number + 1}: {got} (before: {before}) {seconds:.1f} s",
                  file=sys.stderr, flush=True)
            partial = {"module": module, "partial": True, "results": [asdict(m) for m in results]}
            (out / f"{slug}.json").write_text(json.dumps(partial, indent=1) + "\n", encoding="utf-8")
    finally:
        shutil.copy2(backup, source)  # content and timestamp: the original .pyc stays valid
        backup.unlink()
    results.sort(key=lambda m: m.id)
    killed = sum(m.status in ("killed", "timeout") for m in results)
    killed_before = sum(m.before in ("killed", "timeout") for m in results)
    survived = sum(m.status == "survived" for m in results)
    equivalent = sum(m.status == "equivalent" for m in results)
    counted = len(results) - equivalent
    result = ModuleResult(module=module, tests=tests, mutants=len(results), killed=killed, survived=survived,
                          equivalent=equivalent, kill_rate=killed / counted if counted else 1.0,
                          killed_before=killed_before,
                          kill_rate_before=killed_before / counted if counted else 1.0,
                          clean_run_s=round(clean, 1), wall_time_s=round(time.perf_counter() - start, 1),
                          results=results)
    record = {**asdict(result), "partial": len(results) < len(ids), "mutants_total": len(ids)}
    (out / f"{slug}.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    (out / f"{slug}.txt").write_text(_text(result), encoding="utf-8")
    return result


def _text(r: ModuleResult) -> str:
    lines = [f"{r.module}: {r.killed} killed of {r.mutants} mutants, {r.equivalent} equivalent, "
             f"{r.survived} survived: kill rate {100 * r.kill_rate:.1f} % (before issue 25's tests: "
             f"{r.killed_before} killed, {100 * r.kill_rate_before:.1f} %)", f"tests: {' '.join(r.tests)}", ""]
    for m in r.results:
        if m.status in ("survived", "equivalent"):
            tag = f"EQUIVALENT: {m.reason}" if m.reason else "SURVIVED"
            lines += [f"--- mutant {m.id}, line {m.line_number}: {tag}", m.diff.rstrip(), ""]
    return "\n".join(lines) + "\n"


def summary(out: Path) -> str:
    """A markdown table of every module's run in ``out`` and the survivors (docs/testing.md)."""
    rows = ["| module | mutants | killed before | killed after | equivalent | survived | kill rate before | after |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    notes = []
    for path in sorted(out.glob("*.json")):
        d = json.loads(path.read_text(encoding="utf-8"))
        res = d["results"]
        for m in res:  # listed as equivalent after the run
            if m["status"] == "survived" and _equivalent_reason(d["module"], m["diff"]):
                m["status"] = m["before"] = "equivalent"
        eq = sum(m["status"] == "equivalent" for m in res)
        kb = sum(m.get("before", m["status"]) in ("killed", "timeout") for m in res)
        ka = sum(m["status"] in ("killed", "timeout") for m in res)
        sv = sum(m["status"] == "survived" for m in res)
        n = len(res) - eq
        part = f" (sample of {d['mutants_total']})" if d.get("partial") and "mutants_total" in d else \
            (" (partial)" if d.get("partial") else "")
        rows.append(f"| `{d['module']}`{part} | {len(res)} | {kb} | {ka} | {eq} | {sv} | "
                    f"{100 * kb / n:.1f} % | {100 * ka / n:.1f} % |")
        for m in res:
            if m["status"] in ("survived", "equivalent"):
                old, new = _changed(m["diff"])
                reason = m.get("reason") or _equivalent_reason(d["module"], m["diff"])
                tag = f"equivalent: {reason}" if reason else "survived"
                notes.append(f"* `{d['module']}` #{m['id']} line {m['line_number']}: `{old}` -> `{new}` ({tag})")
    return "\n".join(rows + [""] + notes) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("module", nargs="?", help="module under src/ehservo, e.g. robust/design.py")
    parser.add_argument("--out", type=Path, default=ROOT / ".mutation", help="folder of the results")
    parser.add_argument("--only", type=int, nargs="+", help="re-run only these mutant ids (others kept)")
    parser.add_argument("--resume", action="store_true", help="keep the mutants <out> already has, run the rest")
    parser.add_argument("--shuffle", type=int, metavar="SEED",
                        help="run the mutants in a random order (an interrupted run is a uniform sample)")
    parser.add_argument("--limit", type=int, metavar="N",
                        help="run at most N new mutants (with --shuffle: a uniform sample; --resume goes on)")
    parser.add_argument("--pause-file", type=Path, metavar="PATH",
                        help="wait before each mutant while PATH exists (a timing elsewhere needs the cores)")
    parser.add_argument("--list", action="store_true", help="print the module -> tests mapping")
    parser.add_argument("--summary", action="store_true", help="print a markdown table of the runs in --out")
    args = parser.parse_args(argv)
    if args.summary:
        print(summary(args.out), end="")
        return 0
    if args.list or not args.module:
        for module, tests in TESTS.items():
            print(f"{module}: {' '.join(tests)}")
        return 0
    result = run_module(args.module, args.out.resolve(), only=args.only, resume=args.resume, shuffle=args.shuffle,
                        limit=args.limit, pause_file=args.pause_file)
    print(_text(result).splitlines()[0])
    print(f"every mutant: {args.out / (args.module.replace('/', '__').removesuffix('.py') + '.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
