"""The result objects of ``simulate`` and ``simulate_batch`` (re-exported by
:mod:`ehservo.sim.simulation`)."""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SimulationResult", "BatchResult"]


@dataclass(frozen=True)
class SimulationResult:
    """One closed-loop run.

    Attributes
    ----------
    t, r, y, u, e : ndarray
        Time [s], reference [m], true position [m], controller output after the
        actuator limit [V] and tracking error ``r - y`` [m]. ``t`` and ``r`` are
        read-only: every run of that grid and reference shares them (``.copy()``
        gives one to change).
    signals : dict of str to ndarray
        Every other recorded signal, in CSV column order: controller internals
        (``s``, ``p`` ...), ``clamped`` (1 where the actuator limit engaged),
        ``y_meas`` [m] when the data-acquisition path is not ideal, the
        estimator's ``est_pos, est_vel, est_acc`` [m, m/s, m/s^2] when an
        estimator is used, the plant states (``x_pos`` ...) and the load force
        ``F_L`` [N] when one is applied.
    config : dict
        The full configuration (what ``run.json`` holds).
    reference : object
        The reference signal object.
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    e: np.ndarray
    signals: dict[str, np.ndarray]
    config: dict[str, Any]
    reference: Any = field(repr=False)

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """All columns of ``to_csv`` in order."""
        return {"t": self.t, "r": self.r, "y": self.y, "u": self.u, "e": self.e, **self.signals}

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame``, one column per CSV column (SI; ``attrs["units"]``
        maps each column to its unit, as the CSV header states it). Needs the ``pandas`` extra."""
        from ehservo.core.frames import require_pandas
        from ehservo.sim.timeseries import header, split_header

        pd = require_pandas("SimulationResult")
        frame = pd.DataFrame({k: np.asarray(v) for k, v in self.columns.items()})
        frame.attrs["units"] = dict(split_header(cell) for cell in header(self))
        return frame

    def to_csv(self, path: str | Path) -> Path:
        """Write the time series (SI units, header ``t [s],r [m],y [m],u [V],e [m],...``;
        ``ehservo.sim.timeseries``)."""
        from ehservo.sim.timeseries import write_timeseries_csv

        return write_timeseries_csv(self, path)

    def metrics(self, *, band: float = 0.05, cutoff_hz: float = 50.0) -> dict[str, float | None]:
        """The metrics of docs/equations.md §7 that apply to this reference, as a dict.

        Step-like references give the step metrics, sines the attenuation and
        phase lag (fitted over the whole periods after the first, or over the
        whole record when it holds a single period: ``metrics.sine_fit_start``);
        tracking and effort metrics are always present.
        """
        from ehservo.analysis.select import reference_metrics

        return reference_metrics(self.t, self.y, self.u, self.e, self.reference, band=band, cutoff_hz=cutoff_hz)

    def plot(self, path: str | Path | None = None, *, title: str | None = None):
        """Reference vs output [mm], error [mm] and control [V]; saved to ``path`` if given."""
        from ehservo.sim.plotting import plot_response

        return plot_response(self, path, title=title)

    def write(self, out_dir: str | Path) -> dict[str, Path]:
        """Write ``timeseries.csv``, ``metrics.json``, ``run.json`` and ``response.png``."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        files = {
            "timeseries": self.to_csv(out_dir / "timeseries.csv"),
            "metrics": out_dir / "metrics.json",
            "run": out_dir / "run.json",
            "response": out_dir / "response.png",
        }
        files["metrics"].write_text(json.dumps(self.metrics(), indent=2) + "\n", encoding="utf-8")
        files["run"].write_text(json.dumps(self.config, indent=2) + "\n", encoding="utf-8")
        self.plot(files["response"])
        return files


@dataclass(frozen=True)
class BatchResult:
    """B runs of the same plant and controller types on a common time grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time [s]; read-only (shared by the runs of this grid, see :class:`SimulationResult`).
    r : ndarray, shape (N,)
        Reference position [m]; read-only, as ``t``.
    y, u : ndarray, shape (B, N)
    e : ndarray, shape (B, N)
        Tracking error ``r - y``, computed on first access.
    failed : ndarray of bool, shape (B,)
        True where the integration became non-finite (y, u are NaN from there).
    fail_time : ndarray, shape (B,)
        Time of the first non-finite sample, NaN where the run succeeded.
    stopped : ndarray of bool, shape (B,), optional
        True where the run stopped early, its error index above its
        ``stop_above`` (``simulate_batch``; y, u NaN after the stop). None for
        a result built without it.
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    failed: np.ndarray
    fail_time: np.ndarray
    runs: tuple[SimulationResult, ...] = field(default=(), repr=False)
    stopped: np.ndarray | None = None

    @functools.cached_property
    def e(self) -> np.ndarray:
        """Tracking error ``r - y`` [m], shape (B, N) (built when first asked for)."""
        return self.r[None, :] - self.y

    def __len__(self) -> int:
        return self.y.shape[0]

    def to_pandas(self):
        """The batch as a long ``pandas.DataFrame``: columns ``run, t, r, y, u, e, failed``, one row per run
        and sample (run-major). Needs the ``pandas`` extra."""
        from ehservo.core.frames import require_pandas

        pd = require_pandas("BatchResult")
        b, n = self.y.shape
        return pd.DataFrame({"run": np.repeat(np.arange(b), n), "t": np.tile(self.t, b),
                             "r": np.tile(self.r, b), "y": self.y.ravel(), "u": self.u.ravel(),
                             "e": self.e.ravel(), "failed": np.repeat(self.failed, n)})

    def __getitem__(self, i: int) -> SimulationResult:
        """The i-th run with all its signals (only when logged)."""
        if not self.runs:
            raise IndexError("run the batch with log=True to get per-run results")
        return self.runs[i]
