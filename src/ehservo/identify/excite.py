"""Excitation signals for identification experiments (``ehservo excite``).

Three kinds, all sampled at ``ts`` over ``[0, duration]``, starting and ending
at 0 (a raised-cosine fade of 5 % of the duration at each end), with peak
``|value| <= amplitude``:

``chirp``
    Logarithmic sweep from ``f_low`` to ``f_high`` (``scipy.signal.chirp``).
``multisine``
    Sum of ``n`` sines at log-spaced frequencies in the band with Schroeder
    phases (low crest factor), scaled to the peak amplitude.
``prbs``
    Maximum-length binary sequence (``scipy.signal.max_len_seq``) held for
    ``1 / (2 f_high)`` per bit, then smoothed by a fourth-order lag of time
    constant ``1 / (2 pi f_high)`` (so a reference made of it has finite
    derivatives up to r'''').

A position reference must stay inside the stroke: ``design`` refuses an
amplitude above ``stroke`` (the plant's half stroke).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = ["Excitation", "design", "KINDS"]

KINDS = ("chirp", "multisine", "prbs")
_FADE = 0.05


@dataclass(frozen=True)
class Excitation:
    """A designed excitation: samples and how they were made."""

    t: np.ndarray
    values: np.ndarray
    kind: str
    amplitude: float
    band: tuple[float, float]
    column: str

    def to_csv(self, path, *, comment: str | None = None) -> None:
        """Write ``t [s],r [m]`` (a reference) or ``t [s],u [V]`` (a command).

        ``comment``: a first line (``# ...``, e.g. the mark of ``ehservo.core.atomic.file_mark``)
        written above the header; ehservo's CSV readers skip it.
        """
        unit = "m" if self.column == "r" else "V"
        header = f"t [s],{self.column} [{unit}]"
        if comment is not None:
            header = comment + "\n" + header
        np.savetxt(path, np.column_stack([self.t, self.values]), delimiter=",",
                   header=header, comments="", fmt="%.12g")


def _fade(t: np.ndarray, duration: float) -> np.ndarray:
    width = _FADE * duration
    w = np.ones_like(t)
    rise = t < width
    fall = t > duration - width
    w[rise] = 0.5 * (1 - np.cos(np.pi * t[rise] / width))
    w[fall] = 0.5 * (1 - np.cos(np.pi * (duration - t[fall]) / width))
    return w


def design(kind: str, *, amplitude: float, band: tuple[float, float], duration: float,
           ts: float = 1e-3, n_sines: int = 5, column: str = "r", limit: float | None = None,
           rng: int | np.random.Generator | None = 0) -> Excitation:
    """Design an excitation (see the module docstring).

    Parameters
    ----------
    kind : {"chirp", "multisine", "prbs"}
    amplitude : float
        Peak value (m for a reference, V for a command), > 0.
    band : (f_low, f_high)
        Frequency band [Hz], ``0 < f_low < f_high < 1 / (2 ts)``.
    duration, ts : float
        Length and sampling period [s].
    n_sines : int
        Number of sines of a multisine.
    column : {"r", "u"}
        Reference (m) or command (V).
    limit : float, optional
        Largest allowed amplitude (the half stroke for a reference, ``u0``
        for a command); a larger ``amplitude`` raises ``ValueError``.
    rng : int or Generator
        Seed of the PRBS start state.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: must be one of {', '.join(KINDS)} (got {kind!r})")
    f_low, f_high = (float(f) for f in band)
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amp: must be > 0 (got {amplitude!r})")
    if limit is not None and amplitude > limit:
        what = "the half stroke" if column == "r" else "the amplifier limit u0"
        raise ValueError(f"amp: {amplitude:g} exceeds {what} {limit:g}; the experiment must stay inside it")
    if not 0 < f_low < f_high < 0.5 / ts:
        raise ValueError(f"band: need 0 < low < high < the Nyquist frequency {0.5 / ts:g} Hz "
                         f"(got {f_low:g}..{f_high:g} Hz)")
    n = round(duration / ts)
    if n < 10 or abs(n * ts - duration) > 1e-9 * duration:
        raise ValueError(f"duration: must be a whole number (>= 10) of periods ts = {ts:g} s")
    if f_high * duration < 1.0:  # not one period of even the highest frequency: the band is not in the record
        raise ValueError(f"band: {f_low:g}..{f_high:g} Hz lies below the resolution 1/duration = {1.0 / duration:g} Hz "
                         f"of a {duration:g} s record (one period of {f_high:g} Hz takes {1.0 / f_high:g} s); "
                         f"raise the band or lengthen the duration")
    if kind == "multisine":
        lines = int(math.floor((f_high - f_low) * duration + 1e-9)) + 1  # 1/duration apart: resolvable
        if n_sines > lines:
            raise ValueError(f"sines: {n_sines} sines do not fit in {f_low:g}..{f_high:g} Hz over {duration:g} s: "
                             f"at most {lines} lines 1/duration = {1.0 / duration:g} Hz apart")
    t = np.arange(n + 1) * ts
    if kind == "chirp":
        x = signal.chirp(t, f0=f_low, t1=duration, f1=f_high, method="logarithmic", phi=-90)
    elif kind == "multisine":
        freqs = np.geomspace(f_low, f_high, n_sines)
        k = np.arange(1, n_sines + 1)
        phases = -np.pi * k * (k - 1) / n_sines  # Schroeder
        x = np.sum(np.sin(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]), axis=0)
    else:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        bit = 0.5 / f_high
        n_bits = int(math.ceil(duration / bit)) + 1
        nbits = max(int(math.ceil(math.log2(n_bits + 1))), 3)
        state = gen.integers(0, 2, nbits)
        if not state.any():
            state[0] = 1
        seq = signal.max_len_seq(nbits, state=state, length=n_bits)[0] * 2.0 - 1.0
        x = seq[np.minimum((t / bit).astype(int), n_bits - 1)]
        tau = 1.0 / (2 * np.pi * f_high)
        lag = signal.TransferFunction([1.0], np.poly(np.full(4, -1.0 / tau)) * tau**4)
        x = signal.lsim(lag, x, t)[1]
    x = x * _fade(t, duration)
    x = x - x[0]
    x[-1] = 0.0
    peak = float(np.max(np.abs(x)))
    x = amplitude * x / peak if peak > 0 else x
    return Excitation(t=t, values=x, kind=kind, amplitude=float(amplitude), band=(f_low, f_high),
                      column=column)
