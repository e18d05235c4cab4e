"""``%.12g`` text of a float64 table, compiled: the bytes Python's ``%`` writes, in about a third of its time.

The report's time series are written as ``%.12g`` CSV text (``ehservo.sim.timeseries``).
Python formats a float with David Gay's correctly rounded conversion, about 0.3-0.5 us per
value (docs/performance.md), most of a warm ``ehservo reproduce``'s CSV time. :func:`g12_table` gets the same
characters from integer arithmetic in one compiled pass, and leaves to Python the few values
where that arithmetic could round differently.

The method (for one finite value ``x != 0``, ``a = |x|``):

1. ``E = floor(log10(a))``, guessed from the binary exponent, and ``s = a * 10**(11 - E)``, the
   power applied as one or two exact powers of ten (``10**k`` is exact in binary64 for
   ``k <= 22``), so ``s`` carries at most two roundings: ``|s - a 10**(11-E)| <= 2 * 2**-53 *
   1e12 < 2.3e-4``. ``E`` is corrected (up to twice) while ``s`` lies outside
   ``[99999999999.5, 999999999999.5)``.
2. The twelve significant digits are ``N = round(s)``, the exponent of ``%e`` is ``E``; where
   ``s`` lies within ``1e-3`` (over four times the error bound) of a half-integer the true
   rounding could differ from ``round(s)``, and Python formats the value instead. Elsewhere
   ``N`` is the correctly rounded significand Python's conversion produces.
3. ``%g``'s layout (Python's rules, precision 12): fixed notation for ``-4 <= E < 12``, else
   ``d.ddde+XX`` (two exponent digits at least), trailing zeros of the significand and a
   bare decimal point dropped; zeros as ``0`` and ``-0``.

NaN, the infinities and magnitudes below ``1e-30`` or from ``1e30`` (subnormals included) go
to Python too.
``tests/test_gtext.py`` compares the text with Python's on hypothesis-drawn and special values.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["g12_bytes", "g12_table"]

#: the widest cell: ``-1.23456789012e-100`` (19 characters) and its separator
_CELL = 20
#: a value within this distance of a half-integer (in units of its 12th digit) goes to Python
_TIE_MARGIN = 1e-3
#: magnitudes formatted here: ``[_LOW, _HIGH)``; ``|11 - E| <= 41`` needs at most two exact powers
_LOW, _HIGH = 1e-30, 1e30
_POW10 = 10.0 ** np.arange(23)
#: log10(2), for the decimal exponent guessed from the binary one
_LOG10_2 = 0.3010299956639812


@njit(cache=True, error_model="numpy")
def _significand(a, pow10):
    """``(N, E)``: ``a``'s 12 significant digits as an integer and its decimal exponent, or
    ``(-1, 0)`` where the compiled arithmetic cannot be sure of the rounding (module docstring)."""
    e = int(math.floor((math.frexp(a)[1] - 1) * _LOG10_2))  # floor(log10(a)) within one
    for _ in range(3):  # correct it
        k = 11 - e  # s = a * 10**k by one or two exact powers of ten (|k| <= 44)
        if k >= 0:
            s = a * pow10[min(k, 22)]
            if k > 22:
                s *= pow10[k - 22]
        else:
            s = a / pow10[min(-k, 22)]
            if -k > 22:
                s /= pow10[-k - 22]
        if s < 99999999999.5:
            e -= 1
        elif s >= 999999999999.5:
            e += 1
        else:
            whole = np.floor(s)
            frac = s - whole
            if abs(frac - 0.5) <= _TIE_MARGIN:  # also s near either end of the range
                return -1, 0
            return int(whole) + (1 if frac > 0.5 else 0), e
    return -1, 0


@njit(cache=True, error_model="numpy")
def _put_g(out, pos, neg, n, e, digits):
    """Write ``%.12g`` of ``(-1)**neg * n * 10**(e - 11)`` (``n`` of 12 digits) at ``out[pos]``;
    return the position after it. ``digits`` is room for 12 bytes."""
    hi, lo = divmod(n, 1000000)  # two independent chains of six digits
    for i in range(5, -1, -1):
        digits[i] = 48 + hi % 10
        digits[i + 6] = 48 + lo % 10
        hi //= 10
        lo //= 10
    nz = 12  # significant digits left once the trailing zeros are dropped
    while nz > 1 and digits[nz - 1] == 48:
        nz -= 1
    if neg:
        out[pos] = 45
        pos += 1
    if 0 <= e < 12:  # ddd.ddd: the integer part keeps its zeros
        for i in range(e + 1):
            out[pos] = digits[i]
            pos += 1
        if nz > e + 1:
            out[pos] = 46
            pos += 1
            for i in range(e + 1, nz):
                out[pos] = digits[i]
                pos += 1
        return pos
    if -4 <= e < 0:  # 0.000ddd
        out[pos] = 48
        out[pos + 1] = 46
        pos += 2
        for _ in range(-e - 1):
            out[pos] = 48
            pos += 1
        for i in range(nz):
            out[pos] = digits[i]
            pos += 1
        return pos
    out[pos] = digits[0]  # d.ddde+XX
    pos += 1
    if nz > 1:
        out[pos] = 46
        pos += 1
        for i in range(1, nz):
            out[pos] = digits[i]
            pos += 1
    out[pos] = 101
    out[pos + 1] = 45 if e < 0 else 43
    pos += 2
    ae = abs(e)
    if ae >= 100:
        out[pos] = 48 + ae // 100
        pos += 1
    out[pos] = 48 + ae // 10 % 10
    out[pos + 1] = 48 + ae % 10
    return pos + 2


@njit(cache=True, error_model="numpy")
def _table_text(data, delimiter, pow10, out, left, digits):
    """The rows of ``data`` as ``%.12g`` text into ``out``; returns ``(length, count of left cells)``.

    Cells this pass cannot format are left out: their flat index and their position in the
    text go to ``left`` (one row each, in order).
    """
    rows, cols = data.shape
    pos = np.int64(0)  # not the literal 0: one specialisation of _put_g
    nleft = 0
    for r in range(rows):
        for c in range(cols):
            x = data[r, c]
            a = abs(x)
            if _LOW <= a < _HIGH:
                n, e = _significand(a, pow10)
                if n >= 0:
                    pos = _put_g(out, pos, x < 0.0, n, e, digits)
                else:
                    left[nleft, 0] = r * cols + c
                    left[nleft, 1] = pos
                    nleft += 1
            elif x == 0.0:  # "0", "-0"
                if math.copysign(1.0, x) < 0.0:
                    out[pos] = 45
                    pos += 1
                out[pos] = 48
                pos += 1
            else:  # nan, inf, -inf, subnormals and the range's ends: Python's text
                left[nleft, 0] = r * cols + c
                left[nleft, 1] = pos
                nleft += 1
            out[pos] = delimiter if c < cols - 1 else 10
            pos += 1
    return pos, nleft


def g12_table(data: np.ndarray, delimiter: str = ",") -> str:
    """``data``'s rows as ``%.12g`` text, cells joined by ``delimiter``, each row ending in ``\\n``.

    The text of ``"".join(delimiter.join("%.12g" % v for v in row) + "\\n" for row in data)``.

    Parameters
    ----------
    data : ndarray
        2-D float64.
    delimiter : str
        One ASCII character.

    Examples
    --------
    >>> g12_table(np.array([[0.1, -0.0, 1e300], [np.nan, 123456789012.0, 2.0 / 3.0]]))
    '0.1,-0,1e+300\\nnan,123456789012,0.666666666667\\n'
    """
    return g12_bytes(data, delimiter).decode("ascii")


def g12_bytes(data: np.ndarray, delimiter: str = ",") -> bytes:
    """:func:`g12_table`'s text as ASCII bytes (for a file opened in binary mode)."""
    data = np.ascontiguousarray(data, dtype=np.float64)
    if data.ndim != 2:
        raise ValueError(f"data must be 2-D, got {data.ndim} dimension(s)")
    if len(delimiter) != 1 or not delimiter.isascii():
        raise ValueError(f"delimiter must be one ASCII character, got {delimiter!r}")
    if data.size == 0:
        return b"" if data.shape[1] or not data.shape[0] else b"\n" * data.shape[0]
    out = np.empty(data.size * _CELL, np.uint8)
    left = np.empty((data.size, 2), np.int64)
    length, nleft = _table_text(data, ord(delimiter), _POW10, out, left, np.empty(12, np.uint8))
    text = out[:length].tobytes()
    if not nleft:
        return text
    flat = data.ravel()
    parts, start = [], 0
    for index, at in left[:nleft].tolist():
        parts += [text[start:at], b"%.12g" % float(flat[index])]
        start = at
    parts.append(text[start:])
    return b"".join(parts)
