"""The data model of a scenario file (``study/scenarios.py`` reads and checks the TOML).

:class:`ScenarioSet` holds the controllers (:class:`ControllerSpec`), the cases
(:class:`Case`: a plant, a reference, the timing, the paper's published values), the
report's tables (:class:`TableSpec`) and the claim settings (:class:`ClaimSettings`).
Re-exported by :mod:`ehservo.study.scenarios`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ehservo.analysis.select import reference_kind
from ehservo.model.base import Plant
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import Estimator
from ehservo.sim.signals import Reference

__all__ = ["ControllerSpec", "Case", "TableSpec", "ClaimSettings", "ScenarioSet"]


# --------------------------------------------------------------------------- data model
@dataclass(frozen=True)
class ControllerSpec:
    """A compared controller: its label in the report, its kind and gain overrides.

    Attributes
    ----------
    label : str
        Name in the report and in ``case.gains`` / ``case.paper`` tables.
    kind : str
        Controller registry name (``ehservo.control.CONTROLLERS``).
    gains : Mapping
        Gains applied on top of the tuned (or default) gains in every case.
    """

    label: str
    kind: str
    gains: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Case:
    """One case of the study: one plant, one reference, several controllers.

    Attributes
    ----------
    id : str
        Unique identifier (file names, table specs).
    title : str
        Heading in the report.
    label : str
        Row label in the paper-layout tables (``"(a)"``, ``"Group 1"``).
    figure : str
        The paper's figure it reproduces (``"Fig. 8(a)"``), may be empty.
    study : str
        ``"simulation"`` or ``"bench"`` (the claims compare the two).
    plant : Plant
        The simulated plant.
    reference : Reference
        The position reference (SI).
    reference_text : str
        The reference as typed in the file.
    duration, ts : float
        Run length and controller period [s].
    controllers : tuple of str
        Labels of the compared controllers.
    gains : Mapping
        Per-controller gain overrides of this case (label -> gains).
    paper : Mapping
        The paper's values: label -> JSON metric key -> value in the JSON unit.
    estimator : Estimator or None
        State source (``None``: the plant's default).
    daq : Daq or None
        Data-acquisition path (``None``: the plant's default).
    seed : int
        Seed of the sensor noise of the recorded run (the first of ``seeds``).
    band : float
        Settling band as a fraction of the step (the paper's Delta = 0.05).
    u_limit : float or None
        The loop's actuator clamp [V]: ``None`` the design model's ``u0`` (the
        file's ``"10V"`` on Table 1), ``inf`` none (``u_limit = "none"``, the
        paper's simulation regime).
    seeds : tuple of int
        Every sensor-noise seed the case runs with (claims on noisy cases are
        checked on each); ``(seed,)`` unless the file gives ``seeds``.
    integrator : {"dp54", "rk4"} or None
        How a nonlinear plant is integrated (``ehservo.model.integrator``, its
        default settings); ``None``: the library's default.
    """

    id: str
    title: str
    label: str
    figure: str
    study: str
    plant: Plant
    reference: Reference
    reference_text: str
    duration: float
    ts: float
    controllers: tuple[str, ...]
    gains: Mapping[str, Mapping[str, Any]]
    paper: Mapping[str, Mapping[str, float]]
    estimator: Estimator | None = None
    daq: Daq | None = None
    seed: int = 0
    band: float = 0.05
    u_limit: float | None = None
    seeds: tuple[int, ...] = ()
    integrator: str | None = None

    def __post_init__(self) -> None:
        if not self.seeds:
            object.__setattr__(self, "seeds", (int(self.seed),))

    @property
    def regime(self) -> str:
        """``"u <= 10 V"`` or ``"no limit"``: the actuator regime, for labels."""
        if self.u_limit is None:
            return f"|u| <= {self.plant.params.u0:g} V"
        return "no limit" if math.isinf(self.u_limit) else f"|u| <= {self.u_limit:g} V"

    @property
    def kind(self) -> str:
        """``"sine"`` or ``"step"`` (a smoothed step counts as a step)."""
        return reference_kind(self.reference) or "step"


@dataclass(frozen=True)
class TableSpec:
    """A table of the report in the paper's layout: rows metric x case, columns controller x (paper, ours)."""

    id: str
    title: str
    cases: tuple[str, ...]
    metrics: tuple[str, ...]
    note: str = ""


@dataclass(frozen=True)
class ClaimSettings:
    """Which controllers play the paper's SMC and DSVSC, and the tolerances of the verdicts.

    Attributes
    ----------
    smc, dsvsc : str
        Controller labels in the roles of the paper's SMC and DSVSC.
    phase_unchanged_deg : float
        "Phase lag basically unchanged": spread across the sines below this [deg].
    time_unchanged_s : float
        "Rise / settling time unchanged": spread below this [s].
    relative_unchanged : float
        Relative spread below which a metric is "unchanged" (step time claim).
    chatter_index : float
        A chattering index at or above this means the control chatters.
    chatter_ratio : float
        SMC chatters and DSVSC does not: both indices and total variations
        differ by at least this factor, and DSVSC's index is below ``chatter_index``.
    """

    smc: str = "smc"
    dsvsc: str = "dsvsc"
    phase_unchanged_deg: float = 0.001   # one unit of the paper's printed phase lags (0.005 deg)
    time_unchanged_s: float = 0.001      # one unit of the paper's printed times (1.015 s)
    relative_unchanged: float = 0.01
    chatter_index: float = 0.05
    chatter_ratio: float = 2.0


@dataclass(frozen=True)
class ScenarioSet:
    """A whole scenario file, checked.

    Attributes
    ----------
    source : str
        The file it came from (for messages and the report).
    title, description : str
    tuned : str
        ``"package"``, ``"none"`` or the path of a tuned-gains file.
    controllers : Mapping[str, ControllerSpec]
        Every controller label used by a case.
    cases : tuple of Case
    tables : tuple of TableSpec
    claims : ClaimSettings
    text : str
        The file's text (copied into the report).
    robust : tuple of RobustCase
        The ``[[case]]`` entries with ``kind = "robust"`` (nominal- vs robust-tuned
        gains on held-out plants, :mod:`ehservo.study.robust_case`), in file order.
    """

    source: str
    title: str
    description: str
    tuned: str
    controllers: Mapping[str, ControllerSpec]
    cases: tuple[Case, ...]
    tables: tuple[TableSpec, ...]
    claims: ClaimSettings
    text: str = ""
    robust: tuple = ()

    def case(self, case_id: str) -> Case:
        """The case with this id (``KeyError`` if none)."""
        for c in self.cases:
            if c.id == case_id:
                return c
        raise KeyError(case_id)

    def select(self, ids: list[str]) -> "ScenarioSet":
        """The same set restricted to some cases (tables keep the cases that remain)."""
        known = [c.id for c in self.cases] + [c.id for c in self.robust]
        unknown = [i for i in ids if i not in known]
        if unknown:
            raise ValueError(f"--cases: unknown case(s) {', '.join(unknown)}; known: {', '.join(known)}")
        cases = tuple(c for c in self.cases if c.id in ids)
        robust = tuple(c for c in self.robust if c.id in ids)
        tables = []
        for t in self.tables:
            kept = tuple(i for i in t.cases if i in ids)
            if kept:
                tables.append(TableSpec(t.id, t.title, kept, t.metrics, t.note))
        used = {label for c in cases for label in c.controllers}
        controllers = {k: v for k, v in self.controllers.items() if k in used}
        return ScenarioSet(self.source, self.title, self.description, self.tuned, controllers, cases,
                           tuple(tables), self.claims, self.text, robust)
