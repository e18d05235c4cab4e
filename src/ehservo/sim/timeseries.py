"""``timeseries.csv`` with units in the header: ``t [s],r [m],y [m],u [V],...``.

Every column header is ``name [unit]`` (SI units, ``1`` for dimensionless
quantities; controller internals in the volt-scale units their controller
declares, ``Controller.signal_units``); a signal without one physical unit (the
DSVSC's Lyapunov value ``V``) is written as the bare name. :func:`read_timeseries_csv` reads such a file (and the older unit-less
header) back into ``{name: array}``, the names without units.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["column_units", "csv_text", "header", "timeseries_table", "write_timeseries_csv", "write_table_csv",
           "read_timeseries_csv", "split_header"]

#: columns every run has, and the shared optional ones
_COMMON = {"t": "s", "r": "m", "y": "m", "u": "V", "e": "m", "clamped": "1", "y_meas": "m",
           "est_pos": "m", "est_vel": "m/s", "est_acc": "m/s^2", "F_L": "N"}

def column_units(columns: list[str], controller: str = "", plant: str = "") -> dict[str, str | None]:
    """The unit of each column (``None`` where it has no single unit).

    Examples
    --------
    >>> column_units(["t", "y", "s", "x_vel"], "smc", "linear3")
    {'t': 's', 'y': 'm', 's': 'V/s^2', 'x_vel': 'm/s'}
    """
    from ehservo.control.registry import CONTROLLER_CLASSES
    from ehservo.model.registry import PLANTS

    units: dict[str, str | None] = dict(_COMMON)
    for cls in CONTROLLER_CLASSES:  # the controller declares its signals' units
        if cls.name == controller:
            units.update((n, u or None) for n, u in zip(cls.signal_names, cls.signal_units))
    cls = PLANTS.get(plant)
    if cls is not None:
        units.update(zip(cls.state_names, cls.state_units))
    return {name: units.get(name) for name in columns}


def header(result: Any) -> list[str]:
    """``name [unit]`` headers of a ``SimulationResult``'s ``columns``."""
    cfg: dict[str, Any] = result.config
    units = column_units(list(result.columns), cfg.get("controller", {}).get("kind", ""),
                         cfg.get("plant", {}).get("kind", ""))
    return [name if unit is None else f"{name} [{unit}]" for name, unit in units.items()]


#: rows formatted per ``%`` call by :func:`csv_text` (bounds the temporary tuple and string)
_CHUNK_ROWS = 4096


def csv_text(data: np.ndarray, header_line: str = "", *, fmt: str = "%.12g", delimiter: str = ",") -> str:
    """The text ``np.savetxt(f, data, fmt=fmt, delimiter=delimiter, header=header_line, comments="")`` writes.

    Byte for byte the same (``tests/test_report_writing.py`` checks it on random
    arrays with NaN, infinities, -0.0, subnormals ...). A 2-D float64 table in
    ``%.12g`` (the time series) is formatted by compiled code
    (:func:`ehservo.sim.gtext.g12_table`, about a third of Python's time per value);
    other 2-D real tables apply one row format repeated over a block of rows to
    the block's values (``ndarray.tolist`` gives the Python numbers ``%``
    formats, exactly as the NumPy scalars of ``savetxt`` do). Arrays that are
    not 2-D real numbers go through ``np.savetxt`` itself.

    Examples
    --------
    >>> print(csv_text(np.array([[0.1, -0.0], [np.nan, 1e300]]), "a,b"), end="")
    a,b
    0.1,-0
    nan,1e+300
    """
    data = np.asarray(data)
    if data.ndim != 2 or data.dtype.kind not in "fiub":
        import io

        buf = io.StringIO()
        np.savetxt(buf, data, fmt=fmt, delimiter=delimiter, header=header_line, comments="")
        return buf.getvalue()
    parts = [header_line + "\n"] if header_line else []
    if fmt == "%.12g" and data.dtype == np.float64 and len(delimiter) == 1 and delimiter.isascii():
        from ehservo.sim.gtext import g12_table

        parts.append(g12_table(data, delimiter))
        return "".join(parts)
    row = delimiter.join([fmt] * data.shape[1]) + "\n"
    for start in range(0, data.shape[0], _CHUNK_ROWS):
        block = data[start:start + _CHUNK_ROWS]
        parts.append((row * block.shape[0]) % tuple(block.ravel().tolist()))
    return "".join(parts)


def timeseries_table(result: Any) -> tuple[np.ndarray, str]:
    """``result``'s columns as one ``(N, columns)`` array, and the CSV header line (``name [unit]``)."""
    return np.column_stack(list(result.columns.values())), ",".join(header(result))


def write_timeseries_csv(result: Any, path: str | Path) -> Path:
    """Write ``result``'s columns as CSV with a ``name [unit]`` header (``%.12g``).

    The text is what ``np.savetxt(path, data, fmt="%.12g", delimiter=",",
    header=..., comments="")`` writes (:func:`csv_text`), written at once.
    """
    return write_table_csv(*timeseries_table(result), path)


def write_table_csv(data: np.ndarray, header_line: str, path: str | Path) -> Path:
    """Write ``csv_text(data, header_line)`` to ``path`` (what :func:`write_timeseries_csv` writes).

    A float64 table goes to the file as the compiled formatter's bytes
    (:func:`ehservo.sim.gtext.g12_bytes`), without a round trip through ``str``.
    """
    path = Path(path)
    data = np.asarray(data)
    if data.ndim == 2 and data.dtype == np.float64 and os.linesep == "\n":
        from ehservo.sim.gtext import g12_bytes

        with path.open("wb") as fh:  # what text mode writes where line ends are "\n"
            if header_line:
                fh.write((header_line + "\n").encode("utf-8"))
            fh.write(g12_bytes(data))
        return path
    with path.open("w", encoding="utf-8") as fh:  # line ends as np.savetxt's text mode
        fh.write(csv_text(data, header_line))
    return path


_HEADER = re.compile(r"^\s*([^\[\]]+?)\s*(?:\[([^\[\]]*)\])?\s*$")


def split_header(cell: str) -> tuple[str, str | None]:
    """``'x_vel [m/s]'`` -> ``('x_vel', 'm/s')``; ``'alpha'`` -> ``('alpha', None)``.

    Examples
    --------
    >>> split_header("t [s]"), split_header("V")
    (('t', 's'), ('V', None))
    """
    match = _HEADER.match(cell)
    if not match:
        raise ValueError(f"malformed column header {cell!r}")
    return match.group(1), match.group(2)


def read_timeseries_csv(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str | None]]:
    """Read a ``timeseries.csv``: ``({name: column}, {name: unit})``."""
    path = Path(path)
    with path.open(encoding="utf-8") as fh:
        first = fh.readline().strip()
    names, units = zip(*(split_header(c) for c in first.split(","))) if first else ((), ())
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {len(names)} headers but {data.shape[1]} columns")
    return ({n: data[:, i] for i, n in enumerate(names)}, dict(zip(names, units)))
