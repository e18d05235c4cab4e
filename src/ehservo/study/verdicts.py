"""Claim verdicts: one checked comparison, a verdict over comparisons, a claim's two verdicts.

The data model of :mod:`ehservo.study.claims` (and of :mod:`ehservo.study.robust_claims`),
with the resolutions below which two numbers count as equal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ehservo.analysis.vocabulary import METRICS

__all__ = ["Comparison", "Verdict", "Claim"]


@dataclass(frozen=True)
class Comparison:
    """One checked inequality (or tolerance) behind a verdict.

    Attributes
    ----------
    text : str
        Human-readable statement with the numbers.
    holds : bool
        Whether it supports the claim.
    values : dict
        The numbers compared (JSON units).
    """

    text: str
    holds: bool
    values: Mapping[str, Any]


@dataclass(frozen=True)
class Verdict:
    """Verdict of a claim on one data source (our runs, or the paper's numbers).

    ``verdict`` is ``"supported"`` (every comparison holds), ``"partly"`` (some
    do), ``"not supported"`` (none does) or ``"not checked"`` (no comparison
    possible: cases or numbers missing).
    """

    verdict: str
    comparisons: tuple[Comparison, ...]
    excluded: tuple[str, ...] = ()

    @property
    def score(self) -> str:
        """``"k/n"``: comparisons that hold out of those made."""
        return f"{sum(c.holds for c in self.comparisons)}/{len(self.comparisons)}"

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "score": self.score,
                "comparisons": [{"text": c.text, "holds": c.holds, "values": dict(c.values)}
                                for c in self.comparisons],
                "excluded": list(self.excluded)}


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and whether the runs (and the paper's own numbers) support it."""

    id: str
    statement: str
    source: str
    method: str
    ours: Verdict
    paper: Verdict
    refutation: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "statement": self.statement, "source": self.source, "method": self.method,
                "refutation": self.refutation, "ours": self.ours.to_dict(), "paper": self.paper.to_dict()}


def _verdict(comparisons: list[Comparison], excluded: Sequence[str] = ()) -> Verdict:
    excluded = tuple(dict.fromkeys(excluded))
    if not comparisons:
        return Verdict("not checked", (), excluded)
    n = sum(c.holds for c in comparisons)
    word = "supported" if n == len(comparisons) else "not supported" if n == 0 else "partly"
    return Verdict(word, tuple(comparisons), excluded)


#: below these differences two numbers count as equal in the claims (JSON units, by key suffix):
#: 1 um (the bench's ADC step is 49 um), 0.001 %, 0.0001 deg, 0.1 ms, 1 mV
_RESOLUTION = {"_m": 1e-6, "_pct": 1e-3, "_deg": 1e-4, "_s": 1e-4, "_v": 1e-3}


def _resolution(key: str) -> float:
    for suffix, res in _RESOLUTION.items():
        if key.endswith(suffix):
            return res
    return 1e-4 if key == "chattering_index" else 1e-9  # chattering index; IAE/ITAE [m s, m s^2]


def _less(a: float, b: float, key: str) -> tuple[bool, str]:
    """``a < b`` by more than the resolution of ``key``; the note says when they are equal."""
    res = _resolution(key)
    if abs(b - a) <= res:
        return False, f" (equal within {_fmt(res, key, 2)})"
    return a < b, ""


def _fmt(value: float | None, key: str, digits: int = 4) -> str:
    if value is None:
        return "n/a"
    m = METRICS.get(key)
    unit = m.unit if m else ""
    scale = m.scale if m else 1.0
    return f"{value * scale:.{digits}g} {unit}".rstrip()
