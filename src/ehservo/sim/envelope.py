"""The operating envelope of an identified model: the peaks its data exercised, and a run's excess.

An identified model is only known to explain the data inside the range of motion the
data exercised. A controller tuned on it may drive the plant far outside: a chattering
sliding mode law moves the spool 20-30 times faster than a PI tracking a multisine, and
there effects the records never showed (a spool speed limit, the spool's own dynamics
at large amplitude) decide the result, while the model predicts with the confidence of
its fit. ``identify`` therefore measures the envelope of the estimation records and
writes it to ``identified.toml`` as an ``[envelope]`` table; ``tune``, ``simulate`` and
``robustness`` carry it on and warn when a run leaves it (``docs/identify.md``,
"Envelope").

Quantities (peak absolute values over the estimation records)::

    command          [V]    the applied command u (measured)
    spool_position   [1]    the spool opening xv, fraction of the rated opening (identified model)
    spool_speed      [1/s]  xv', rated openings per second (identified model)
    piston_speed     [m/s]  x' (identified model)

The spool and piston quantities are states the rig did not measure: they come from the
identified model simulated through the records' experiment, which fits the measured
channels. A run leaves the envelope when a quantity exceeds ``MARGIN`` times the
identified peak.

This module (``sim``: parameter files and runs read it) holds the table and the check;
``ehservo.identify.envelope.measure`` computes an identification's envelope.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping

import numpy as np

__all__ = ["Envelope", "QUANTITIES", "MARGIN", "peak", "run_peaks", "exceeded", "run_excess", "messages"]

#: quantity -> (unit, what it is, the state it is read from in a run's signals)
QUANTITIES: dict[str, tuple[str, str, str]] = {
    "command": ("V", "command", "u"),
    "spool_position": ("1", "spool opening", "spool_pos"),
    "spool_speed": ("1/s", "spool speed", "spool_vel"),
    "piston_speed": ("m/s", "piston speed", "x_vel"),
}
#: a run leaves the envelope where a quantity exceeds this many times the identified peak
MARGIN = 1.25


@dataclass(frozen=True)
class Envelope:
    """Peak absolute values the identification data exercised (SI; see the module docstring).

    Examples
    --------
    >>> Envelope(command=2.0, spool_position=0.2, spool_speed=5.0, piston_speed=0.05).to_dict()["spool_speed"]
    5.0
    >>> Envelope(command=-1.0, spool_position=0.2, spool_speed=5.0, piston_speed=0.05)
    Traceback (most recent call last):
    ...
    ValueError: command: must be >= 0 (got -1.0)
    """

    command: float
    spool_position: float
    spool_speed: float
    piston_speed: float

    def __post_init__(self) -> None:
        from ehservo.core.checks import check_nonnegative

        for name in QUANTITIES:
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))

    def to_dict(self) -> dict[str, float]:
        """The four peaks, keyed by quantity."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "envelope") -> "Envelope":
        """From an ``[envelope]`` table: exactly the four quantities, numbers in SI."""
        from ehservo.core.checks import dataclass_from_dict

        missing = sorted(set(QUANTITIES) - set(data)) if isinstance(data, Mapping) else []
        if missing:
            raise ValueError(f"{source}: missing key(s) {', '.join(missing)}")
        return dataclass_from_dict(cls, data, source)


def peak(values: np.ndarray) -> float:
    """Largest absolute finite value of ``values`` (0 if none)."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    return float(np.max(np.abs(finite))) if finite.size else 0.0


def run_peaks(signals: Mapping[str, np.ndarray]) -> dict[str, float]:
    """The peak of each quantity a run's signals hold (``u`` and the bench's state names)."""
    return {name: peak(signals[key]) for name, (_u, _w, key) in QUANTITIES.items() if key in signals}


def exceeded(envelope: Envelope, peaks: Mapping[str, float], *, margin: float = MARGIN) -> dict[str, dict]:
    """The quantities of ``peaks`` beyond ``margin`` times the envelope: ``{name: {"run", "identified",
    "ratio"}}`` (ratio ``None`` where the identification never exercised the quantity).

    Examples
    --------
    >>> env = Envelope(command=2.0, spool_position=0.2, spool_speed=5.0, piston_speed=0.05)
    >>> exceeded(env, {"command": 2.4, "spool_speed": 130.0})
    {'spool_speed': {'run': 130.0, 'identified': 5.0, 'ratio': 26.0}}
    """
    out = {}
    for name, value in peaks.items():
        limit = getattr(envelope, name)
        if value > margin * limit and value > 0.0:
            ratio = float(value / limit) if limit > 0.0 else None
            out[name] = {"run": float(value), "identified": float(limit), "ratio": ratio}
    return out


def run_excess(envelope: Envelope, run, *, margin: float = MARGIN) -> dict[str, dict]:
    """:func:`exceeded` for a ``SimulationResult`` (its command ``u`` and logged states)."""
    return exceeded(envelope, run_peaks({"u": run.u, **run.signals}), margin=margin)


def messages(excess: Mapping[str, Mapping[str, float]], *, what: str = "the run") -> list[str]:
    """One warning text for the quantities left (none if none), e.g.

    >>> messages({"spool_speed": {"run": 130.0, "identified": 5.0, "ratio": 26.0}})[0][:96]
    'the run leaves the identified envelope: spool speed 130 1/s (26x the 5 1/s of the identification'
    """
    parts = []
    for name, item in excess.items():
        unit, label, _key = QUANTITIES[name]
        u = "" if unit == "1" else f" {unit}"
        times = "never exercised" if item["ratio"] is None else \
            f"{item['ratio']:.3g}x the {item['identified']:.3g}{u} of the identification data"
        parts.append(f"{label} {item['run']:.3g}{u} ({times})")
    if not parts:
        return []
    return [f"{what} leaves the identified envelope: {', '.join(parts)}; the model is extrapolated there "
            f"(docs/identify.md, 'Envelope')"]
