"""A reference given as samples (``--reference file:cmd.csv``), interpolated by a quintic spline.

Re-exported by :mod:`ehservo.sim.signals`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ehservo.sim.reference import Reference, _as_times

__all__ = ["SampledReference"]


@dataclass(frozen=True, eq=False)
class SampledReference(Reference):
    """A reference given as samples (``--reference file:cmd.csv``).

    ``r`` is the quintic interpolating spline through the samples
    (``scipy.interpolate.make_interp_spline``, k = 5), so ``r`` is exact at
    the sample instants and its first three derivatives are the spline's,
    continuous up to the fourth. Before the first sample and after the last
    the end value is held with zero derivatives. The samples should be smooth
    (``ehservo excite`` writes them so): a jump in ``r`` makes the spline's
    derivatives ring around it.

    Parameters
    ----------
    times, values : array_like
        Sample instants [s] (strictly increasing, at least 6) and values [m].
    source : str
        Where the samples came from (the file name), for ``to_dict`` / ``spec``.

    Examples
    --------
    >>> ref = SampledReference(np.arange(10) * 0.1, 0.02 * (np.arange(10) * 0.1))
    >>> ref.evaluate([0.35]).round(6).tolist()
    [[0.007, 0.02, 0.0, 0.0]]
    """

    kind: ClassVar[str] = "file"

    times: Any
    values: Any
    source: str = ""

    def __post_init__(self) -> None:
        from scipy.interpolate import make_interp_spline

        t = np.array(self.times, dtype=np.float64)
        v = np.array(self.values, dtype=np.float64)
        if t.ndim != 1 or t.shape != v.shape:
            raise ValueError("times, values: must be 1-D arrays of one length")
        if t.size < 6:
            raise ValueError(f"times: needs at least 6 samples for the quintic spline (got {t.size})")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("times, values: must be finite")
        if not np.all(np.diff(t) > 0):
            raise ValueError("times: must be strictly increasing")
        t.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "_spline", make_interp_spline(t, v, k=5))

    @classmethod
    def from_csv(cls, path: str, column: str = "r") -> "SampledReference":
        """Read the columns ``t`` [s] and ``column`` [m] of a CSV file with a header row.

        Header cells may carry their unit (``t [s],r [m]``, as ehservo writes them).
        """
        from ehservo.core.csvfile import read_rows

        try:
            rows = read_rows(path)
        except OSError as exc:
            raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: cannot read: not a text (UTF-8) CSV file") from None
        from ehservo.sim.timeseries import split_header

        try:
            cells = [split_header(cell) for cell in rows[0]] if rows else []
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        header = [name for name, _ in cells]
        units = dict(cells)
        for name, want in (("t", "s"), (column, "m")):
            if units.get(name) not in (None, want):
                raise ValueError(f"{path}: column {name}: unit [{units[name]}]; a reference is read in {want}")
        for name in ("t", column):
            if name not in header:
                raise ValueError(f"{path}: missing column {name!r} (columns: {', '.join(header)})")
        it, ic = header.index("t"), header.index(column)
        data = np.empty((len(rows) - 1, 2))
        for k, row in enumerate(rows[1:], start=1):
            for j, (index, name) in enumerate(((it, "t"), (ic, column))):
                try:
                    data[k - 1, j] = float(row[index])
                except (ValueError, IndexError):
                    raise ValueError(f"{path}: column {name}, row {k}: not a number") from None
        try:
            return cls(data[:, 0], data[:, 1], source=str(path))
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the spline and its derivatives; see :class:`Reference`."""
        times = _as_times(t)
        inside = (times >= self.times[0]) & (times <= self.times[-1])
        out = np.zeros((times.size, 4))
        for order in range(4):
            out[inside, order] = self._spline(times[inside], nu=order)
        out[times < self.times[0], 0] = self.values[0]
        out[times > self.times[-1], 0] = self.values[-1]
        return out

    @property
    def final_value(self) -> None:
        """None: a sampled reference is not a step."""
        return None

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": "file", "path": source}``."""
        return {"kind": self.kind, "path": self.source}

    def spec(self) -> str:
        """``file:<source>``."""
        return f"file:{self.source}"
