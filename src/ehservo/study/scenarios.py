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
Nothing is simulated here: :func:`load_scenarios` only reads and checks. The data
model (``ScenarioSet``, ``Case``, ...) is ``study/scenario_set.py``, re-exported here.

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
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from ehservo.analysis.vocabulary import METRICS
from ehservo.core.toml import parse_toml, read_text
from ehservo.core.units import parse_quantity
from ehservo.model.registry import PLANTS
from ehservo.sim.signals import aliasing_error, parse_reference
from ehservo.study._parse import (TABLE_KEYS, _Ctx, _daq, _entries, _estimator, _gains, _identifier,
                                  _integrator, _labels, _number, _paper_values, _plant, _seed, _seeds, _string,
                                  _table, _time, _u_limit, _unknown)
from ehservo.study.scenario_set import Case, ClaimSettings, ControllerSpec, ScenarioSet, TableSpec
from ehservo.study.tuned import TunedEntry, load_tuned, packaged_tuned_path, write_tuned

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
    "TunedEntry",       # re-exported from ehservo.study.tuned
    "load_tuned",
    "write_tuned",
    "packaged_tuned_path",
]

#: version of the scenario-file format this module reads
FORMAT = 1

_STUDIES = ("simulation", "bench")


# --------------------------------------------------------------------------- loading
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
_DEFAULT_KEYS = ("duration", "ts", "controllers", "seed", "band", "plant", "estimator", "daq",
                 "u_limit", "seeds", "integrator")
_CASE_KEYS = ("id", "kind", "title", "label", "figure", "study", "plant", "reference", "duration", "ts",
              "controllers", "gains", "paper", "estimator", "daq", "seed", "band", "u_limit", "seeds",
              "integrator")

_TABLE_KEYS_ALLOWED = ("id", "title", "cases", "metrics", "note")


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
    ctx = _Ctx(source)
    _unknown(ctx, "", data, _TOP_KEYS)
    if "format" not in data:
        raise ctx.error("format", f"missing; write format = {FORMAT} at the top of the file")
    if data["format"] != FORMAT or isinstance(data["format"], bool):
        raise ctx.error("format", f"unsupported format {data['format']!r}; this ehservo reads {FORMAT}")
    title = _string(ctx, "title", data.get("title", "ehservo scenarios"))
    description = _string(ctx, "description", data.get("description", ""))
    tuned = _parse_tuned_source(ctx, data.get("tuned", "package"), base_dir)
    defaults = _parse_defaults(ctx, _table(ctx, "defaults", data.get("defaults", {})))
    specs = _parse_controllers(ctx, _table(ctx, "controllers", data.get("controllers", {})))
    raw_cases = data.get("case")
    if raw_cases is None:
        raise ctx.error("case", "missing; declare at least one [[case]]")
    if not isinstance(raw_cases, list) or not raw_cases:
        raise ctx.error("case", "must be an array of tables [[case]] with at least one entry")
    from ehservo.study.robust_case import ROBUST_KEYS, ROBUST_KIND, parse_robust_case

    cases, robust = [], []
    for raw, cid, where in _entries(ctx, "case", raw_cases, _CASE_KEYS + tuple(k for k in ROBUST_KEYS if k not in _CASE_KEYS)):
        kind = raw.get("kind", "run")
        if kind == ROBUST_KIND:
            robust.append(parse_robust_case(ctx, raw, cid, where, defaults))
        elif kind == "run":
            _unknown(ctx, where, raw, _CASE_KEYS)
            cases.append(_parse_case(ctx, raw, cid, where, defaults, specs))
        else:
            raise ctx.error(f"{where}.kind", f"must be 'run' (the default) or '{ROBUST_KIND}' (got {kind!r})")
    tables = _parse_tables(ctx, data.get("table", []), {case.id for case in cases})
    claims = _parse_claims(ctx, _table(ctx, "claims", data.get("claims", {})))
    used = {label for c in cases for label in c.controllers}
    return ScenarioSet(
        source=source, title=title, description=description, tuned=tuned,
        controllers=MappingProxyType({k: v for k, v in specs.items() if k in used}),
        cases=tuple(cases), tables=tuple(tables), claims=claims, text=text, robust=tuple(robust),
    )


def _parse_tuned_source(ctx: _Ctx, value: Any, base_dir: Path | None) -> str:
    tuned = _string(ctx, "tuned", value)
    if tuned in ("package", "none"):
        return tuned
    tuned_path = Path(tuned)
    if not tuned_path.is_absolute() and base_dir is not None:
        tuned_path = base_dir / tuned_path
    if not tuned_path.is_file():
        raise ctx.error("tuned", f"no such file {str(tuned_path)!r}; use 'package', 'none' or a path")
    return str(tuned_path)


def _parse_defaults(ctx: _Ctx, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """The ``[defaults]`` table, checked; the values a case inherits (raw plant, estimator, daq)."""
    _unknown(ctx, "defaults", defaults, _DEFAULT_KEYS)
    out: dict[str, Any] = {
        "controllers": (_labels(ctx, "defaults.controllers", defaults["controllers"])
                        if "controllers" in defaults else ("smc", "dsvsc")),
        "duration": _time(ctx, "defaults.duration", defaults["duration"]) if "duration" in defaults else 10.0,
        "ts": _time(ctx, "defaults.ts", defaults["ts"]) if "ts" in defaults else 1e-3,
        "seed": _seed(ctx, "defaults.seed", defaults["seed"]) if "seed" in defaults else 0,
        "band": _number(ctx, "defaults.band", defaults["band"], low=0.0, high=1.0) if "band" in defaults else 0.05,
        "u_limit": _u_limit(ctx, "defaults.u_limit", defaults["u_limit"]) if "u_limit" in defaults else None,
        "seeds": _seeds(ctx, "defaults.seeds", defaults["seeds"]) if "seeds" in defaults else None,
        "integrator": (_integrator(ctx, "defaults.integrator", defaults["integrator"])
                       if "integrator" in defaults else None),
    }
    for name in ("plant", "estimator", "daq"):
        out[name] = defaults.get(name)
    return out


def _parse_controllers(ctx: _Ctx, table: Mapping[str, Any]) -> dict[str, ControllerSpec]:
    """``[controllers.LABEL]``: label -> kind and gain overrides."""
    from ehservo.control import CONTROLLERS

    specs: dict[str, ControllerSpec] = {}
    for label, raw in table.items():
        where = f"controllers.{label}"
        _identifier(ctx, where, label)
        body = _table(ctx, where, raw)
        _unknown(ctx, where, body, ("kind", "gains"))
        kind = _string(ctx, f"{where}.kind", body.get("kind", label))
        if kind not in CONTROLLERS:
            raise ctx.error(f"{where}.kind", f"unknown controller {kind!r}; known: {', '.join(sorted(CONTROLLERS))}")
        specs[label] = ControllerSpec(label, kind, _gains(ctx, f"{where}.gains", body.get("gains", {})))
    return specs


def _case_controllers(ctx: _Ctx, where: str, raw: Mapping[str, Any], defaults: Mapping[str, Any],
                      specs: dict[str, ControllerSpec]) -> tuple[str, ...]:
    """The case's controller labels; a bare registry name becomes a spec of that kind."""
    from ehservo.control import CONTROLLERS

    controllers = (_labels(ctx, f"{where}.controllers", raw["controllers"]) if "controllers" in raw
                   else defaults["controllers"])
    for label in controllers:
        if label not in specs:
            if label not in CONTROLLERS:
                raise ctx.error(f"{where}.controllers", f"unknown controller {label!r}: declare "
                                f"[controllers.{label}] with a kind, or use one of "
                                f"{', '.join(sorted(CONTROLLERS))}")
            specs[label] = ControllerSpec(label, label, {})
    return controllers


def _per_label(ctx: _Ctx, where: str, table: Mapping[str, Any], controllers: tuple[str, ...],
               parse) -> dict[str, Any]:
    """``[case.gains.LABEL]`` / ``[case.paper.LABEL]``: one entry per controller of the case."""
    out: dict[str, Any] = {}
    for label, value in table.items():
        if label not in controllers:
            raise ctx.error(f"{where}.{label}", f"not a controller of this case ({', '.join(controllers)})")
        out[label] = parse(f"{where}.{label}", value)
    return out


def _parse_case(ctx: _Ctx, raw: Mapping[str, Any], cid: str, where: str, defaults: Mapping[str, Any],
                specs: dict[str, ControllerSpec]) -> Case:
    """One ``[[case]]``: plant, reference, timing, regime, controllers, gains, the paper's values."""
    def pick(name: str):
        return raw[name] if name in raw else defaults.get(name)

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
    duration = _time(ctx, f"{where}.duration", raw["duration"]) if "duration" in raw else defaults["duration"]
    ts = _time(ctx, f"{where}.ts", raw["ts"]) if "ts" in raw else defaults["ts"]
    steps = duration / ts
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 2:
        raise ctx.error(f"{where}.ts", f"{ts!r} s does not divide the duration {duration!r} s into whole periods")
    if (alias := aliasing_error(reference, ts)) is not None:
        raise ctx.error(f"{where}.reference", alias)
    if reference.kind != "sine" and not reference.at < duration:
        raise ctx.error(f"{where}.reference", f"the step at {reference.at!r} s is not inside the run of "
                                              f"{duration!r} s")
    study = raw.get("study", "bench" if plant.name == "bench" else "simulation")
    if study not in _STUDIES:
        raise ctx.error(f"{where}.study", f"must be one of {', '.join(_STUDIES)} (got {study!r})")
    controllers = _case_controllers(ctx, where, raw, defaults, specs)
    gains = _per_label(ctx, f"{where}.gains", _table(ctx, f"{where}.gains", raw.get("gains", {})), controllers,
                       lambda key, g: _gains(ctx, key, g))
    paper = _per_label(ctx, f"{where}.paper", _table(ctx, f"{where}.paper", raw.get("paper", {})), controllers,
                       lambda key, v: _paper_values(ctx, key, v, reference))
    estimator = (_estimator(ctx, f"{where}.estimator", pick("estimator"))
                 if pick("estimator") is not None else None)
    daq = _daq(ctx, f"{where}.daq", pick("daq"), plant) if pick("daq") is not None else None
    seed = _seed(ctx, f"{where}.seed", raw["seed"]) if "seed" in raw else defaults["seed"]
    seeds = _seeds(ctx, f"{where}.seeds", raw["seeds"]) if "seeds" in raw else defaults["seeds"]
    if seeds is not None and "seed" in raw and seeds[0] != seed:
        raise ctx.error(f"{where}.seeds", f"the first seed is the recorded run's: must be seed = {seed}")
    if seeds is not None:
        seed = seeds[0]
    band = _number(ctx, f"{where}.band", raw["band"], low=0.0, high=1.0) if "band" in raw else defaults["band"]
    u_limit = _u_limit(ctx, f"{where}.u_limit", raw["u_limit"]) if "u_limit" in raw else defaults["u_limit"]
    integrator = (_integrator(ctx, f"{where}.integrator", raw["integrator"]) if "integrator" in raw
                  else defaults["integrator"])
    return Case(
        id=cid,
        title=_string(ctx, f"{where}.title", raw.get("title", f"{cid}: {ref_text} on {plant.name}")),
        label=_string(ctx, f"{where}.label", raw.get("label", cid)),
        figure=_string(ctx, f"{where}.figure", raw.get("figure", "")),
        study=study, plant=plant, reference=reference, reference_text=ref_text,
        duration=float(duration), ts=float(ts), controllers=controllers,
        gains=MappingProxyType(gains), paper=MappingProxyType(paper),
        estimator=estimator, daq=daq, seed=seed, band=float(band), u_limit=u_limit,
        seeds=tuple(seeds) if seeds is not None else (seed,), integrator=integrator,
    )


def _parse_tables(ctx: _Ctx, raw_tables: Any, case_ids: set[str]) -> list[TableSpec]:
    """``[[table]]``: report tables in the paper's layout."""
    if not isinstance(raw_tables, list):
        raise ctx.error("table", "must be an array of tables [[table]]")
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
            if name not in TABLE_KEYS:
                raise ctx.error(f"{where}.metrics[{j}]", f"unknown metric {name!r}; known: "
                                                        f"{', '.join(METRICS)}")
            keys.append(TABLE_KEYS[name])
        tables.append(TableSpec(tid, _string(ctx, f"{where}.title", raw.get("title", tid)),
                                tuple(tcases), tuple(keys), _string(ctx, f"{where}.note", raw.get("note", ""))))
    return tables


_CLAIM_KEYS = ("smc", "dsvsc", "phase_unchanged", "time_unchanged", "relative_unchanged", "chatter_index",
               "chatter_ratio")


def _parse_claims(ctx: _Ctx, table: Mapping[str, Any]) -> ClaimSettings:
    """``[claims]``: the roles of the paper's SMC and DSVSC and the tolerances."""
    _unknown(ctx, "claims", table, _CLAIM_KEYS)
    kw: dict[str, Any] = {}
    for role in ("smc", "dsvsc"):
        if role in table:
            kw[role] = _identifier(ctx, f"claims.{role}", table[role])
    if "phase_unchanged" in table:
        raw = table["phase_unchanged"]
        if not isinstance(raw, str):
            raise ctx.error("claims.phase_unchanged", f"needs a unit, e.g. '0.05deg' (got {raw!r})")
        try:
            kw["phase_unchanged_deg"] = parse_quantity(raw, "angle", name="phase_unchanged") * 180.0 / math.pi
        except ValueError as exc:
            raise ctx.error("claims.phase_unchanged", str(exc).split(": ", 1)[-1]) from None
    if "time_unchanged" in table:
        kw["time_unchanged_s"] = _time(ctx, "claims.time_unchanged", table["time_unchanged"])
    if "relative_unchanged" in table:
        kw["relative_unchanged"] = float(_number(ctx, "claims.relative_unchanged", table["relative_unchanged"],
                                                 low=0.0))
    if "chatter_index" in table:
        kw["chatter_index"] = float(_number(ctx, "claims.chatter_index", table["chatter_index"], low=0.0,
                                            high=1.0))
    if "chatter_ratio" in table:
        kw["chatter_ratio"] = float(_number(ctx, "claims.chatter_ratio", table["chatter_ratio"], low=0.0))
    return ClaimSettings(**kw)
