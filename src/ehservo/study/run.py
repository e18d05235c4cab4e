"""The study run: gains per (case, controller), one simulation per pair, the runs' metrics.

Pipeline step 1 of ``ehservo reproduce`` (:mod:`ehservo.study.report`):
``resolve_controllers`` merges tuned gains and overrides, ``run_study``
simulates every case with every compared controller and records a
:class:`RunRecord` with the report's metrics (``ehservo.analysis.vocabulary.METRICS`` keys).

The metric conventions (step times from t0, the ``*_abs_s`` keys, the sine
fit window) are those of :mod:`ehservo.analysis.vocabulary`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from ehservo.analysis.vocabulary import METRICS, complete_metrics, study_metrics
from ehservo.control import Controller, make_controller
from ehservo.study.regime import run_regime
from ehservo.study.scenarios import Case, ScenarioSet
from ehservo.study.tuned import TunedEntry, load_tuned

__all__ = [
    "RunRecord",
    "Study",
    "resolve_controllers",
    "scenario_tuned_gains",
    "run_study",
    "simulate_group",
    "run_metrics",
    "paper_metrics",
    "our_metrics",
    "short_name",
]


@dataclass(frozen=True)
class RunRecord:
    """One simulated (case, controller) pair.

    Attributes
    ----------
    case : Case
    label : str
        Controller label.
    controller : Controller
        The controller simulated (gains resolved).
    gains_source : str
        Where the gains came from (tuned file, overrides).
    result : SimulationResult
        The full record (NaN after a failure).
    failed : bool
        True if the state became non-finite.
    fail_time : float or None
    metrics : dict
        JSON metric key (``analysis.vocabulary.METRICS``) -> value, ``None`` where undefined.
    seed_metrics : tuple of dict
        The metrics of the run with each of the case's noise seeds (the first is
        ``metrics``, the recorded run); one entry when the case has one seed.
    regime : dict
        The run's regime (:func:`ehservo.study.regime.run_regime`).
    """

    case: Case
    label: str
    controller: Controller
    gains_source: str
    result: Any
    failed: bool
    fail_time: float | None
    metrics: Mapping[str, float | None]
    seed_metrics: tuple[Mapping[str, float | None], ...] = ()
    regime: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    """All runs of a scenario file plus what is needed to write the report."""

    scenarios: ScenarioSet
    runs: tuple[RunRecord, ...]
    tuned: Mapping[str, TunedEntry]
    tuned_source: str
    elapsed_s: float
    command: str = "ehservo reproduce"
    robust: tuple = ()   # RobustOutcome per robust-tuning case (ehservo.study.robust_case)

    def run(self, case_id: str, label: str) -> RunRecord | None:
        """The run of a case and controller label, if it exists."""
        for r in self.runs:
            if r.case.id == case_id and r.label == label:
                return r
        return None


def resolve_controllers(scenarios: ScenarioSet, tuned: Mapping[str, TunedEntry]
                        ) -> dict[tuple[str, str], tuple[Controller, str]]:
    """Build every (case, controller label) controller: tuned gains, then overrides.

    Gains are merged in this order (later wins): the gains of the controller's
    kind in ``tuned`` (pass ``{}`` for the controllers' defaults, as a scenario
    file with ``tuned = "none"`` asks), the ``[controllers.LABEL] gains`` of the
    file, the ``[case.gains.LABEL]`` of the case. Returns
    ``{(case id, label): (controller, description of the source)}``.

    Raises
    ------
    ValueError
        ``FILE: KEY: PROBLEM`` when a gain is unknown or invalid.
    """
    out: dict[tuple[str, str], tuple[Controller, str]] = {}
    for case in scenarios.cases:
        for label in case.controllers:
            spec = scenarios.controllers[label]
            merged: dict[str, Any] = {}
            parts = []
            entry = tuned.get(spec.kind)
            if entry is not None:
                merged.update(entry.gains)
                parts.append(f"tuned ({Path(entry.source).name})")
            else:
                parts.append("defaults")
            if spec.gains:
                merged.update(spec.gains)
                parts.append(f"controllers.{label}.gains")
            if label in case.gains:
                merged.update(case.gains[label])
                parts.append(f"case.{case.id}.gains.{label}")
            key = (f"case.{case.id}.gains.{label}" if label in case.gains
                   else f"controllers.{label}.gains" if spec.gains else f"controllers.{label}")
            try:
                ctrl = make_controller(spec.kind, merged)
            except (TypeError, ValueError) as exc:
                base = f" (base gains from {entry.source})" if entry is not None else ""
                raise ValueError(f"{scenarios.source}: {key}: {' '.join(str(exc).split())}{base}") from None
            out[(case.id, label)] = (ctrl, " + ".join(parts))
    return out


def run_metrics(result, case: Case) -> dict[str, float | None]:
    """The report's metrics (``METRICS`` keys) of one run, in JSON units.

    Parameters
    ----------
    result : SimulationResult
    case : Case
        Supplies the reference and the settling band.
    """
    return study_metrics(result.t, result.y, result.u, result.e, case.reference, band=case.band,
                         clamped=result.signals.get("clamped"))


def paper_metrics(case: Case, label: str) -> dict[str, float | None]:
    """The paper's published values of a case and controller, with the derived keys."""
    return complete_metrics(case.paper.get(label, {}), case.reference)


def our_metrics(study: Study, case: Case, label: str, *, seed: int = 0) -> dict[str, float | None]:
    """Our metrics of a case and controller label with the derived keys (``{}`` if failed or absent).

    ``seed`` is the index into the case's noise seeds (the last one for a case
    with fewer seeds; 0 is the recorded run).
    """
    run = study.run(case.id, label)
    if run is None or run.failed:
        return {}
    metrics = run.metrics
    if seed and run.seed_metrics:
        metrics = run.seed_metrics[min(seed, len(run.seed_metrics) - 1)]
    if any(v is None for v in metrics.values()) and all(v is None for v in metrics.values()):
        return {}
    return complete_metrics(metrics, case.reference)


def short_name(case: Case) -> str:
    """The case's name in tables and claims: its figure, else its id."""
    return case.figure or case.id


def simulate_group(plants: Any, controllers: Any, reference: Any, **kw: Any) -> list[tuple[Any, bool, float]]:
    """Simulate runs of one controller kind: ``[(result, failed, fail_time)]``, one per controller.

    ``plants`` is one plant or one per controller. On the bench (expensive, nonlinear) the
    runs go in one ``simulate_batch`` (its parallel range uses both cores); on the linear
    plants (cheap) one run each, so no batch kernel has to be compiled for them.
    """
    from ehservo.sim.simulation import simulate_batch

    ctrls = list(controllers) if isinstance(controllers, (list, tuple)) else [controllers]
    many = isinstance(plants, (list, tuple))
    plist = list(plants) if many else [plants] * len(ctrls)
    if len(ctrls) > 1 and plist[0].name == "bench":
        batch = simulate_batch(plist, ctrls, reference, **kw)
        return [(batch[i], bool(batch.failed[i]), float(batch.fail_time[i])) for i in range(len(ctrls))]
    out = []
    for plant, ctrl in zip(plist, ctrls):
        batch = simulate_batch(plant, ctrl, reference, **kw)
        out.append((batch[0], bool(batch.failed[0]), float(batch.fail_time[0])))
    return out


def scenario_tuned_gains(scenarios) -> tuple[dict, str]:
    """The base gains a scenario file asks for (its ``tuned`` setting) and their source."""
    if scenarios.tuned == "none":
        return {}, "none (controller defaults)"
    if scenarios.tuned == "package":
        return load_tuned(None), "packaged ehservo/study/data/tuned.toml"
    return load_tuned(scenarios.tuned), scenarios.tuned


def run_study(scenarios: ScenarioSet, tuned: Mapping[str, TunedEntry] | None = None, *,
              tuned_source: str = "", progress: Callable[[int, int, str], None] | None = None,
              command: str = "ehservo reproduce", on_run: Callable[[RunRecord], None] | None = None) -> Study:
    """Simulate every case of a scenario set with every compared controller.

    Parameters
    ----------
    scenarios : ScenarioSet
    tuned : Mapping, optional
        kind -> :class:`~ehservo.study.scenarios.TunedEntry`; default: the file named by
        ``scenarios.tuned`` (the packaged ``tuned.toml`` for ``"package"``).
    tuned_source : str
        Description of where ``tuned`` came from (for the report).
    progress : callable, optional
        ``progress(done, total, what)`` after each run.
    command : str
        The command line to print in the report.
    on_run : callable, optional
        ``on_run(record)`` with each :class:`RunRecord` as soon as it is simulated (the
        report starts drawing a case's figure while the next cases run).

    Returns
    -------
    Study
    """
    from ehservo.sim.simulation import default_daq, default_estimator, simulate_batch

    if tuned is None:
        tuned, tuned_source = scenario_tuned_gains(scenarios)
    controllers = resolve_controllers(scenarios, tuned)
    total = len(controllers)
    start = time.perf_counter()
    runs: list[RunRecord] = []
    roles = (scenarios.claims.smc, scenarios.claims.dsvsc)
    for case in scenarios.cases:
        estimator = case.estimator or default_estimator(case.plant)
        daq = case.daq or default_daq(case.plant)
        kw = dict(duration=case.duration, ts=case.ts, estimator=estimator, daq=daq, u_limit=case.u_limit,
                  integrator=case.integrator)
        # the controllers of one kind run in one batch (the batch's parallel range uses both cores)
        groups: dict[str, list[str]] = {}
        for label in case.controllers:
            groups.setdefault(controllers[(case.id, label)][0].name, []).append(label)
        recorded: dict[str, tuple] = {}
        for labels in groups.values():
            ctrls = [controllers[(case.id, label)][0] for label in labels]
            try:
                results = simulate_group(case.plant, ctrls, case.reference, rng=case.seed, log=True, **kw)
            except ValueError as exc:  # a design or packing error: name the file, case and controller
                names = ", ".join(f"{label} ({c.name})" for label, c in zip(labels, ctrls))
                raise ValueError(f"{scenarios.source} [case {case.id}] {names}: {exc}") from None
            recorded.update(zip(labels, results))
        for label in case.controllers:
            ctrl, source = controllers[(case.id, label)]
            result, failed, fail_time = recorded[label]
            metrics = dict.fromkeys(METRICS) if failed else run_metrics(result, case)
            per_seed = [metrics]
            # the other noise seeds serve the claims: only the controllers in the paper's roles run them
            for seed in (case.seeds[1:] if label in roles else ()):
                other = simulate_batch(case.plant, ctrl, case.reference, rng=seed, log=True, **kw)
                per_seed.append(dict.fromkeys(METRICS) if other.failed[0] else run_metrics(other[0], case))
            entry = tuned.get(ctrl.name)
            on_bound = entry.tuning.get("on_bound") if entry is not None and "tuned" in source else None
            limit = None  # the tuning's guaranteed-step constraint, checked again with today's guarantee
            if entry is not None and source == f"tuned ({Path(entry.source).name})":
                limit = next((c.get("limit_m") for c in entry.tuning.get("constraints", []) or []
                              if c.get("name") == "guaranteed_step"), None)
            regime = {} if failed else run_regime(ctrl, case, result, metrics=metrics, on_bound=on_bound,
                                                  step_limit=limit)
            runs.append(RunRecord(case, label, ctrl, source, result, failed,
                                  fail_time if failed else None, metrics, tuple(per_seed), regime))
            if on_run is not None:
                on_run(runs[-1])
            if progress is not None:
                progress(len(runs), total, f"{case.id}/{label}")
    robust = []
    if scenarios.robust:
        from ehservo.study.robust_case import run_robust_case

        for rcase in scenarios.robust:
            try:
                robust.append(run_robust_case(rcase, tuned))
            except ValueError as exc:
                raise ValueError(f"{scenarios.source}: {exc}") from None
    return Study(scenarios, tuple(runs), dict(tuned), tuned_source, time.perf_counter() - start,
                 command, tuple(robust))
