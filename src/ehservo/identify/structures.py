"""Model structures for ``identify --structures``: which bench effects the fit frees.

A structure is the user's free parameters (``--free``, the ``default`` structure) plus
the fields of zero or more *elements*, each with a search box (SI):

===========  =====================================================================
``lap``      ``spool_lap`` in -0.05 .. 0.1 (overlap > 0, underlap < 0; fraction of
             the rated opening)
``friction`` ``friction_asymmetry`` 0.5 .. 2 (retraction / extension) and
             ``stribeck_velocity`` 2 .. 50 mm/s (``static_force`` keeps its ratio to
             ``coulomb_force``; free it by name with ``--free`` when wanted)
``spool``    ``omega_sv`` 2 pi 20 .. 2 pi 200 rad/s and ``xi_sv`` 0.2 .. 1.5
``air``      ``air_fraction`` 1e-4 .. 0.02 (entrained air by volume at atmosphere)
``supply``   ``supply_drop`` 10 kPa .. 2 MPa (at rated flow), ``supply_time_constant``
             1 .. 100 ms
``rate``     ``spool_rate_limit`` 5 .. 500 rated openings per second (only data with
             large, fast commands show it: not in ``AUTO``; a datasheet's step time
             fixes it better, ``[bench] spool_rate_limit`` in ``--params``; ``BY_NAME_ONLY``)
===========  =====================================================================

``auto`` fits the ladder ``AUTO``; when none of it is adequate, it extends the best
structure by each element it lacks, one at a time (``extensions``), for up to
``EXTEND_ROUNDS`` rounds or until one is adequate.

Names join elements with ``+`` (``lap+friction``); ``auto`` is the ladder ``AUTO``.

**Choice.** Structures are ranked adequate first (``ehservo.identify.adequacy``: no
failing test on any record), then by the Bayesian information criterion on the
estimation data, Schwarz (1978), with unknown channel variances::

    BIC = sum_c N log(mse_c) + k log(N)

(``N`` samples per channel, summed over records; ``k`` free parameters). BIC, not AIC:
with thousands of samples AIC's penalty of 2 per parameter is smaller than the
improvement any extra effect buys on coloured residuals, so AIC keeps adding
effects; BIC's ``log N`` (9 at 8000 samples) is consistent (it picks the true
structure as N grows). AIC ``= sum_c N log(mse_c) + 2 k`` is reported beside it. The
validation fit (percent, position) is reported and breaks ties of the BIC rounded to an
integer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Sequence

__all__ = ["ELEMENTS", "AUTO", "Structure", "parse_structures", "information_criteria", "rank", "extensions",
           "EXTEND_ROUNDS"]

#: element -> ((field, low, high), ...) in SI
ELEMENTS: dict[str, tuple[tuple[str, float, float], ...]] = {
    "lap": (("spool_lap", -0.05, 0.1),),
    "friction": (("friction_asymmetry", 0.5, 2.0), ("stribeck_velocity", 0.002, 0.05)),
    "spool": (("omega_sv", 2 * math.pi * 20.0, 2 * math.pi * 200.0), ("xi_sv", 0.2, 1.5)),
    "air": (("air_fraction", 1e-4, 0.02),),
    "supply": (("supply_drop", 1e4, 2e6), ("supply_time_constant", 1e-3, 0.1)),
    "rate": (("spool_rate_limit", 5.0, 500.0),),
}
#: elements fitted only when named (``--structures lap+rate``), never by ``auto`` or its extensions
BY_NAME_ONLY: frozenset[str] = frozenset({"rate"})
#: the ladder of ``--structures auto``
AUTO: tuple[str, ...] = ("default", "lap", "friction", "spool", "air", "lap+friction", "lap+spool",
                         "lap+friction+spool")


@dataclass(frozen=True)
class Structure:
    """A named set of elements on top of the default free parameters."""

    name: str
    elements: tuple[str, ...] = ()

    def extra(self) -> list[tuple[str, float, float]]:
        """The extra free fields with their boxes, in element order."""
        return [item for e in self.elements for item in ELEMENTS[e]]

    def free(self, default: Sequence[str]) -> list[str]:
        """The default free names followed by the extra ones not already free."""
        names = list(default)
        return names + [f for f, _, _ in self.extra() if f not in names]

    def bounds(self, default: Sequence[str], given: dict[str, tuple[float, float]] | None) -> dict:
        """The boxes of the extra fields, overridden by ``given`` (``--bounds``)."""
        out = {f: (lo, hi) for f, lo, hi in self.extra() if f not in default}
        out.update({k: v for k, v in (given or {}).items() if k in self.free(default)})
        return out


#: rounds of ``extensions`` that ``auto`` tries after its ladder when nothing is adequate
EXTEND_ROUNDS = 2


def extensions(best: Structure, tried: set[str]) -> list[Structure]:
    """``best`` plus one element it lacks, for each such element, not already in ``tried``."""
    out = []
    for e in ELEMENTS:
        if e in best.elements or e in BY_NAME_ONLY:
            continue
        elements = tuple(sorted(best.elements + (e,), key=list(ELEMENTS).index))
        name = "+".join(elements)
        if name not in tried and all(f in _model_fields() for f, _, _ in ELEMENTS[e]):
            out.append(Structure(name, elements))
    return out


def _model_fields() -> set[str]:
    from ehservo.model.bench_parameters import BenchParameters
    from ehservo.model.parameters import SystemParameters

    return {f.name for f in fields(BenchParameters)} | {f.name for f in fields(SystemParameters)}


def parse_structures(text: str) -> list[Structure]:
    """``'auto'`` or a comma list of names (``default``, ``lap``, ``lap+friction``, ...).

    Raises ``ValueError`` naming an unknown element, or one whose fields the
    bench does not have.
    """
    items = [part.strip() for part in text.split(",") if part.strip()]
    if not items:
        raise ValueError("structures: name at least one structure, or auto")
    if items == ["auto"]:
        items = list(AUTO)
    have = _model_fields()
    out, seen = [], set()
    for item in items:
        if item == "default":
            elements: tuple[str, ...] = ()
        else:
            elements = tuple(e.strip() for e in item.split("+"))
            for e in elements:
                if e not in ELEMENTS:
                    raise ValueError(f"structures: {e!r} is not a structure element; known: default, "
                                     f"{', '.join(ELEMENTS)} (join with +), or auto")
                missing = [f for f, _, _ in ELEMENTS[e] if f not in have]
                if missing:
                    raise ValueError(f"structures: {e} needs the bench field(s) {', '.join(missing)}, "
                                     "which this ehservo's model does not have")
            if len(set(elements)) != len(elements):
                raise ValueError(f"structures: {item!r} names an element twice")
        name = "+".join(elements) if elements else "default"
        if name in seen:
            raise ValueError(f"structures: {name} given twice")
        seen.add(name)
        out.append(Structure(name, elements))
    return out


def information_criteria(mse: dict[str, float], n: int, k: int) -> dict[str, float]:
    """``{"aic", "bic"}``: ``sum_c n log(mse_c) + 2 k`` and ``+ k log(n)`` (module docstring)."""
    if n < 1 or k < 0:
        raise ValueError(f"n, k: need n >= 1, k >= 0 (got {n}, {k})")
    core = sum(n * math.log(max(v, 1e-300)) for v in mse.values())
    return {"aic": core + 2.0 * k, "bic": core + k * math.log(n)}


@dataclass(frozen=True)
class Candidate:
    """One fitted structure, for ranking and for ``fit.json``."""

    name: str
    adequate: bool
    bic: float
    aic: float
    validation_fit: float | None
    estimation_fit: float
    n_free: int
    failures: list[str] = field(default_factory=list)
    wall_time: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "adequate": self.adequate, "validation_fit": self.validation_fit,
                "estimation_fit": self.estimation_fit, "bic": self.bic, "aic": self.aic,
                "n_free": self.n_free, "failures": self.failures, "wall_time_s": self.wall_time}


def rank(candidates: Sequence[Candidate]) -> list[Candidate]:
    """Adequate first, then by BIC; within 1 BIC unit the better validation fit first."""
    def key(c: Candidate):
        val = c.validation_fit if c.validation_fit is not None and math.isfinite(c.validation_fit) else -1e9
        return (not c.adequate, round(c.bic), -val)

    return sorted(candidates, key=key)
