"""The identification's intervals handed to robustness and robust tuning: ``uncertainty.toml``.

``ehservo identify`` writes ``uncertainty.toml``, one ``[uncertainty]`` table in
the grammar of ``ehservo.robust.uncertainty`` (docs/robustness.md), which
``ehservo robustness --uncertainty FILE`` and ``ehservo tune --vary @FILE`` read:
each free parameter varies uniformly over its 95 % interval, the one that
includes the model-error part (``FitResult.ci_low`` / ``ci_high``; the
noise-only interval is ``ci_conditional``). Uniform over the interval rather
than a normal fitted to it: a robustness study should reach the interval's ends
(where an independent plant was seen to lie), not concentrate on the estimate.

A parameter is left out, with a comment saying why, when its interval is not
finite (unidentifiable direction) or reaches a value the parameter cannot take
(a negative mass): an interval of a positive parameter that reaches zero is
clipped to ``[1e-3 high, high]``; any other is left out. The table is
checked by parsing it back against the identified plant
(``ehservo.robust.uncertainty.uncertainty_table``), so ``robustness`` never
refuses a file ``identify`` wrote.

Examples
--------
>>> format_range(20.0, 60.0, "kg")
'20.0..60.0kg'
>>> format_range(0.01, 0.03, "1")
'0.01..0.03'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

__all__ = ["HandedOff", "uncertainty_items", "format_range", "write_uncertainty"]


@dataclass(frozen=True)
class HandedOff:
    """The ``[uncertainty]`` items of a fit and the parameters left out, with the reason."""

    items: dict[str, str]
    skipped: dict[str, str]


def format_range(low: float, high: float, unit: str) -> str:
    """``low..high`` in the robustness grammar, SI unit on the right (none if dimensionless).

    The numbers are written in their shortest round-trip form (``repr``), so the
    grammar reads back exactly the bounds of the interval.
    """
    suffix = "" if unit in ("1", "") else unit
    return f"{float(low)!r}..{float(high)!r}{suffix}"


def _unit(name: str) -> str:
    from ehservo.robust.uncertainty import FIELD_UNITS

    return FIELD_UNITS[name][1]


def _positive(name: str) -> bool:
    """Whether the field's rule is ``> 0`` (``ehservo.model.fields``)."""
    from ehservo.model.fields import BENCH_FIELDS, PLANT_FIELDS

    doc = PLANT_FIELDS.get(name) or BENCH_FIELDS.get(name)
    return doc is not None and doc.valid == "> 0"


def uncertainty_items(estimate: Mapping[str, float], ci_low: Mapping[str, float],
                      ci_high: Mapping[str, float], plant: Any) -> HandedOff:
    """The ``[uncertainty]`` items of the intervals, each checked against ``plant``'s own rules.

    Parameters
    ----------
    estimate, ci_low, ci_high : mapping
        Estimate and 95 % bounds per free parameter [SI].
    plant : Plant
        The identified plant (its ``params`` and, on the bench, ``bench``): the
        nominal of the robustness study, and the rules a sampled value must obey.

    Returns
    -------
    HandedOff
    """
    from ehservo.robust.uncertainty import FIELD_UNITS, uncertainty_table

    params, bench = plant.params, getattr(plant, "bench", None)
    items: dict[str, str] = {}
    skipped: dict[str, str] = {}
    for name in estimate:
        low, high = float(ci_low[name]), float(ci_high[name])
        if name not in FIELD_UNITS:
            skipped[name] = "not a parameter the robustness grammar varies"
            continue
        if not (math.isfinite(low) and math.isfinite(high)) or not high > low:
            skipped[name] = f"interval not finite or empty ({low:.6g} .. {high:.6g}): not identifiable"
            continue
        text = format_range(low, high, _unit(name))
        try:
            uncertainty_table({name: text}, params, bench, source="identify")
        except ValueError as exc:
            if low <= 0.0 < high and _positive(name):  # a '> 0' field reaching zero: keep its positive part
                clipped = format_range(1e-3 * high, high, _unit(name))  # (0, high], as the rule '> 0' allows
                try:
                    uncertainty_table({name: clipped}, params, bench, source="identify")
                except ValueError:
                    skipped[name] = f"interval reaches an invalid value ({exc})"
                    continue
                items[name] = clipped
                continue
            skipped[name] = f"interval reaches an invalid value ({exc})"
            continue
        items[name] = text
    if items:  # the whole table, so couplings between fields (Fs >= Fc) are checked too
        uncertainty_table(items, params, bench, source="identify")
    return HandedOff(items, skipped)


def write_uncertainty(result: Any, path: Path, *, adequate: bool | None = None) -> Path:
    """``uncertainty.toml`` of a ``FitResult`` (see the module docstring)."""
    import tomli_w

    handed = uncertainty_items(result.estimate, result.ci_low, result.ci_high, result.plant)
    lines = ["# 95 % intervals of ehservo identify (with the model-error part), uniform over each;",
             "# read by: ehservo robustness --params identified.toml --uncertainty uncertainty.toml",
             "#          ehservo tune --params identified.toml --vary @uncertainty.toml"]
    if adequate is False:
        lines.append("# the structure was NOT adequate: these intervals are conditional on the model")
    for name, why in handed.skipped.items():
        lines.append(f"# {name} left out: {why}")
    body = tomli_w.dumps({"uncertainty": handed.items}) if handed.items else "[uncertainty]\n"
    path.write_text("\n".join(lines) + "\n" + body, encoding="utf-8")
    return path
