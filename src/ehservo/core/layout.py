"""Named layouts of the packed float64 arrays that the compiled loop reads.

Every component (plant, controller, estimator, and the loop's own configuration)
hands the compiled loop one float64 array. Its layout is declared once, by field
name, as a :class:`Layout`; from it come

* ``Layout.pack(values)``: the array, from a mapping of field name to value;
* ``Layout.index(name)`` and ``Layout.constants()``: the integer offsets that the
  compiled step functions use as named reads (``cp[C1]``), module-level integers
  that numba freezes into the machine code.

A field is a scalar (``"c1"``), a fixed-size vector (``("k", 3)``), or, as the
last field only, a vector whose length is known at packing time (``("u", None)``).

Examples
--------
>>> L = Layout("c1", "c2", ("k", 3))
>>> L.size, L.index("k"), L.names
(5, 2, ('c1', 'c2', 'k'))
>>> L.pack({"c1": 1.0, "c2": 2.0, "k": [3.0, 4.0, 5.0]})
array([1., 2., 3., 4., 5.])
>>> L.constants()
(0, 1, 2)
>>> L.pack({"c1": 1.0, "k": [1, 2, 3]})
Traceback (most recent call last):
...
ValueError: layout: missing field(s) c2 (fields: c1, c2, k)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Mapping

import numpy as np

__all__ = ["Layout", "Packed"]


@dataclass(frozen=True, init=False)
class Layout:
    """The ordered fields of one packed float64 array (see the module docstring)."""

    fields: tuple[tuple[str, int | None], ...]

    def __init__(self, *fields: str | tuple[str, int | None]) -> None:
        norm: list[tuple[str, int | None]] = []
        for i, f in enumerate(fields):
            name, size = (f, 1) if isinstance(f, str) else (str(f[0]), f[1])
            if size is None and i != len(fields) - 1:
                raise ValueError(f"layout: only the last field may have a variable size ({name!r})")
            if size is not None and (not isinstance(size, int) or size < 1):
                raise ValueError(f"layout: field {name!r} needs a size >= 1 (got {size!r})")
            if name in (n for n, _ in norm):
                raise ValueError(f"layout: field {name!r} given twice")
            norm.append((name, size))
        object.__setattr__(self, "fields", tuple(norm))

    @cached_property
    def names(self) -> tuple[str, ...]:
        """Field names in order."""
        return tuple(n for n, _ in self.fields)

    @property
    def size(self) -> int:
        """Number of float64 slots of the fixed part (a variable tail adds to it)."""
        return sum(s for _, s in self.fields if s is not None)

    def index(self, name: str) -> int:
        """Offset of field ``name`` in the packed array."""
        offset = 0
        for n, s in self.fields:
            if n == name:
                return offset
            offset += s or 0
        raise KeyError(f"layout: no field {name!r} (fields: {', '.join(self.names)})")

    def constants(self) -> tuple[int, ...]:
        """The offsets of all fields, in order (for ``A, B, C = L.constants()``)."""
        return tuple(self.index(n) for n in self.names)

    def pack(self, values: Mapping[str, Any]) -> np.ndarray:
        """The float64 array holding ``values`` (a mapping by field name)."""
        names = self.names
        if len(values) == len(names) and all(n in values for n in names):  # the common case
            missing, extra = [], []
        else:
            missing = [n for n in names if n not in values]
            extra = sorted(set(values) - set(names))
        if missing:
            raise ValueError(f"layout: missing field(s) {', '.join(missing)} (fields: {', '.join(self.names)})")
        if extra:
            raise ValueError(f"layout: unknown field(s) {', '.join(extra)} (fields: {', '.join(self.names)})")
        parts = []
        for name, size in self.fields:
            v = np.atleast_1d(np.asarray(values[name], dtype=np.float64)).ravel()
            if size is not None and v.size != size:
                raise ValueError(f"layout: field {name!r} needs {size} value(s) (got {v.size})")
            parts.append(v)
        return np.concatenate(parts) if parts else np.zeros(0)


class Packed:
    """Mixin of every component the compiled loop reads: ``pack`` from ``packed``.

    A component declares ``layout`` (a :class:`Layout`) and implements
    ``packed(model, ts)``, the values by field name; ``pack(model, ts)`` (the one
    signature for plants, controllers, estimators and the DAQ) returns the
    float64 array the compiled step function reads with the offsets of
    ``layout.constants()``.
    """

    layout: Layout = Layout()

    def packed(self, model: Any, ts: float) -> Mapping[str, Any]:  # pragma: no cover - abstract
        """The values of ``layout``'s fields for design model ``model`` and period ``ts``."""
        raise NotImplementedError

    def pack(self, model: Any, ts: float) -> np.ndarray:
        """The packed float64 array (``layout.pack(self.packed(model, ts))``)."""
        return self.layout.pack(self.packed(model, ts))
