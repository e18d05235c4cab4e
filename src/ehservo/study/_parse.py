"""Checked reading of scenario-file values: one line ``FILE: KEY: PROBLEM`` per error.

The helpers of :mod:`ehservo.study.scenarios` and :mod:`ehservo.study.tuned`: a
:class:`_Ctx` names the file, each ``_kind(ctx, key, value)`` checks one value and
raises ``ValueError`` with the key and the rule.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Any, Iterator, Mapping

from ehservo.analysis.select import reference_kind
from ehservo.analysis.vocabulary import METRICS, MetricDef
from ehservo.core.units import parse_quantity
from ehservo.model.base import Plant
from ehservo.model.registry import PLANTS, make_plant, plant_from_dict
from ehservo.sim.daq import Daq
from ehservo.sim.estimators import ESTIMATORS, Estimator, make_estimator
from ehservo.sim.signals import Reference

#: the keys a scenario file may give the paper's values under (ehservo.analysis.vocabulary.METRICS)
PAPER_KEYS: Mapping[str, MetricDef] = MappingProxyType(
    {m.paper_key: m for m in METRICS.values() if m.paper_key is not None}
)
#: a table may name a metric by its JSON key or by its paper key
TABLE_KEYS: Mapping[str, str] = MappingProxyType(
    {**{k: k for k in METRICS}, **{m.paper_key: m.key for m in METRICS.values() if m.paper_key}}
)


class _Ctx:
    """Error context: the file name, for ``FILE: KEY: PROBLEM`` messages."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, problem: str) -> ValueError:
        return ValueError(f"{self.source}: {key}: {' '.join(str(problem).split())}")


def _unknown(ctx: _Ctx, where: str, table: Mapping[str, Any], allowed) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ctx.error(f"{prefix}{unknown[0]}", f"unknown key; known keys here: {', '.join(allowed)}")


def _table(ctx: _Ctx, key: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ctx.error(key, f"must be a table (got {type(value).__name__})")
    return value


def _integrator(ctx: _Ctx, key: str, value: Any) -> str:
    """An integrator name of ``ehservo.model.integrator`` (its default settings: RK4 x10, tol 1e-7)."""
    from ehservo.model.integrator import INTEGRATORS

    if value not in INTEGRATORS:
        raise ctx.error(key, f"must be one of {', '.join(INTEGRATORS)} (got {value!r})")
    return str(value)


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
    from ehservo.sim.simulation import default_daq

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
        metric = PAPER_KEYS.get(name)
        if metric is None:
            raise ctx.error(where, f"unknown metric; known: {', '.join(PAPER_KEYS)}")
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
        if not isinstance(raw, (bool, int, float, str)):
            raise ctx.error(f"{key}.{name}", f"must be a number, a string or a boolean (got {raw!r})")
        out[name] = raw
    return out




def _u_limit(ctx: _Ctx, key: str, value: Any) -> float:
    """``"none"`` -> inf (no actuator limit), else a voltage such as ``"10V"``."""
    if value == "none":
        return math.inf
    if isinstance(value, bool) or not isinstance(value, str):
        raise ctx.error(key, f"must be 'none' or a voltage such as '10V' (got {value!r})")
    try:
        volts = parse_quantity(value, "voltage", name=key.rsplit(".", 1)[-1])
    except ValueError as exc:
        raise ctx.error(key, str(exc).split(": ", 1)[-1]) from None
    if not volts > 0:
        raise ctx.error(key, f"must be > 0 (got {value!r})")
    return volts


def _seed(ctx: _Ctx, key: str, value: Any) -> int:
    """A sensor-noise seed: an integer >= 0 (as ``simulate --seed`` and a run.json require)."""
    seed = int(_number(ctx, key, value, integer=True))
    if seed < 0:
        raise ctx.error(key, f"must be an integer >= 0 (got {seed})")
    return seed


def _seeds(ctx: _Ctx, key: str, value: Any) -> tuple[int, ...]:
    """A list of distinct sensor-noise seeds (integers >= 0)."""
    if not isinstance(value, list) or not value:
        raise ctx.error(key, f"must be a non-empty list of integer seeds (got {value!r})")
    seeds = tuple(int(_number(ctx, f"{key}[{i}]", v, integer=True)) for i, v in enumerate(value))
    if any(x < 0 for x in seeds) or len(set(seeds)) != len(seeds):
        raise ctx.error(key, f"seeds must be distinct and >= 0 (got {list(seeds)})")
    return seeds
