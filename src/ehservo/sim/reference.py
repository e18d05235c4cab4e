"""The common interface of the reference signals and the parameter table of each kind.

:class:`Reference` (the abstract base of ``Step``, ``Sine``, ``SmoothedStep`` in
``sim/signals.py`` and ``SampledReference`` in ``sim/sampled_reference.py``), the
per-kind parameter table ``_KEYS`` that validation, ``to_dict`` and ``spec`` share
with the parsers of ``sim/signals.py``, and the small checks they use. Everything
public here is re-exported by :mod:`ehservo.sim.signals`.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Mapping, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehservo.core.units import format_quantity

__all__ = ["Reference", "REFERENCE_KINDS"]


@dataclass(frozen=True)
class _Key:
    """One parameter of a reference kind.

    Attributes
    ----------
    key : str
        Name in the spec string (``amp``).
    field : str
        Dataclass field and ``to_dict`` key (``amplitude``).
    quantity : str
        :mod:`ehservo.core.units` kind, or ``"integer"``.
    required : bool
        Whether the spec string must give it (otherwise the dataclass
        default applies).
    rule : str
        ``"finite"``, ``"positive"``, ``"nonnegative"`` or ``"order"``
        (an integer >= 3).
    """

    key: str
    field: str
    quantity: str
    required: bool
    rule: str = "finite"


_KEYS: Mapping[str, tuple[_Key, ...]] = MappingProxyType(
    {
        "step": (
            _Key("final", "final", "length", True),
            _Key("at", "at", "time", False),
            _Key("initial", "initial", "length", False),
        ),
        "sine": (
            _Key("amp", "amplitude", "length", True, "nonnegative"),
            _Key("omega", "omega", "angular_frequency", True, "positive"),
            _Key("phase", "phase", "angle", False),
            _Key("offset", "offset", "length", False),
        ),
        "smoothstep": (
            _Key("final", "final", "length", True),
            _Key("at", "at", "time", False),
            _Key("tau", "tau", "time", False, "positive"),
            _Key("order", "order", "integer", False, "order"),
            _Key("initial", "initial", "length", False),
        ),
    }
)

#: Reference kinds understood by :func:`parse_reference` and
#: :func:`reference_from_dict`.
REFERENCE_KINDS: tuple[str, ...] = tuple(_KEYS)

_MIN_ORDER = 3


def _check_rule(rule: str, label: str, value: object) -> float | int:
    """Validate and coerce one parameter; raise ValueError naming `label`."""
    if rule == "order":
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{label}: must be an integer >= {_MIN_ORDER}, got {value!r}")
        order = int(value)
        if order < _MIN_ORDER:
            raise ValueError(
                f"{label}: must be an integer >= {_MIN_ORDER} (so that r''' is "
                f"finite), got {order}"
            )
        return order
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{label}: must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{label}: must be finite, got {number!r}")
    if rule == "positive" and not number > 0.0:
        raise ValueError(f"{label}: must be > 0, got {number!r}")
    if rule == "nonnegative" and not number >= 0.0:
        raise ValueError(f"{label}: must be >= 0, got {number!r}")
    return number


def _require_finite_scale(label: str, scale: float, what: str) -> None:
    """Raise if a derived scale overflowed."""
    if not math.isfinite(scale):
        raise ValueError(f"{label}: {what} overflows; choose smaller values")


def _as_times(t: ArrayLike) -> NDArray[np.float64]:
    """Validate times: scalar or 1-D, finite; return a 1-D float64 array."""
    times = np.asarray(t, dtype=np.float64)
    if times.ndim == 0:
        times = times.reshape(1)
    if times.ndim != 1:
        raise ValueError(f"t: must be a scalar or a 1-D array, got shape {times.shape}")
    if not np.all(np.isfinite(times)):
        raise ValueError("t: all times must be finite")
    return times


class Reference(ABC):
    """Common interface of the reference signals.

    Subclasses are frozen dataclasses whose fields are SI floats. Validation
    runs in ``__post_init__``: every field must be finite, plus the rules of
    the kind (e.g. ``omega > 0``); a violation raises ``ValueError`` naming
    the field.

    Attributes
    ----------
    kind : str
        ``"step"``, ``"sine"`` or ``"smoothstep"`` (a class attribute).
    """

    kind: ClassVar[str]

    def __post_init__(self) -> None:
        for key in _KEYS[self.kind]:
            checked = _check_rule(key.rule, key.field, getattr(self, key.field))
            object.__setattr__(self, key.field, checked)
        self._check_scale()

    def _check_scale(self) -> None:
        """Reject parameters whose derivatives would overflow (hook)."""

    @abstractmethod
    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the reference and its first three time derivatives.

        Parameters
        ----------
        t : array_like
            Times in seconds, a scalar or a 1-D array of N finite values.

        Returns
        -------
        numpy.ndarray
            Shape (N, 4), float64, C-contiguous; columns r, r', r'', r'''.

        Raises
        ------
        ValueError
            If `t` is not 1-D (or scalar) or holds a non-finite value.
        """

    @property
    @abstractmethod
    def final_value(self) -> float | None:
        """Value the reference settles at (step kinds), None for a sine."""

    @overload
    def value(self, t: float) -> float: ...

    @overload
    def value(self, t: ArrayLike) -> float | NDArray[np.float64]: ...

    def value(self, t: ArrayLike) -> float | NDArray[np.float64]:
        """Return r(t) only.

        Parameters
        ----------
        t : float or array_like
            A time in seconds, or a 1-D array of times.

        Returns
        -------
        float or numpy.ndarray
            A float for scalar `t`, else a 1-D float64 array.
        """
        r = self.evaluate(t)[:, 0]
        if np.ndim(t) == 0:
            return float(r[0])
        return np.ascontiguousarray(r)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict: ``kind`` plus the fields in SI units.

        :func:`reference_from_dict` turns it back into an equal object.
        """
        out: dict[str, Any] = {"kind": self.kind}
        for key in _KEYS[self.kind]:
            out[key.field] = getattr(self, key.field)
        return out

    def spec(self) -> str:
        """Return the canonical spec string, all keys written, SI units.

        :func:`parse_reference` turns it back into an equal object; floats
        are written with ``repr`` so the round trip is bit-exact.
        """
        items = []
        for key in _KEYS[self.kind]:
            value = getattr(self, key.field)
            if key.quantity == "integer":
                text = str(value)
            else:
                text = format_quantity(value, key.quantity)
            items.append(f"{key.key}={text}")
        return f"{self.kind}:{','.join(items)}"
