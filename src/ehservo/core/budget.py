"""Size of a run before it is allocated: refuse what cannot fit, with the number and the limit.

A closed-loop run of ``duration`` at controller period ``ts`` has
``N = duration / ts + 1`` samples. :func:`estimate_run_size` turns that, the
batch size and the number of logged signals into the bytes the simulation
holds at once (arrays of float64, with a factor for the copies made when the
results are stacked, written and analysed) and the bytes of the CSV it would
write. :func:`check_run_size` raises :class:`RunTooLarge` (a ``ValueError``, so
one line and exit 2 on the command line) before anything is allocated when
the memory exceeds the limit:

* memory: ``EHSERVO_MEMORY_LIMIT`` (bytes, or with a k/M/G suffix, e.g. ``8G``)
  if set, else the memory the system reports available (``MemAvailable``),
  else half the physical memory;
* CSV: the free space of the folder it goes to (:func:`check_csv_size`).

The estimate is an upper bound of the right order, not an accounting: it
exists to turn a ``MemoryError`` after minutes of swapping into an immediate
one-line refusal.

Counts that multiply work or processes (sub-steps, agents, iterations,
samples, workers, jobs ...) have fixed limits, :data:`COUNT_LIMITS` and
:func:`process_limit` (4 worker processes per CPU); every command checks its
options against them before anything starts (:func:`check_count`), with the
number and the limit in the message.
"""

from __future__ import annotations

import math
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

__all__ = ["RunSize", "RunTooLarge", "estimate_run_size", "check_run_size", "check_csv_size",
           "memory_limit", "format_bytes", "COUNT_LIMITS", "count_limit", "check_count", "check_processes",
           "process_limit", "cpu_count"]

_FLOAT = 8  # bytes per float64
_CSV_VALUE = 16  # bytes per CSV value: "%.12g" text, about 14 characters, plus the separator
_LOGGED_COPIES = 3  # logged runs: the arrays, the stacked CSV table, metric temporaries


class RunTooLarge(ValueError):
    """A run would need more memory or disk than there is (one line with both numbers)."""


@dataclass(frozen=True)
class RunSize:
    """What a run would hold.

    Attributes
    ----------
    samples : int
        Samples per run, ``duration / ts + 1``.
    batch : int
        Runs simulated at once.
    columns : int
        CSV columns of one logged run.
    memory_bytes : int
        Peak memory estimate of the simulation and its results.
    csv_bytes : int
        Size estimate of one run's ``timeseries.csv``.
    """

    samples: int
    batch: int
    columns: int
    memory_bytes: int
    csv_bytes: int


def format_bytes(n: float) -> str:
    """``1.5 GB``-style size (powers of 1000).

    Examples
    --------
    >>> format_bytes(454e6)
    '454 MB'
    >>> format_bytes(2.5e13)
    '25 TB'
    """
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 999.5 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    raise AssertionError  # pragma: no cover


def _parse_bytes(text: str) -> int:
    match = re.fullmatch(r"\s*([0-9.eE+]+)\s*([kKmMgGtT]?)i?[bB]?\s*", text)
    if not match:
        raise ValueError(f"EHSERVO_MEMORY_LIMIT: not a size in bytes (got {text!r}; e.g. 8G)")
    try:
        value = float(match.group(1))
    except ValueError:
        raise ValueError(f"EHSERVO_MEMORY_LIMIT: not a size in bytes (got {text!r}; e.g. 8G)") from None
    scale = {"": 1, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12}[match.group(2).lower()]
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"EHSERVO_MEMORY_LIMIT: must be > 0 (got {text!r})")
    return int(value * scale)


#: runs whose estimate is below this fit on any machine ehservo runs on; the memory limit is only
#: looked up (``/proc/meminfo``) above it
_ALWAYS_FITS = 64 * 2**20


def memory_limit() -> tuple[int, str]:
    """The memory a run may use [bytes] and where that number comes from."""
    env = os.environ.get("EHSERVO_MEMORY_LIMIT")
    if env:
        return _parse_bytes(env), "EHSERVO_MEMORY_LIMIT"
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "available memory"
    except OSError:  # pragma: no cover - not Linux
        pass
    try:  # pragma: no cover - not Linux
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2, "half the physical memory"
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return 2**33, "default 8.6 GB"


def estimate_run_size(duration: float, ts: float, *, batch: int = 1, states: int = 3,
                      signals: int = 4, log: bool = True) -> RunSize:
    """Estimate the memory and CSV size of ``batch`` runs of ``duration`` at period ``ts``.

    Parameters
    ----------
    duration, ts : float
        Run length and controller period [s], finite and > 0.
    batch : int
        Runs simulated together (a tuning population, a case's controllers).
    states, signals : int
        Plant states and controller signals logged per run.
    log : bool
        Whether every signal is recorded (``simulate``, reports) or only the
        output and the control (tuning).

    Examples
    --------
    >>> s = estimate_run_size(10.0, 1e-3)
    >>> s.samples, s.columns
    (10001, 17)
    """
    samples = int(math.floor(duration / ts + 0.5)) + 1
    # per logged run: t, r, y, u, e, clamped, y_meas, 3 estimates, the states, the signals
    columns = 10 + states + signals
    shared = 7  # t, reference (4 columns), load, noise
    if log:
        per_run = (9 + states + signals) * _LOGGED_COPIES
    else:
        per_run = 3  # y, u, e
    memory = _FLOAT * samples * (shared + batch * per_run)
    return RunSize(samples=samples, batch=batch, columns=columns, memory_bytes=memory,
                   csv_bytes=_CSV_VALUE * samples * columns)


def _describe(duration: float, ts: float, size: RunSize) -> str:
    runs = f" x {size.batch} runs" if size.batch > 1 else ""
    return f"duration {duration:g} s at ts {ts:g} s is {size.samples:,} samples{runs}"


def check_run_size(duration: float, ts: float, *, batch: int = 1, states: int = 3, signals: int = 4,
                   log: bool = True, limit: int | None = None) -> RunSize | None:
    """Refuse a run whose memory estimate exceeds the limit; return its size.

    Invalid ``duration`` / ``ts`` / ``batch`` (non-finite, <= 0) are left to the
    caller's own validation: ``None`` is returned.

    Raises
    ------
    RunTooLarge
        With the estimate and the limit.

    Examples
    --------
    >>> check_run_size(1e3, 1e-6, limit=10**9)
    Traceback (most recent call last):
    ...
    ehservo.core.budget.RunTooLarge: duration 1000 s at ts 1e-06 s is 1,000,000,001 samples: about 440 GB \
of memory, above the limit of 1 GB (given); shorten the run or lengthen ts
    """
    try:
        duration, ts = float(duration), float(ts)
        batch = int(batch)
    except (TypeError, ValueError, OverflowError):
        return None
    if not (math.isfinite(duration) and math.isfinite(ts) and duration > 0 and ts > 0 and batch > 0):
        return None
    if not math.isfinite(duration / ts) or duration / ts > 1e18:
        raise RunTooLarge(f"duration {duration:g} s at ts {ts:g} s: too many samples "
                          f"({duration / ts:.3g})")
    size = estimate_run_size(duration, ts, batch=batch, states=states, signals=signals, log=log)
    if limit is None and size.memory_bytes <= _ALWAYS_FITS and not os.environ.get("EHSERVO_MEMORY_LIMIT"):
        return size  # small enough for any machine: no need to ask the system (a tuning loop calls this)
    if limit is None:
        limit, source = memory_limit()
    else:
        source = "given"
    if size.memory_bytes > limit:
        raise RunTooLarge(f"{_describe(duration, ts, size)}: about {format_bytes(size.memory_bytes)} "
                          f"of memory, above the limit of {format_bytes(limit)} ({source}); "
                          f"shorten the run or lengthen ts" + (", or use fewer runs at once" if batch > 1 else ""))
    return size


def check_csv_size(size: RunSize, folder: str | Path, *, runs: int = 1, option: str = "--out") -> None:
    """Refuse to write ``runs`` CSV files of ``size`` into ``folder`` when the disk lacks the space."""
    folder = Path(os.path.abspath(folder))
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        free = shutil.disk_usage(probe).free
    except OSError:  # pragma: no cover
        return
    need = size.csv_bytes * runs
    if need > free:
        raise RunTooLarge(f"{option}: the time series would take about {format_bytes(need)} of CSV, "
                          f"more than the {format_bytes(free)} free in {probe}")


# --------------------------------------------------------------------------- counts
#: The largest value of each option that multiplies work or processes, checked before anything
#: starts (the CLI's ``click.IntRange(max=...)``; the library checks ``substeps`` itself). Each is
#: far above any useful value: a run of 10 s at 1 ms with 10,000 sub-steps is 10^8 RK4 steps, a
#: tuning of 10,000 agents x 100,000 iterations 10^9 candidates.
COUNT_LIMITS: dict[str, int] = {
    "substeps": 10_000,       # RK4 sub-steps per controller period
    "agents": 10_000,         # a GWO pack (tune, identify)
    "iterations": 100_000,    # GWO iterations (tune, identify)
    "max_evals": 100_000,     # least-squares evaluations (identify)
    "samples": 1_000_000,     # Monte Carlo samples (robustness); the table holds every one
    "robust_samples": 100_000,  # sampled plants per robust cost (tune --vary)
    "noise_seeds": 10_000,    # sensor-noise seeds (tune: every run once per seed)
    "chunk_size": 100_000,    # runs per Dask task (one batch in a worker's memory)
    "worst": 1_000,           # worst cases written as run.json
    "sines": 10_000,          # lines of a multisine (excite)
}

#: worker processes per CPU at most (Dask workers, report workers); each loads numpy and the
#: simulation (about 150-250 MB)
PROCESSES_PER_CPU = 4


def count_limit(name: str) -> int:
    """The limit of the count ``name`` (:data:`COUNT_LIMITS`)."""
    return COUNT_LIMITS[name]


def cpu_count() -> int:
    """CPUs this process may use (its affinity mask on Linux)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def process_limit() -> int:
    """The most local worker processes a command starts: :data:`PROCESSES_PER_CPU` per CPU, at least 4."""
    return max(4, PROCESSES_PER_CPU * cpu_count())


def check_count(option: str, value: int, limit: int, what: str = "") -> int:
    """Refuse ``value`` above ``limit`` with both numbers (:class:`RunTooLarge`); return ``value``.

    Examples
    --------
    >>> check_count("--workers", 1000, 8, "worker processes (4 per CPU)")
    Traceback (most recent call last):
    ...
    ehservo.core.budget.RunTooLarge: --workers: 1,000 worker processes (4 per CPU) is above the limit of 8
    """
    if value > limit:
        noun = f" {what}" if what else ""
        raise RunTooLarge(f"{option}: {value:,}{noun} is above the limit of {limit:,}")
    return value


def check_processes(option: str, value: int | None) -> int | None:
    """Refuse more local worker processes than :func:`process_limit`; return ``value``."""
    if value is None:
        return None
    return check_count(option, value, process_limit(),
                       f"worker processes ({PROCESSES_PER_CPU} per CPU on {cpu_count()} CPUs)")
