"""Figures of single runs (matplotlib, headless ``Agg`` backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ehservo.core.plot import pyplot

__all__ = ["plot_response"]


def plot_response(result: Any, path: str | Path | None = None, *, title: str | None = None):
    """Three panels of a ``SimulationResult``: reference and output [mm], error [mm], control [V].

    Controller internals ``s`` or ``p`` get a fourth panel when present.
    Returns the figure (closed after saving when ``path`` is given).
    """
    plt = pyplot()
    extra = [name for name in ("s", "p") if name in result.signals]
    n = 3 + (1 if extra else 0)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n + 0.6), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.plot(result.t, result.r * 1e3, "k--", lw=1.0, label="reference")
    ax.plot(result.t, result.y * 1e3, lw=1.2, label="output")
    if "y_meas" in result.signals:
        ax.plot(result.t, result.signals["y_meas"] * 1e3, lw=0.6, alpha=0.6, label="measured")
    ax.set_ylabel("position [mm]")
    ax.legend(loc="best", fontsize=8)
    axes[1].plot(result.t, result.e * 1e3, lw=1.0)
    axes[1].set_ylabel("error [mm]")
    axes[2].plot(result.t, result.u, lw=0.8)
    axes[2].set_ylabel("control u [V]")
    if extra:
        for name in extra:
            axes[3].plot(result.t, result.signals[name], lw=0.8, label=name)
        axes[3].legend(loc="best", fontsize=8)
        axes[3].set_ylabel("internal")
    axes[-1].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    ctrl = result.config.get("controller", {}).get("kind", "")
    plant = result.config.get("plant", {}).get("kind", "")
    fig.suptitle(title or f"{ctrl} on {plant}: {result.reference.spec()}", fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig
