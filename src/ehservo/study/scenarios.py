"""Scenario files: the paper's study (or a user's) as data.

A scenario file is TOML. It names the controllers to compare, the cases (a
plant, a reference, the timing), the tables of the report in the paper's layout
and the paper's published numbers for each case. ``ehservo reproduce`` runs it;
the packaged ``ehservo/study/data/paper.toml`` declares Fig. 8 (a)-(f) and Fig. 10 /
Tables 3-4 of Gao et al., Machines 2023, 11(6), 623. The format is described in
``docs/reproduce.md``; in short::

    format = 1
    title = "..."
    tuned = "package"            # base gains: "package" (data/tuned.toml), "none", or a file

    [defaults]                   # optional: defaults of every case
    duration = "10s"             # times and lengths always carry a unit
    ts = "1ms"
    controllers = ["smc", "dsvsc"]

    [controllers.smc]            # optional: label -> kind and gain overrides
    kind = "smc"
    gains = { eps = 100.0 }

    [claims]                     # optional: who plays the paper's SMC and DSVSC, tolerances
    smc = "smc"
    dsvsc = "dsvsc"

    [[case]]
    id = "fig8a"
    label = "(a)"
    figure = "Fig. 8(a)"
    study = "simulation"         # or "bench" (default: "bench" for the bench plant)
    plant = "linear3"            # or { kind = "bench", parameters = {...}, bench = {...} }
    reference = "sine:amp=20mm,omega=0.4pi"
    [case.gains.smc]             # optional: per-case gain override
    k = 50.0
    [case.paper.dsvsc]           # the paper's published values for this case
    phase_lag = "0.005deg"
    amplitude_error_pct = 0.1

    [[table]]                    # a table of the report in the paper's layout
    id = "table3"
    title = "Table 3 ..."
    cases = ["g1_sine", "g2_sine", "g3_sine"]
    metrics = ["amplitude_attenuation_pct", "phase_lag"]

Every problem is a ``ValueError`` with one line ``FILE: KEY: PROBLEM``, e.g.
``paper.toml: case.fig8a.duration: '10' has no unit; write e.g. 5ms or 1s``.
Nothing is simulated here: :func:`load_scenarios` only reads and checks.

Examples
--------
>>> s = load_scenarios()
>>> [c.id for c in s.cases][:3]
['fig8a', 'fig8b', 'fig8c']
>>> s.case("fig8a").reference
Sine(amplitude=0.02, omega=1.2566370614359172, phase=0.0, offset=0.0)
>>> round(s.case("g1_step").paper["dsvsc"]["rise_time_abs_s"], 3)
2.064
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterator, Mapping

from ehservo.analysis.select import reference_kind
from ehservo.analysis.vocabulary import METRICS, MetricDef
from ehservo.sim.daq import Daq
from ehservo.sim.simulation import default_daq
from ehservo.sim.estimators import ESTIMATORS, Estimator, make_estimator
from ehservo.model.base import Plant
from ehservo.model.registry import PLANTS, make_plant, plant_from_dict
from ehservo.sim.signals import Reference, parse_reference
from ehservo.core.units import parse_quantity
from ehservo.core.toml import parse_toml, read_text, read_toml

__all__ = [
    "FORMAT",
    "ControllerSpec",
    "Case",
    "TableSpec",
    "ClaimSettings",
    "ScenarioSet",
    "load_scenarios",
    "parse_scenarios",
    "packaged_scenarios_path",
    "TunedEntry",
    "load_tuned",
    "write_tuned",
    "packaged_tuned_path",
]

#: version of the scenario-file format this module reads
FORMAT = 1

_STUDIES = ("simulation", "bench")


# --------------------------------------------------------------------------- metric vocabulary
# (ehservo.analysis.vocabulary.METRICS): the keys a scenario file may give the paper's values under
_PAPER_KEYS: Mapping[str, MetricDef] = MappingProxyType(
    {m.paper_key: m for m in METRICS.values() if m.paper_key is not None}
)
# a table may name a metric by its JSON key or by its paper key
_TABLE_KEYS: Mapping[str, str] = MappingProxyType(
    {**{k: k for k in METRICS}, **{m.paper_key: m.key for m in METRICS.values() if m.paper_key}}
)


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
        Seed of the sensor noise.
    band : float
        Settling band as a fraction of the step (the paper's Delta = 0.05).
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
    phase_unchanged_deg: float = 0.05
    time_unchanged_s: float = 0.005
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

    def case(self, case_id: str) -> Case:
        """The case with this id (``KeyError`` if none)."""
        for c in self.cases:
            if c.id == case_id:
                return c
        raise KeyError(case_id)

    def select(self, ids: list[str]) -> "ScenarioSet":
        """The same set restricted to some cases (tables keep the cases that remain)."""
        known = [c.id for c in self.cases]
        unknown = [i for i in ids if i not in known]
        if unknown:
            raise ValueError(f"--cases: unknown case(s) {', '.join(unknown)}; known: {', '.join(known)}")
        cases = tuple(c for c in self.cases if c.id in ids)
        tables = []
        for t in self.tables:
            kept = tuple(i for i in t.cases if i in ids)
            if kept:
                tables.append(TableSpec(t.id, t.title, kept, t.metrics, t.note))
        used = {label for c in cases for label in c.controllers}
        controllers = {k: v for k, v in self.controllers.items() if k in used}
        return ScenarioSet(self.source, self.title, self.description, self.tuned, controllers, cases,
                           tuple(tables), self.claims, self.text)


# --------------------------------------------------------------------------- loading
class _Ctx:
    """Error context: the file name, for ``FILE: KEY: PROBLEM`` messages."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, problem: str) -> ValueError:
        return ValueError(f"{self.source}: {key}: {' '.join(str(problem).split())}")


def packaged_scenarios_path() -> Path:
    """Path of the packaged ``paper.toml``."""
    return Path(str(resources.files("ehservo.study") / "data" / "paper.toml"))


def load_scenarios(path: str | Path | None = None) -> ScenarioSet:
    """Read and check a scenario file (default: the packaged paper study).

    Parameters
    ----------
    path : str or Path, optional
        The TOML file; ``None`` reads ``ehservo/study/data/paper.toml``.

    Returns
    -------
    ScenarioSet

    Raises
    ------
    ValueError
        One line ``FILE: KEY: PROBLEM`` for an unreadable file, invalid TOML,
        an unknown or missing key, a value without unit, an unknown plant,
        controller or metric, a duplicate case id ...
    """
    path = packaged_scenarios_path() if path is None else Path(path)
    text = read_text(path)
    data = parse_toml(text, path)
    return parse_scenarios(data, source=str(path), base_dir=path.parent, text=text)


_TOP_KEYS = ("format", "title", "description", "tuned", "defaults", "controllers", "claims", "case",
             "table")
_DEFAULT_KEYS = ("duration", "ts", "controllers", "seed", "band", "plant", "estimator", "daq")
_CASE_KEYS = ("id", "title", "label", "figure", "study", "plant", "reference", "duration", "ts",
              "controllers", "gains", "paper", "estimator", "daq", "seed", "band")
_TABLE_KEYS_ALLOWED = ("id", "title", "cases", "metrics", "note")


def _unknown(ctx: _Ctx, where: str, table: Mapping[str, Any], allowed) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ctx.error(f"{prefix}{unknown[0]}", f"unknown key; known keys here: {', '.join(allowed)}")


def _table(ctx: _Ctx, key: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ctx.error(key, f"must be a table (got {type(value).__name__})")
    return value


def _string(ctx: _Ctx, key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ctx.error(key, f"must be a string (got {value!r})")
    return value


def _entries(ctx, kind: str, raws: list, allowed) -> Iterator[tuple[Mapping, str, str]]:
    """Check an array of tables ``[[kind]]``: each a table with a unique ``id`` and known keys.

    Yields ``(raw table, id, "kind.id")``.
    """
    seen: set[str] = set()
    for i, raw in enumerate(raws):
        if not isinstance(raw, Mapping):
            raise ctx.error(f"{kind}[{i}]", f"must be a table ([[{kind}]])")
        if "id" not in raw:
            raise ctx.error(f"{kind}[{i}].id", f"missing; every {kind} needs an id")
        ident = _identifier(ctx, f"{kind}[{i}].id", raw["id"])
        where = f"{kind}.{ident}"
        if ident in seen:
            raise ctx.error(f"{where}.id", f"duplicate {kind} id")
        seen.add(ident)
        _unknown(ctx, where, raw, allowed)
        yield raw, ident, where


def _identifier(ctx: _Ctx, key: str, value: Any) -> str:
    text = _string(ctx, key, value)
    if not text or not all(ch.isalnum() or ch in "_-" for ch in text):
        raise ctx.error(key, f"must be a non-empty name of letters, digits, '_' or '-' (got {text!r})")
    return text


def _time(ctx: _Ctx, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, str):
        raise ctx.error(key, f"must be a string with a unit, e.g. '10s' or '1ms' (got {value!r})")
    try:
        seconds = parse_quantity(value, "time", name=key.rsplit(".", 1)[-1])
    except ValueError as exc:
        raise ctx.error(key, str(exc).split(": ", 1)[-1]) from None
    if not seconds > 0:
        raise ctx.error(key, f"must be > 0 (got {value!r})")
    return seconds


def _number(ctx: _Ctx, key: str, value: Any, *, low: float | None = None, high: float | None = None,
            integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        kind = "an integer" if integer else "a number"
        raise ctx.error(key, f"must be {kind} (got {value!r})")
    if not math.isfinite(value):
        raise ctx.error(key, f"must be finite (got {value!r})")
    if low is not None and not value > low:
        raise ctx.error(key, f"must be > {low} (got {value!r})")
    if high is not None and not value < high:
        raise ctx.error(key, f"must be < {high} (got {value!r})")
    return value


def _labels(ctx: _Ctx, key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise ctx.error(key, f"must be a non-empty list of controller labels (got {value!r})")
    labels = tuple(_identifier(ctx, f"{key}[{i}]", v) for i, v in enumerate(value))
    if len(set(labels)) != len(labels):
        raise ctx.error(key, f"names a controller twice ({', '.join(labels)})")
    return labels


def _plant(ctx: _Ctx, key: str, value: Any) -> Plant:
    if isinstance(value, str):
        if value not in PLANTS:
            raise ctx.error(key, f"unknown plant {value!r}; known: {', '.join(sorted(PLANTS))}")
        return make_plant(value)
    table = _table(ctx, key, value)
    if "kind" not in table:
        raise ctx.error(f"{key}.kind", f"missing; one of {', '.join(sorted(PLANTS))}")
    if table["kind"] not in PLANTS:
        raise ctx.error(f"{key}.kind", f"unknown plant {table['kind']!r}; known: {', '.join(sorted(PLANTS))}")
    try:
        return plant_from_dict(dict(table), source=key)
    except (TypeError, ValueError) as exc:  # the message already starts with the key
        raise ValueError(f"{ctx.source}: {' '.join(str(exc).split())}") from None


def _estimator(ctx: _Ctx, key: str, value: Any) -> Estimator:
    if isinstance(value, str):
        kind, options = value, {}
    else:
        table = _table(ctx, key, value)
        _unknown(ctx, key, table, ("kind", "options"))
        kind = table.get("kind")
        options = _table(ctx, f"{key}.options", table.get("options", {}))
    if kind not in ESTIMATORS:
        raise ctx.error(key, f"unknown estimator {kind!r}; known: {', '.join(sorted(ESTIMATORS))}")
    try:
        return make_estimator(kind, dict(options))
    except (TypeError, ValueError) as exc:
        raise ctx.error(key, str(exc)) from None


def _daq(ctx: _Ctx, key: str, value: Any, plant: Plant) -> Daq:
    """``'ideal'``, ``'bench'``, or a table of the fields that differ from the plant's own DAQ."""
    if value == "ideal":
        return Daq()
    if value == "bench":
        return Daq.bench()
    if isinstance(value, str):
        raise ctx.error(key, f"must be 'ideal', 'bench' or a table of Daq fields (got {value!r})")
    table = _table(ctx, key, value)
    try:
        return Daq.from_dict({**default_daq(plant).to_dict(), **table}, source=key)
    except (TypeError, ValueError) as exc:
        text = str(exc)
        raise (ValueError(f"{ctx.source}: {text}") if text.startswith(key) else ctx.error(key, text)) from None


def _paper_values(ctx: _Ctx, key: str, value: Any, reference: Reference) -> dict[str, float]:
    table = _table(ctx, key, value)
    kind = reference_kind(reference) or "step"
    out: dict[str, float] = {}
    for name, raw in table.items():
        where = f"{key}.{name}"
        metric = _PAPER_KEYS.get(name)
        if metric is None:
            raise ctx.error(where, f"unknown metric; known: {', '.join(_PAPER_KEYS)}")
        if metric.applies not in ("any", kind):
            raise ctx.error(where, f"is a {metric.applies} metric, but the case's reference is a {kind}")
        if metric.quantity is None:
            out[metric.key] = float(_number(ctx, where, raw))
            continue
        if not isinstance(raw, str):
            unit = _EXAMPLE_UNIT.get(metric.quantity, "")
            raise ctx.error(where, f"needs a unit: write it as a string such as '{raw!r}{unit}' (got {raw!r})")
        try:
            si = parse_quantity(raw, metric.quantity, name=name)
        except ValueError as exc:
            raise ctx.error(where, str(exc).split(": ", 1)[-1]) from None
        out[metric.key] = si * metric.to_json
    return out


_EXAMPLE_UNIT = {"length": "mm", "time": "s", "angle": "deg", "voltage": "V"}


def _gains(ctx: _Ctx, key: str, value: Any) -> dict[str, Any]:
    table = _table(ctx, key, value)
    out: dict[str, Any] = {}
    for name, raw in table.items():
        if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
            raise ctx.error(f"{key}.{name}", f"must be a number or a string (got {raw!r})")
        out[name] = raw
    return out


def parse_scenarios(data: Mapping[str, Any], *, source: str = "scenarios",
                    base_dir: Path | None = None, text: str = "") -> ScenarioSet:
    """Check the parsed TOML of a scenario file and build the :class:`ScenarioSet`.

    Parameters
    ----------
    data : Mapping
        The TOML document as read by ``tomllib``.
    source : str
        Name used in error messages (the file path).
    base_dir : Path, optional
        Folder against which a relative ``tuned`` path is resolved.
    text : str
        The file's text, kept for the report.

    Raises
    ------
    ValueError
        ``SOURCE: KEY: PROBLEM`` (see :func:`load_scenarios`).
    """
    from ehservo.control import CONTROLLERS

    ctx = _Ctx(source)
    _unknown(ctx, "", data, _TOP_KEYS)
    if "format" not in data:
        raise ctx.error("format", f"missing; write format = {FORMAT} at the top of the file")
    if data["format"] != FORMAT or isinstance(data["format"], bool):
        raise ctx.error("format", f"unsupported format {data['format']!r}; this ehservo reads {FORMAT}")
    title = _string(ctx, "title", data.get("title", "ehservo scenarios"))
    description = _string(ctx, "description", data.get("description", ""))
    tuned = _string(ctx, "tuned", data.get("tuned", "package"))
    if tuned not in ("package", "none"):
        tuned_path = Path(tuned)
        if not tuned_path.is_absolute() and base_dir is not None:
            tuned_path = base_dir / tuned_path
        if not tuned_path.is_file():
            raise ctx.error("tuned", f"no such file {str(tuned_path)!r}; use 'package', 'none' or a path")
        tuned = str(tuned_path)

    defaults = _table(ctx, "defaults", data.get("defaults", {}))
    _unknown(ctx, "defaults", defaults, _DEFAULT_KEYS)

    # controllers: label -> spec
    ctrl_table = _table(ctx, "controllers", data.get("controllers", {}))
    specs: dict[str, ControllerSpec] = {}
    for label, raw in ctrl_table.items():
        where = f"controllers.{label}"
        _identifier(ctx, where, label)
        body = _table(ctx, where, raw)
        _unknown(ctx, where, body, ("kind", "gains"))
        kind = _string(ctx, f"{where}.kind", body.get("kind", label))
        if kind not in CONTROLLERS:
            raise ctx.error(f"{where}.kind", f"unknown controller {kind!r}; known: {', '.join(sorted(CONTROLLERS))}")
        specs[label] = ControllerSpec(label, kind, _gains(ctx, f"{where}.gains", body.get("gains", {})))

    default_controllers = (_labels(ctx, "defaults.controllers", defaults["controllers"])
                           if "controllers" in defaults else ("smc", "dsvsc"))
    default_duration = _time(ctx, "defaults.duration", defaults["duration"]) if "duration" in defaults else 10.0
    default_ts = _time(ctx, "defaults.ts", defaults["ts"]) if "ts" in defaults else 1e-3
    default_seed = int(_number(ctx, "defaults.seed", defaults["seed"], integer=True)) if "seed" in defaults else 0
    default_band = (_number(ctx, "defaults.band", defaults["band"], low=0.0, high=1.0)
                    if "band" in defaults else 0.05)

    raw_cases = data.get("case")
    if raw_cases is None:
        raise ctx.error("case", "missing; declare at least one [[case]]")
    if not isinstance(raw_cases, list) or not raw_cases:
        raise ctx.error("case", "must be an array of tables [[case]] with at least one entry")
    cases: list[Case] = []
    for raw, cid, where in _entries(ctx, "case", raw_cases, _CASE_KEYS):

        def pick(name: str, _raw=raw):
            return _raw[name] if name in _raw else defaults.get(name)

        if pick("plant") is None:
            raise ctx.error(f"{where}.plant", f"missing; one of {', '.join(sorted(PLANTS))}")
        plant = _plant(ctx, f"{where}.plant", pick("plant"))
        if "reference" not in raw:
            raise ctx.error(f"{where}.reference", "missing; e.g. 'sine:amp=20mm,omega=0.4pi'")
        ref_text = _string(ctx, f"{where}.reference", raw["reference"])
        try:
            reference = parse_reference(ref_text)
        except ValueError as exc:
            raise ctx.error(f"{where}.reference", str(exc)) from None
        duration = _time(ctx, f"{where}.duration", raw["duration"]) if "duration" in raw else default_duration
        ts = _time(ctx, f"{where}.ts", raw["ts"]) if "ts" in raw else default_ts
        steps = duration / ts
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 2:
            raise ctx.error(f"{where}.ts", f"{ts!r} s does not divide the duration {duration!r} s into whole periods")
        if reference.kind != "sine" and not reference.at < duration:
            raise ctx.error(f"{where}.reference", f"the step at {reference.at!r} s is not inside the run of "
                                                  f"{duration!r} s")
        study = raw.get("study", "bench" if plant.name == "bench" else "simulation")
        if study not in _STUDIES:
            raise ctx.error(f"{where}.study", f"must be one of {', '.join(_STUDIES)} (got {study!r})")
        controllers = (_labels(ctx, f"{where}.controllers", raw["controllers"]) if "controllers" in raw
                       else default_controllers)
        for label in controllers:
            if label not in specs:
                if label not in CONTROLLERS:
                    raise ctx.error(f"{where}.controllers", f"unknown controller {label!r}: declare "
                                    f"[controllers.{label}] with a kind, or use one of "
                                    f"{', '.join(sorted(CONTROLLERS))}")
                specs[label] = ControllerSpec(label, label, {})
        gains_table = _table(ctx, f"{where}.gains", raw.get("gains", {}))
        gains: dict[str, dict[str, Any]] = {}
        for label, g in gains_table.items():
            if label not in controllers:
                raise ctx.error(f"{where}.gains.{label}", f"not a controller of this case "
                                                          f"({', '.join(controllers)})")
            gains[label] = _gains(ctx, f"{where}.gains.{label}", g)
        paper_table = _table(ctx, f"{where}.paper", raw.get("paper", {}))
        paper: dict[str, dict[str, float]] = {}
        for label, values in paper_table.items():
            if label not in controllers:
                raise ctx.error(f"{where}.paper.{label}", f"not a controller of this case "
                                                          f"({', '.join(controllers)})")
            paper[label] = _paper_values(ctx, f"{where}.paper.{label}", values, reference)
        estimator = (_estimator(ctx, f"{where}.estimator", pick("estimator"))
                     if pick("estimator") is not None else None)
        daq = _daq(ctx, f"{where}.daq", pick("daq"), plant) if pick("daq") is not None else None
        seed = int(_number(ctx, f"{where}.seed", raw["seed"], integer=True)) if "seed" in raw else default_seed
        band = _number(ctx, f"{where}.band", raw["band"], low=0.0, high=1.0) if "band" in raw else default_band
        cases.append(Case(
            id=cid,
            title=_string(ctx, f"{where}.title", raw.get("title", f"{cid}: {ref_text} on {plant.name}")),
            label=_string(ctx, f"{where}.label", raw.get("label", cid)),
            figure=_string(ctx, f"{where}.figure", raw.get("figure", "")),
            study=study, plant=plant, reference=reference, reference_text=ref_text,
            duration=float(duration), ts=float(ts), controllers=controllers,
            gains=MappingProxyType(gains), paper=MappingProxyType(paper),
            estimator=estimator, daq=daq, seed=seed, band=float(band),
        ))

    raw_tables = data.get("table", [])
    if not isinstance(raw_tables, list):
        raise ctx.error("table", "must be an array of tables [[table]]")
    case_ids = {case.id for case in cases}
    tables: list[TableSpec] = []
    for raw, tid, where in _entries(ctx, "table", raw_tables, _TABLE_KEYS_ALLOWED):
        for req in ("cases", "metrics"):
            if req not in raw:
                raise ctx.error(f"{where}.{req}", "missing")
        tcases = raw["cases"]
        if not isinstance(tcases, list) or not tcases:
            raise ctx.error(f"{where}.cases", "must be a non-empty list of case ids")
        for j, cid in enumerate(tcases):
            if cid not in case_ids:
                raise ctx.error(f"{where}.cases[{j}]", f"unknown case {cid!r}")
        tmetrics = raw["metrics"]
        if not isinstance(tmetrics, list) or not tmetrics:
            raise ctx.error(f"{where}.metrics", "must be a non-empty list of metric names")
        keys = []
        for j, name in enumerate(tmetrics):
            if name not in _TABLE_KEYS:
                raise ctx.error(f"{where}.metrics[{j}]", f"unknown metric {name!r}; known: "
                                                        f"{', '.join(METRICS)}")
            keys.append(_TABLE_KEYS[name])
        tables.append(TableSpec(tid, _string(ctx, f"{where}.title", raw.get("title", tid)),
                                tuple(tcases), tuple(keys), _string(ctx, f"{where}.note", raw.get("note", ""))))

    claims_table = _table(ctx, "claims", data.get("claims", {}))
    allowed = ("smc", "dsvsc", "phase_unchanged", "time_unchanged", "relative_unchanged", "chatter_index",
               "chatter_ratio")
    _unknown(ctx, "claims", claims_table, allowed)
    kw: dict[str, Any] = {}
    for role in ("smc", "dsvsc"):
        if role in claims_table:
            kw[role] = _identifier(ctx, f"claims.{role}", claims_table[role])
    if "phase_unchanged" in claims_table:
        raw = claims_table["phase_unchanged"]
        if not isinstance(raw, str):
            raise ctx.error("claims.phase_unchanged", f"needs a unit, e.g. '0.05deg' (got {raw!r})")
        try:
            kw["phase_unchanged_deg"] = parse_quantity(raw, "angle", name="phase_unchanged") * 180.0 / math.pi
        except ValueError as exc:
            raise ctx.error("claims.phase_unchanged", str(exc).split(": ", 1)[-1]) from None
    if "time_unchanged" in claims_table:
        kw["time_unchanged_s"] = _time(ctx, "claims.time_unchanged", claims_table["time_unchanged"])
    if "relative_unchanged" in claims_table:
        kw["relative_unchanged"] = float(_number(ctx, "claims.relative_unchanged",
                                                 claims_table["relative_unchanged"], low=0.0))
    if "chatter_index" in claims_table:
        kw["chatter_index"] = float(_number(ctx, "claims.chatter_index", claims_table["chatter_index"],
                                            low=0.0, high=1.0))
    if "chatter_ratio" in claims_table:
        kw["chatter_ratio"] = float(_number(ctx, "claims.chatter_ratio", claims_table["chatter_ratio"],
                                            low=0.0))
    claims = ClaimSettings(**kw)

    used = {label for c in cases for label in c.controllers}
    return ScenarioSet(
        source=source, title=title, description=description, tuned=tuned,
        controllers=MappingProxyType({k: v for k, v in specs.items() if k in used}),
        cases=tuple(cases), tables=tuple(tables), claims=claims, text=text,
    )


# --------------------------------------------------------------------------- tuned gains
@dataclass(frozen=True)
class TunedEntry:
    """Tuned gains of one controller kind and where they came from.

    Attributes
    ----------
    kind : str
        Controller registry name.
    gains : Mapping
        The gains (a full or partial set; missing ones keep the defaults).
    tuning : Mapping
        The ``[tuning]`` record of ``ehservo tune`` (command, seed, cost ...),
        empty if unknown.
    source : str
        The file the entry was read from.
    """

    kind: str
    gains: Mapping[str, Any]
    tuning: Mapping[str, Any]
    source: str


def packaged_tuned_path() -> Path:
    """Path of the packaged ``tuned.toml`` (GWO-tuned gains)."""
    return Path(str(resources.files("ehservo.study") / "data" / "tuned.toml"))


def load_tuned(path: str | Path | None = None) -> dict[str, TunedEntry]:
    """Read tuned gains: the packaged multi-controller file, or an ``ehservo tune`` output.

    Two layouts are accepted:

    * one table per controller kind (the packaged ``data/tuned.toml``)::

          [smc]
          kind = "smc"
          gains = { c1 = ..., ... }
          [smc.tuning]            # the [tuning] record of `ehservo tune`
          command = "ehservo tune --controller smc ..."

    * the ``tuned.toml`` written by ``ehservo tune`` (``[controller]`` kind and
      gains, ``[tuning]``; its ``[plant]``, ``[estimator]`` and ``[daq]`` tables
      are ignored here: the scenario file decides what is simulated).

    Parameters
    ----------
    path : str or Path, optional
        Default: the packaged file (a missing packaged file gives ``{}``).

    Returns
    -------
    dict
        kind -> :class:`TunedEntry`.

    Raises
    ------
    ValueError
        ``FILE: KEY: PROBLEM`` for malformed files or unknown controllers.
    """
    from ehservo.control import CONTROLLERS

    if path is None:
        path = packaged_tuned_path()
        if not path.is_file():
            return {}
    path = Path(path)
    ctx = _Ctx(str(path))
    data = read_toml(path)
    if "controller" in data and isinstance(data["controller"], Mapping) and "kind" in data["controller"]:
        _unknown(ctx, "", data, ("controller", "tuning", "plant", "estimator", "daq"))
        items = {"controller": {**data["controller"], "tuning": data.get("tuning", {})}}
    else:
        items = data
    out: dict[str, TunedEntry] = {}
    for name, body in items.items():
        body = _table(ctx, name, body)
        _unknown(ctx, name, body, ("kind", "gains", "tuning"))
        if "kind" not in body:
            raise ctx.error(f"{name}.kind", "missing")
        kind = _string(ctx, f"{name}.kind", body["kind"])
        if kind not in CONTROLLERS:
            raise ctx.error(f"{name}.kind", f"unknown controller {kind!r}; known: {', '.join(sorted(CONTROLLERS))}")
        if kind in out:
            raise ctx.error(f"{name}.kind", f"controller {kind!r} appears twice")
        gains = _gains(ctx, f"{name}.gains", body.get("gains", {}))
        tuning = dict(_table(ctx, f"{name}.tuning", body.get("tuning", {})))
        out[kind] = TunedEntry(kind, MappingProxyType(gains), MappingProxyType(tuning), str(path))
    return out


def write_tuned(entries: Mapping[str, TunedEntry], path: str | Path, *, header: str = "") -> Path:
    """Write tuned gains in the multi-controller layout that :func:`load_tuned` reads."""
    import tomli_w

    data = {kind: {"kind": e.kind, "gains": dict(e.gains), **({"tuning": dict(e.tuning)} if e.tuning else {})}
            for kind, e in entries.items()}
    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    path = Path(path)
    path.write_text(text + tomli_w.dumps(data), encoding="utf-8")
    return path
