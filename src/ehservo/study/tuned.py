"""Tuned gains: the packaged ``data/tuned.toml`` and the output of ``ehservo tune``."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from ehservo.core.toml import read_toml
from ehservo.study._parse import _Ctx, _gains, _string, _table, _unknown

__all__ = ["TunedEntry", "load_tuned", "write_tuned", "packaged_tuned_path"]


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
    variant : str
        ``""`` for the base gains of the kind (key ``kind`` in :func:`load_tuned`);
        otherwise another tuning of the same kind, e.g. ``"robust"`` (robust
        tuning over sampled plants, the held-out study case), keyed
        ``"KIND_VARIANT"`` (``"dsvsc_robust"``).
    """

    kind: str
    gains: Mapping[str, Any]
    tuning: Mapping[str, Any]
    source: str
    variant: str = ""

    @property
    def key(self) -> str:
        """The entry's key in :func:`load_tuned`: ``kind``, or ``kind_variant``."""
        return f"{self.kind}_{self.variant}" if self.variant else self.kind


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
          [smc_robust]            # optional: another tuning of the same kind
          kind = "smc"
          variant = "robust"      # key "smc_robust" (the table must be named so)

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
        kind -> :class:`TunedEntry` (variants: ``"KIND_VARIANT"`` -> entry).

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
        _unknown(ctx, name, body, ("kind", "variant", "gains", "tuning"))
        if "kind" not in body:
            raise ctx.error(f"{name}.kind", "missing")
        kind = _string(ctx, f"{name}.kind", body["kind"])
        if kind not in CONTROLLERS:
            raise ctx.error(f"{name}.kind", f"unknown controller {kind!r}; known: {', '.join(sorted(CONTROLLERS))}")
        variant = _string(ctx, f"{name}.variant", body.get("variant", ""))
        if variant and (not variant.isidentifier() or name != f"{kind}_{variant}"):
            raise ctx.error(f"{name}.variant", f"a variant {variant!r} of {kind!r} must be the table "
                                               f"[{kind}_{variant}] (a name of letters, digits and '_')")
        gains = _gains(ctx, f"{name}.gains", body.get("gains", {}))
        tuning = dict(_table(ctx, f"{name}.tuning", body.get("tuning", {})))
        entry = TunedEntry(kind, MappingProxyType(gains), MappingProxyType(tuning), str(path), variant)
        if entry.key in out:
            raise ctx.error(f"{name}.kind", f"controller {entry.key!r} appears twice")
        out[entry.key] = entry
    return out


def write_tuned(entries: Mapping[str, TunedEntry], path: str | Path, *, header: str = "") -> Path:
    """Write tuned gains in the multi-controller layout that :func:`load_tuned` reads."""
    import tomli_w

    data = {e.key: {"kind": e.kind, **({"variant": e.variant} if e.variant else {}), "gains": dict(e.gains),
                    **({"tuning": dict(e.tuning)} if e.tuning else {})}
            for e in entries.values()}
    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    path = Path(path)
    path.write_text(text + tomli_w.dumps(data), encoding="utf-8")
    return path
