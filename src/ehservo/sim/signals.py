"""Reference signals with analytic derivatives.

The SMC and DSVSC laws need ``r, r', r'', r'''`` at every sample (the
feed-forward term ``z = a2 r' + a3 r'' + r'''`` of docs/equations.md §4.1). Every
reference here is a frozen dataclass in SI units (m, s, rad/s, rad) whose
:meth:`~Reference.evaluate` returns all four exactly, without numerical
differentiation.

Kinds
-----
``step``
    Ideal step. Its derivatives are Dirac impulses at the step instant; they
    are **reported as 0** (an impulse cannot be sampled). A controller that
    needs finite derivatives should use ``smoothstep``.
``sine``
    ``r = offset + amplitude sin(omega t + phase)``, exact derivatives.
``smoothstep``
    The ideal step passed through the prefilter ``1/(tau s + 1)^order``:
    with ``x = (t - at)/tau`` and ``P`` the regularised lower incomplete gamma
    function, ``r = initial + (final - initial) P(order, x)`` for ``t >= at``,
    i.e. ``1 - exp(-x) sum_{k<order} x^k/k!``. The k-th derivative of the
    prefilter's step response is continuous for ``k <= order - 1``;
    ``order >= 3`` keeps ``r'''`` finite, ``order >= 4`` (the default) makes it
    continuous.

Spec strings (for the CLI) are parsed by :func:`parse_reference`; values with
physical dimension must carry a unit (see :mod:`ehservo.core.units`)::

    step:final=20mm,at=1s,initial=0m
    sine:amp=20mm,omega=0.4pi,phase=0rad,offset=0m
    smoothstep:final=20mm,at=1s,tau=5ms,order=4,initial=0m

The abstract :class:`Reference` and the per-kind parameter table live in
``sim/reference.py``, :class:`SampledReference` (samples from a CSV file) in
``sim/sampled_reference.py``; both are re-exported here.

Examples
--------
>>> ref = parse_reference("sine:amp=20mm,omega=0.4pi")
>>> ref
Sine(amplitude=0.02, omega=1.2566370614359172, phase=0.0, offset=0.0)
>>> ref.evaluate([0.0]).shape
(1, 4)
>>> ref.spec()
'sine:amp=0.02m,omega=1.2566370614359172rad/s,phase=0rad,offset=0m'
>>> reference_from_dict(ref.to_dict()) == ref
True
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammainc, gammaln, xlogy

from ehservo.core.units import parse_quantity
from ehservo.sim.reference import (REFERENCE_KINDS, _KEYS, Reference, _as_times, _check_rule, _Key,
                                   _require_finite_scale)
from ehservo.sim.sampled_reference import SampledReference

__all__ = [
    "aliasing_error",
    "REFERENCE_KINDS",
    "Reference",
    "Sine",
    "SampledReference",
    "SmoothedStep",
    "Step",
    "parse_reference",
    "parse_load",
    "reference_from_dict",
]


_INTEGER = re.compile(r"\s*[+-]?\d+\s*")


@dataclass(frozen=True)
class Step(Reference):
    """Ideal step: ``r = initial`` for ``t < at``, ``final`` for ``t >= at``.

    The derivatives are Dirac impulses at `at` and are reported as 0. A
    controller that needs finite derivatives should use :class:`SmoothedStep`.

    Parameters
    ----------
    final : float
        Value after the step, m.
    at : float, optional
        Step instant, s (default 0).
    initial : float, optional
        Value before the step, m (default 0).

    Examples
    --------
    >>> Step(0.02, at=1.0).evaluate([0.5, 1.0]).tolist()
    [[0.0, 0.0, 0.0, 0.0], [0.02, 0.0, 0.0, 0.0]]
    >>> Step(0.02, at=1.0).spec()
    'step:final=0.02m,at=1s,initial=0m'
    """

    kind: ClassVar[str] = "step"

    final: float
    at: float = 0.0
    initial: float = 0.0

    @property
    def final_value(self) -> float:
        """The value after the step, m."""
        return self.final

    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """Evaluate r and its derivatives (reported as 0); see :class:`Reference`."""
        times = _as_times(t)
        out = np.zeros((times.size, 4))
        out[:, 0] = np.where(times >= self.at, self.final, self.initial)
        return out


@dataclass(frozen=True)
class Sine(Reference):
    """Sinusoid ``r = offset + amplitude sin(omega t + phase)``.

    Parameters
    ----------
    amplitude : float
        Amplitude, m, >= 0.
    omega : float
        Angular frequency, rad/s, > 0.
    phase : float, optional
        Phase, rad (default 0).
    offset : float, optional
        Constant offset, m (default 0).

    Examples
    --------
    >>> s = Sine(amplitude=0.02, omega=2.0)
    >>> s.evaluate(0.0).tolist()
    [[0.0, 0.04, -0.0, -0.16]]
    >>> s.final_value is None
    True
    """

    kind: ClassVar[str] = "sine"

    amplitude: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0

    def _check_scale(self) -> None:
        _require_finite_scale(
            "omega", self.amplitude * self.omega * self.omega * self.omega,
            "amplitude*omega**3 (the r''' amplitude)",
        )

    @property
    def final_value(self) -> None:
        """None: a sine has no final value."""
        return None

    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """Evaluate r, r', r'', r''' exactly; see :class:`Reference`."""
        times = _as_times(t)
        arg = self.omega * times + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        a, w = self.amplitude, self.omega
        out = np.empty((times.size, 4))
        out[:, 0] = self.offset + a * sin
        out[:, 1] = (a * w) * cos
        out[:, 2] = -(a * w * w) * sin
        out[:, 3] = -(a * w * w * w) * cos
        return out


@dataclass(frozen=True)
class SmoothedStep(Reference):
    """Step through the prefilter ``1/(tau s + 1)^order``.

    For ``t >= at``, with ``x = (t - at)/tau``, ``d = final - initial`` and
    ``f_m(x) = x^(m-1) exp(-x) / (m-1)!`` (the Gamma(m) density)::

        r    = initial + d * P(order, x)      P = 1 - exp(-x) sum_{k<order} x^k/k!
        r'   = d / tau    * f_n(x)                             (n = order)
        r''  = d / tau**2 * (f_{n-1} - f_n)
        r''' = d / tau**3 * (f_{n-2} - 2 f_{n-1} + f_n)

    using ``dP/dx = f_n`` and ``df_m/dx = f_{m-1} - f_m``; ``P`` is evaluated
    as ``scipy.special.gammainc`` (no cancellation near ``x = 0``, no overflow
    for large ``x``). For ``t < at`` the reference is `initial` with zero
    derivatives. The derivative of order k is continuous at `at` for
    ``k <= order - 1``; with ``order = 3`` ``r'''`` jumps by ``d/tau**3``.

    Parameters
    ----------
    final : float
        Final value, m.
    at : float, optional
        Instant the ideal step enters the prefilter, s (default 0).
    tau : float, optional
        Time constant of each of the `order` first-order lags, s, > 0
        (default 5 ms).
    order : int, optional
        Number of lags, an integer >= 3 (default 4).
    initial : float, optional
        Initial value, m (default 0).

    Examples
    --------
    >>> ref = SmoothedStep(0.02, at=1.0, tau=0.005)
    >>> ref.value(1.0), ref.value(2.0)
    (0.0, 0.02)
    >>> parse_reference(ref.spec()) == ref
    True
    """

    kind: ClassVar[str] = "smoothstep"

    final: float
    at: float = 0.0
    tau: float = 0.005
    order: int = 4
    initial: float = 0.0

    def _check_scale(self) -> None:
        delta = self.final - self.initial
        _require_finite_scale("final", delta, "final - initial")
        _require_finite_scale(
            "tau", abs(delta) / self.tau / self.tau / self.tau,
            "(final - initial)/tau**3 (the r''' scale)",
        )

    @property
    def final_value(self) -> float:
        """The value the filtered step settles at, m."""
        return self.final

    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """Evaluate r, r', r'', r''' exactly; see :class:`Reference`."""
        times = _as_times(t)
        after = times >= self.at
        x = np.where(after, (times - self.at) / self.tau, 0.0)
        n = self.order
        f_n, f_n1, f_n2 = (_gamma_density(m, x) for m in (n, n - 1, n - 2))
        delta = self.final - self.initial
        tau = self.tau
        out = np.empty((times.size, 4))
        out[:, 0] = self.initial + delta * gammainc(n, x)
        out[:, 1] = (delta / tau) * f_n
        out[:, 2] = (delta / tau / tau) * (f_n1 - f_n)
        out[:, 3] = (delta / tau / tau / tau) * (f_n2 - 2.0 * f_n1 + f_n)
        out[~after, 0] = self.initial
        out[~after, 1:] = 0.0
        return out


_CLASSES: Mapping[str, type[Reference]] = MappingProxyType(
    {"step": Step, "sine": Sine, "smoothstep": SmoothedStep}
)


def aliasing_error(reference: Any, ts: float) -> str | None:
    """Why ``reference`` cannot be sampled at period ``ts``, or ``None``.

    A sine at or above the Nyquist frequency ``1 / (2 ts)`` is an error, not a
    warning: the controller would see another, aliased signal (at exactly the
    Nyquist frequency, or any multiple of the sampling frequency, an all-zero
    reference), so no result of the run would mean what was asked for.

    Examples
    --------
    >>> import math
    >>> aliasing_error(Sine(amplitude=0.005, omega=2 * math.pi * 2000.0), 1e-3)
    'the sine of 2000 Hz lies at or above the Nyquist frequency 500 Hz of ts = 0.001 s: it would be sampled \
as a different (aliased) signal; lower omega or shorten ts'
    >>> print(aliasing_error(Sine(amplitude=0.005, omega=2 * math.pi * 20.0), 1e-3))
    None
    """
    if getattr(reference, "kind", "") != "sine":
        return None
    f = abs(float(reference.omega)) / (2.0 * math.pi)
    nyquist = 0.5 / float(ts)
    if f >= nyquist * (1.0 - 1e-12):
        return (f"the sine of {f:.4g} Hz lies at or above the Nyquist frequency {nyquist:.4g} Hz of ts = {ts:g} s: "
                f"it would be sampled as a different (aliased) signal; lower omega or shorten ts")
    return None


def parse_reference(spec: str, *, quantity: str = "length") -> Reference:
    """Parse a CLI reference spec such as ``'step:final=20mm,at=1s'``.

    Grammar: ``kind:key=value,key=value,...`` (whitespace around kind, keys
    and values allowed). Keys and their quantities:

    * ``step``: ``final`` [length, required], ``at`` [time, default 0s],
      ``initial`` [length, default 0m];
    * ``sine``: ``amp`` [length, required, >= 0], ``omega``
      [angular frequency, required, > 0; rad/s, Hz or a pi factor such as
      ``0.4pi``], ``phase`` [angle, default 0rad], ``offset`` [length,
      default 0m];
    * ``smoothstep``: ``final`` [length, required], ``at`` [time, default
      0s], ``tau`` [time, default 5ms, > 0], ``order`` [integer >= 3,
      default 4], ``initial`` [length, default 0m].

    Lengths, times, angles and angular frequencies must carry a unit.
    ``file:PATH`` reads the columns ``t`` [s] and ``r`` [m] of a CSV file
    (:class:`SampledReference`, as ``ehservo excite`` writes it).

    Parameters
    ----------
    spec : str
        The spec string.
    quantity : str
        The :mod:`ehservo.core.units` kind of the signal's values (``final``,
        ``initial``, ``amp``, ``offset``): ``"length"`` for position
        references, ``"force"`` for load forces (``'step:final=500N,at=2s'``).

    Returns
    -------
    Reference
        A :class:`Step`, :class:`Sine` or :class:`SmoothedStep`.

    Raises
    ------
    ValueError
        One line naming the key and the problem: unknown kind, unknown key,
        missing required key, duplicate key, malformed ``key=value``, a value
        without unit, or a value breaking a rule (e.g. ``omega`` <= 0).

    Examples
    --------
    >>> parse_reference("step:final=20mm,at=1s")
    Step(final=0.02, at=1.0, initial=0.0)
    >>> parse_reference("smoothstep:final=20mm,at=1s,tau=5ms,order=4")
    SmoothedStep(final=0.02, at=1.0, tau=0.005, order=4, initial=0.0)
    >>> parse_reference("step:final=20")
    Traceback (most recent call last):
    ...
    ValueError: reference 'step:final=20': final: '20' has no unit; write e.g. 20mm or 0.02m
    """
    if not isinstance(spec, str):
        raise TypeError(f"reference: expected a string, got {type(spec).__name__}")
    if spec.strip().startswith("file:") and quantity == "length":
        return SampledReference.from_csv(spec.strip()[5:].strip())
    try:
        return _parse_reference(spec, quantity)
    except ValueError as err:
        raise ValueError(f"reference {spec!r}: {err}") from None


def parse_load(spec: str) -> Reference:
    """Parse an external load force F_L(t) for the bench (positive opposes extension).

    ``'500N'`` is a constant (a step to 500 N at t = 0), ``'step:final=1.5kN,at=2s'``
    and ``'sine:amp=200N,omega=2pi'`` are the step and sine forms of
    :func:`parse_reference` with forces in place of lengths.

    Examples
    --------
    >>> parse_load("500N")
    Step(final=500.0, at=0.0, initial=0.0)
    >>> parse_load("sine:amp=0.2kN,omega=2pi").amplitude
    200.0
    """
    if not isinstance(spec, str):
        raise TypeError(f"load: expected a string, got {type(spec).__name__}")
    if ":" not in spec:
        return Step(final=parse_quantity(spec, "force", name="load"))
    return parse_reference(spec, quantity="force")


def reference_from_dict(data: Mapping[str, Any]) -> Reference:
    """Rebuild a reference from the output of :meth:`Reference.to_dict`.

    Parameters
    ----------
    data : Mapping
        ``{"kind": ..., <field>: <SI number>, ...}``; fields with a default
        may be left out. Values are plain numbers in SI units (no unit
        strings); ``order`` is an integer.

    Returns
    -------
    Reference
        An object equal to the one that produced `data`.

    Raises
    ------
    ValueError
        If ``kind`` is missing or unknown, a key is unknown, a required field
        is missing, or a value breaks its rule; the message names the key.

    Examples
    --------
    >>> reference_from_dict({"kind": "step", "final": 0.02, "at": 1.0})
    Step(final=0.02, at=1.0, initial=0.0)
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"reference: expected a mapping, got {type(data).__name__}")
    if "kind" not in data:
        raise ValueError("kind: missing; a reference dict needs 'kind' "
                         f"(one of {', '.join(REFERENCE_KINDS)})")
    kind = data["kind"]
    if kind == "file" and set(data) == {"kind", "path"}:
        return SampledReference.from_csv(data["path"])
    keys = _keys_of(kind)
    fields = {key.field: key for key in keys}
    values: dict[str, Any] = {}
    for name, value in data.items():
        if name == "kind":
            continue
        if name not in fields:
            raise ValueError(
                f"{name}: unknown key for a {kind} reference; accepted keys: "
                f"kind, {', '.join(fields)}"
            )
        if isinstance(value, str):
            raise ValueError(
                f"{name}: expected a number in SI units, got the string {value!r}"
            )
        values[name] = value
    for key in keys:
        if key.required and key.field not in values:
            raise ValueError(f"{key.field}: missing required key for a {kind} reference")
    return _CLASSES[kind](**values)


def _parse_reference(spec: str, quantity: str = "length") -> Reference:
    """Parse `spec`; errors name the key but not the whole spec."""
    head, colon, body = spec.partition(":")
    kind = head.strip()
    keys = _keys_of(kind)
    by_key = {key.key: key for key in keys}
    values: dict[str, Any] = {}
    items = body.split(",") if body.strip() else []
    for item in items:
        name, equals, text = item.partition("=")
        name = name.strip()
        if not item.strip():
            raise ValueError("empty item (stray comma?); expected key=value")
        if not equals or not name:
            raise ValueError(f"{item.strip()!r}: malformed item; expected key=value")
        if name not in by_key:
            raise ValueError(
                f"{name}: unknown key for {kind}; accepted keys: {', '.join(by_key)}"
            )
        key = by_key[name]
        if key.field in values:
            raise ValueError(f"{name}: given more than once")
        if not text.strip():
            raise ValueError(f"{name}: empty value; expected {name}=<value>")
        if key.quantity == "integer":
            if not _INTEGER.fullmatch(text):
                raise ValueError(f"{name}: {text.strip()!r} is not an integer")
            parsed: float | int = int(text)
        else:
            kind_of_value = quantity if key.quantity == "length" else key.quantity
            parsed = parse_quantity(text, kind_of_value, name=name)
        values[key.field] = _check_rule(key.rule, name, parsed)
    missing = [key.key for key in keys if key.required and key.field not in values]
    if missing:
        raise ValueError(
            f"{missing[0]}: missing required key; {kind} needs "
            f"{', '.join(k.key for k in keys if k.required)}"
        )
    return _CLASSES[kind](**values)


def _keys_of(kind: object) -> tuple[_Key, ...]:
    """Parameter table of `kind`, or raise naming the accepted kinds."""
    if isinstance(kind, str) and kind in _KEYS:
        return _KEYS[kind]
    raise ValueError(
        f"kind: unknown reference kind {kind!r}; accepted: {', '.join(REFERENCE_KINDS)}"
    )


def _gamma_density(m: int, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x^(m-1) exp(-x) / (m-1)!`` for x >= 0 and integer m >= 1."""
    return np.exp(xlogy(m - 1, x) - x - gammaln(m))
