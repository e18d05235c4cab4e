"""The data contract of ``ehservo identify``: a CSV file of one rig experiment.

Columns (header row, SI units, any order, other columns ignored):

=========  ========  =====================================================
``t``      s         sample instants, increasing, uniform sampling
``u``      V         the command the controller sent (amplifier input)
``y``      m         measured piston position
``r``      m         optional: the position reference (closed-loop data)
``P1, P2`` Pa        optional: chamber pressures
``F_L``    N         optional: external load force
=========  ========  =====================================================

A header cell may carry its unit, ``name [unit]``, as ehservo's own
``timeseries.csv`` writes it; a unit other than the SI one above is refused
(``y [mm]``: ehservo reads metres). That file is valid input; when it has a ``y_meas``
column (the position after sensor noise and ADC, written when the DAQ is not
ideal) that column is the measurement, since its ``y`` is the true position,
which a rig does not give.

Every problem raises ``DataError`` (a ``ValueError``) with one line naming the
file, the column and the row (rows count the data lines, the header is row 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ehservo.core.csvfile import read_rows

__all__ = [
    "DataError", "Dataset", "read_dataset", "dataset_from_arrays", "dataset_from_result", "write_dataset",
    "require_samples", "require_information", "noise_floor", "REQUIRED", "OPTIONAL",
]

REQUIRED: tuple[str, ...] = ("t", "u", "y")
#: the SI unit of every column read
UNITS: dict[str, str] = {"t": "s", "u": "V", "y": "m", "y_meas": "m", "r": "m", "P1": "Pa", "P2": "Pa",
                         "F_L": "N"}
OPTIONAL: tuple[str, ...] = ("r", "P1", "P2", "F_L")
#: pressure channels that enter the residual when logged
PRESSURES: tuple[str, ...] = ("P1", "P2")
#: relative tolerance on the sampling period (CSV values are rounded)
_DT_RTOL = 1e-3


class DataError(ValueError):
    """A data file breaks the contract (message: file, column, row, problem)."""


@dataclass(frozen=True)
class Dataset:
    """One experiment, checked; time starts at 0.

    Attributes
    ----------
    source : str
        File name (for messages).
    t : ndarray
        Sample instants [s], ``t[0] = 0``, uniform with period ``ts``.
    u, y : ndarray
        Command [V] and measured position [m].
    r : ndarray or None
        Reference [m] (closed-loop data).
    channels : dict
        Optional logged signals by name (``P1``, ``P2`` [Pa], ``F_L`` [N]).
    y_column : str
        The CSV column read as the measured position (``y`` or ``y_meas``).
    """

    source: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    r: np.ndarray | None = None
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    y_column: str = "y"

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def ts(self) -> float:
        """Sampling period [s]."""
        return float(self.t[-1] / (self.n - 1))

    @property
    def duration(self) -> float:
        """``(n - 1) ts`` [s]."""
        return float(self.t[-1])

    @property
    def pressures(self) -> dict[str, np.ndarray]:
        """The logged pressure channels."""
        return {k: v for k, v in self.channels.items() if k in PRESSURES}

    @property
    def load(self) -> np.ndarray | None:
        """Logged load force [N], or None."""
        return self.channels.get("F_L")

    def segment(self, start: float, stop: float) -> "Dataset":
        """The samples with ``start <= t <= stop`` (time restarted at 0)."""
        keep = (self.t >= start - 1e-12) & (self.t <= stop + 1e-12)
        return dataset_from_arrays(
            {"t": self.t[keep], "u": self.u[keep], "y": self.y[keep],
             **({"r": self.r[keep]} if self.r is not None else {}),
             **{k: v[keep] for k, v in self.channels.items()}},
            source=f"{self.source}[{start:g}..{stop:g} s]",
        )


def require_information(data: "Dataset") -> "Dataset":
    """Refuse a record that holds no information about the plant, before any fit.

    A constant measured position (``y``), or a constant command ``u`` with no
    varying reference ``r``, leaves every parameter unidentifiable: an
    output-error fit would end anywhere in its box with meaningless, tight
    intervals. Returns ``data``.

    Raises
    ------
    DataError
        Naming the file and the column.
    """
    if not np.ptp(data.y) > 0.0:
        raise _fail(data.source, data.y_column, None,
                    f"constant ({data.y[0]:g} m over {data.n} samples): the record holds no information about "
                    f"the plant; excite it (ehservo excite) and record again")
    if not np.ptp(data.u) > 0.0 and (data.r is None or not np.ptp(data.r) > 0.0):
        raise _fail(data.source, "u", None,
                    f"constant ({data.u[0]:g} V over {data.n} samples) and no varying reference r: the plant was "
                    f"not excited; nothing can be identified")
    return data


def _fail(source: str, column: str | None, row: int | None, problem: str) -> DataError:
    where = [source]
    if column is not None:
        where.append(f"column {column}")
    if row is not None:
        where.append(f"row {row}")
    return DataError(f"{', '.join(where)}: {problem}")


def read_dataset(path: str | Path, *, stroke: float = 0.1, u0: float = 10.0,
                 supply_pressure: float = 5e6) -> Dataset:
    """Read and check an experiment CSV (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The CSV file.
    stroke, u0, supply_pressure : float
        Plausibility limits [m, V, Pa] (the plant's half stroke, amplifier
        limit and supply pressure): a ``y`` beyond the stroke looks like
        millimetres, a ``u`` far beyond ``u0`` like millivolts, pressures all
        below 1 kPa with a MPa supply like bar or MPa.

    Raises
    ------
    DataError
        One line naming the file, the column and the row.
    """
    source = str(path)
    try:
        rows = read_rows(path)  # a BOM and leading '#' lines are skipped
    except OSError as exc:
        raise _fail(source, None, None, f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise _fail(source, None, None, "not a text (UTF-8) CSV file") from None
    if not rows:
        raise _fail(source, None, None, "empty file; expected a header row t,u,y,...")
    header = _names(source, rows[0])
    for name in REQUIRED:
        if name not in header:
            raise _fail(source, name, None, f"missing column (the file has: {', '.join(header)})")
    y_column = "y_meas" if "y_meas" in header else "y"
    wanted = {"t": "t", "u": "u", "y": y_column}
    wanted.update({name: name for name in OPTIONAL if name in header})
    index = {key: header.index(col) for key, col in wanted.items()}
    body = [row for row in rows[1:] if any(cell.strip() for cell in row)]
    values = {key: np.empty(len(body)) for key in wanted}
    for k, row in enumerate(body, start=1):
        for key, j in index.items():
            try:
                values[key][k - 1] = float(row[j])
            except IndexError:
                raise _fail(source, wanted[key], k, f"missing value (row has {len(row)} cells)") from None
            except ValueError:
                raise _fail(source, wanted[key], k, f"not a number: {row[j].strip()!r}") from None
    return dataset_from_arrays(values, source=source, y_column=y_column, stroke=stroke, u0=u0,
                               supply_pressure=supply_pressure)


def _names(source: str, cells: list[str]) -> list[str]:
    """Column names of a header row; ``name [unit]`` cells must carry the SI unit."""
    from ehservo.sim.timeseries import split_header

    names = []
    for cell in cells:
        try:
            name, unit = split_header(cell)
        except ValueError:
            raise _fail(source, cell.strip(), 0, "malformed header cell") from None
        want = UNITS.get(name)
        if unit is not None and want is not None and unit.strip() != want:
            raise _fail(source, name, 0, f"unit [{unit}]; ehservo reads {name} in {want}")
        names.append(name)
    return names


def dataset_from_arrays(columns: dict[str, np.ndarray], *, source: str = "data", y_column: str = "y",
                        stroke: float = 0.1, u0: float = 10.0,
                        supply_pressure: float = 5e6) -> Dataset:
    """Check columns (``t``, ``u``, ``y`` and optional ones) and build a ``Dataset``.

    The checks and messages are those of ``read_dataset``.
    """
    names = {"y": y_column}
    cols = {}
    for key, value in columns.items():
        if key not in REQUIRED + OPTIONAL:
            raise _fail(source, key, None, f"unknown column; known: {', '.join(REQUIRED + OPTIONAL)}")
        cols[key] = np.asarray(value, dtype=np.float64).ravel()
    for name in REQUIRED:
        if name not in cols:
            raise _fail(source, name, None, "missing column")
    n = cols["t"].size
    if n < 2:
        raise _fail(source, None, None, f"{n} data row(s); need at least 2")
    for key, value in cols.items():
        if value.size != n:
            raise _fail(source, names.get(key, key), None, f"{value.size} values, but t has {n}")
        bad = np.flatnonzero(~np.isfinite(value))
        if bad.size:
            raise _fail(source, names.get(key, key), int(bad[0]) + 1, f"non-finite value {float(value[bad[0]])}")
    _check_time(source, cols["t"])
    _check_scale(source, cols, names, stroke=stroke, u0=u0, supply_pressure=supply_pressure)
    t = cols.pop("t")
    t = t - t[0]
    # uniform grid exactly (the CSV rounding is below _DT_RTOL)
    t = np.arange(n) * (t[-1] / (n - 1))
    return Dataset(source=source, t=t, u=cols.pop("u"), y=cols.pop("y"), r=cols.pop("r", None),
                   channels=cols, y_column=y_column)


def _check_time(source: str, t: np.ndarray) -> None:
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0])
        raise _fail(source, "t", k + 2, f"not increasing ({float(t[k + 1]):.9g} s after {float(t[k]):.9g} s)")
    period = (t[-1] - t[0]) / (t.size - 1)
    off = np.flatnonzero(np.abs(dt - period) > _DT_RTOL * period)
    if off.size:
        k = int(off[0])
        raise _fail(source, "t", k + 2,
                    f"non-uniform sampling: step {float(dt[k]):.6g} s, the mean period is {period:.6g} s")


def _check_scale(source: str, cols: dict[str, np.ndarray], names: dict[str, str], *, stroke: float,
                 u0: float, supply_pressure: float) -> None:
    y = cols["y"]
    k = int(np.argmax(np.abs(y)))
    if abs(y[k]) > 1.05 * stroke:
        raise _fail(source, names["y"], k + 1,
                    f"|y| = {abs(y[k]):.6g} beyond the stroke {stroke:g} m: millimetres? "
                    "ehservo reads positions in metres")
    u = cols["u"]
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) > 1.5 * u0:
        raise _fail(source, "u", k + 1,
                    f"|u| = {abs(u[k]):.6g} far beyond the amplifier limit {u0:g} V: millivolts? "
                    "ehservo reads commands in volts")
    for name in PRESSURES:
        if name not in cols:
            continue
        p = cols[name]
        k = int(np.argmax(np.abs(p)))
        top = abs(p[k])
        if top > 2.0 * supply_pressure:
            raise _fail(source, name, k + 1,
                        f"{top:.6g} Pa, over twice the supply pressure {supply_pressure:g} Pa")
        if 0.0 < top < 1e-3 * supply_pressure and supply_pressure > 1e5:
            raise _fail(source, name, k + 1,
                        f"largest value {top:.6g} is below {1e-3 * supply_pressure:g}: bar or MPa? "
                        "ehservo reads pressures in Pa")


def require_samples(data: Dataset, n_free: int) -> None:
    """Raise ``DataError`` when the record has fewer samples than free parameters."""
    if data.n < max(n_free + 1, 2):
        raise _fail(data.source, None, None,
                    f"{data.n} samples, fewer than needed for {n_free} free parameter(s)")


def noise_floor(values: np.ndarray) -> float:
    """Rough white-noise level of a sampled signal: MAD of the second difference / sqrt(6).

    A smooth signal's second difference is small at the sampling rate; white
    noise of standard deviation s gives one of standard deviation s sqrt(6).
    """
    d2 = np.diff(np.asarray(values, dtype=np.float64), 2)
    if d2.size == 0:
        return 0.0
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return 1.4826 * mad / math.sqrt(6.0)


def dataset_from_result(result, *, pressure_noise: float = 0.0, pressure_bits: int = 0,
                        rng: int | np.random.Generator | None = 0, source: str = "simulation",
                        pressures: bool = True) -> Dataset:
    """The record a rig would log of a simulated run (``SimulationResult``).

    The position is the DAQ's measurement (``y_meas``, with sensor noise and
    ADC) when the run had one, else the true ``y``. Pressures (bench runs,
    ``pressures=True``) get Gaussian noise of ``pressure_noise`` [Pa rms] and,
    with ``pressure_bits > 0``, the quantisation of an ADC spanning
    ``[0, Ps]`` (``Ps`` from the run's plant).
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    sig = result.signals
    cols: dict[str, np.ndarray] = {"t": result.t, "u": result.u, "y": sig.get("y_meas", result.y),
                                   "r": result.r}
    if pressures and "P1" in sig:
        ps = float(result.config["plant"]["parameters"]["Ps"])
        for name in PRESSURES:
            p = sig[name] + pressure_noise * gen.standard_normal(result.t.size)
            if pressure_bits > 0:
                q = ps / 2.0**pressure_bits
                p = np.clip(np.rint(p / q) * q, 0.0, ps)
            cols[name] = p
    if "F_L" in sig:
        cols["F_L"] = sig["F_L"]
    return dataset_from_arrays(cols, source=source, y_column="y_meas" if "y_meas" in sig else "y")


def write_dataset(data: Dataset, path: str | Path) -> Path:
    """Write a ``Dataset`` as a CSV (``name [unit]`` header) that ``read_dataset`` reads back."""
    cols = {"t": data.t, "u": data.u, "y": data.y}
    if data.r is not None:
        cols["r"] = data.r
    cols.update(data.channels)
    path = Path(path)
    np.savetxt(path, np.column_stack(list(cols.values())), delimiter=",",
               header=",".join(f"{name} [{UNITS[name]}]" for name in cols), comments="", fmt="%.12g")
    return path
