"""Search spaces for tuning: what a controller declares about its own tunable gains.

Each controller class carries a ``search_space`` ClassVar (a :class:`SearchSpace`,
or ``None`` if it is not tuned); ``ehservo.optimize.tuning.make_problem`` builds
a tuning problem from it for any registered controller, so a new controller
needs no edit in ``optimize/``.

The optimizers search the unit box ``z in [-1, 1]^dim``; each :class:`Parameter`
maps its coordinate to a physical range, linearly or logarithmically (gains that
span decades). A space whose parameters are not the gains themselves (the
DSVSC's closed-loop poles, :mod:`ehservo.control.poles`) names a ``to_gains``
function that turns a point into gains.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, Callable, Literal, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehservo.core.checks import check_finite

__all__ = ["Parameter", "SearchSpace", "class_defaults"]


@dataclass(frozen=True)
class Parameter:
    """One tuned parameter: a name, a physical range and the scale of the search.

    Parameters
    ----------
    name : str
        Name of the parameter (a controller gain unless the problem maps it).
    low, high : float
        Physical bounds, finite, ``low < high``; ``low > 0`` for ``scale="log"``.
    scale : {"log", "linear"}
        How the unit coordinate ``z in [-1, 1]`` maps to the range:
        ``x = low (high/low)^((z+1)/2)`` or ``x = low + (high - low) (z+1)/2``.

    Examples
    --------
    >>> p = Parameter("k", 1.0, 100.0)
    >>> round(float(p.from_unit(0.0)), 12), float(p.to_unit(100.0))
    (10.0, 1.0)
    >>> Parameter("k", 0.0, 1.0)
    Traceback (most recent call last):
    ...
    ValueError: k: a log-scaled parameter needs low > 0 (got low=0.0)
    """

    name: str
    low: float
    high: float
    scale: Literal["log", "linear"] = "log"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string (got {self.name!r})")
        low = check_finite(f"{self.name}: low", self.low)
        high = check_finite(f"{self.name}: high", self.high)
        if not low < high:
            raise ValueError(f"{self.name}: needs low < high (got low={low!r}, high={high!r})")
        if self.scale not in ("log", "linear"):
            raise ValueError(f"{self.name}: scale must be 'log' or 'linear' (got {self.scale!r})")
        if self.scale == "log" and not low > 0:
            raise ValueError(f"{self.name}: a log-scaled parameter needs low > 0 (got low={low!r})")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def from_unit(self, z: ArrayLike) -> NDArray[np.float64]:
        """Physical value(s) of unit coordinate(s) ``z`` (clipped to ``[-1, 1]``)."""
        frac = 0.5 * (np.clip(np.asarray(z, dtype=float), -1.0, 1.0) + 1.0)
        if self.scale == "log":
            lo, hi = math.log(self.low), math.log(self.high)
            x = np.exp(lo + (hi - lo) * frac)
        else:
            x = self.low + (self.high - self.low) * frac
        return np.clip(x, self.low, self.high)  # round-off must not leave the range

    def to_unit(self, x: ArrayLike) -> NDArray[np.float64]:
        """Unit coordinate(s) of physical value(s) ``x`` (inverse of :meth:`from_unit`)."""
        x = np.asarray(x, dtype=float)
        if self.scale == "log":
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = (np.log(x) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            frac = (x - self.low) / (self.high - self.low)
        return 2.0 * frac - 1.0



@dataclass(frozen=True)
class SearchSpace:
    """The tunable parameters of a controller and how a point becomes gains.

    Parameters
    ----------
    parameters : tuple of Parameter
        In the order of the tuning vector.
    unless : tuple of (parameter, gain, value)
        ``parameters`` not tuned when the controller's gain ``gain`` (fixed, or
        its default) equals ``value``: the SMC's boundary layer ``phi`` is not
        tuned with ``switching = "sign"``.
    to_gains : callable, optional
        ``to_gains(model, point) -> gains`` for spaces whose parameters are not
        gains; ``point`` holds every parameter (tuned or fixed) and any fixed
        ``fixable`` gain. ``None``: the parameters are the gains.
    fixable : tuple of str
        With ``to_gains``: the controller gains besides the parameters that a
        problem may fix (they pass through ``to_gains``).

    Examples
    --------
    >>> space = SearchSpace((Parameter("kp", 0.5, 19.0), Parameter("ki", 1e-3, 10.0)))
    >>> [p.name for p in space.tuned({"ki": 0.0}, {})]
    ['kp']
    """

    parameters: tuple[Parameter, ...]
    unless: tuple[tuple[str, str, Any], ...] = ()
    to_gains: Callable[[Any, Mapping[str, Any]], dict[str, Any]] | None = field(default=None, compare=False)
    fixable: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """Names of all parameters, in order."""
        return tuple(p.name for p in self.parameters)

    def tuned(self, fixed: Mapping[str, Any], defaults: Mapping[str, Any]) -> tuple[Parameter, ...]:
        """The parameters left to tune when ``fixed`` gains are given (``defaults``: the class's)."""
        gains = {**defaults, **fixed}
        off = {name for name, gain, value in self.unless if gains.get(gain) == value}
        return tuple(p for p in self.parameters if p.name not in fixed and p.name not in off)


def class_defaults(cls: type) -> dict[str, Any]:
    """Default values of a controller dataclass's fields."""
    return {f.name: f.default for f in fields(cls) if f.default is not MISSING}
