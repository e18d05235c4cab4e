"""Figures of single runs (matplotlib, headless ``Agg`` backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ehservo.core.plot import pyplot

__all__ = ["plot_response", "short_reference"]


def short_reference(ref) -> str:
    """A short description of a reference for titles: ``'step 20 mm at 1 s'``, ``'sine 20 mm, 1.257 rad/s'``.

    Examples
    --------
    >>> from ehservo.sim.signals import parse_reference
    >>> short_reference(parse_reference("sine:amp=20mm,omega=0.4pi"))
    'sine 20 mm, 1.257 rad/s'
    >>> short_reference(parse_reference("step:final=20mm,at=1s,initial=5mm"))
    'step 5 mm to 20 mm at 1 s'
    """
    kind = getattr(ref, "kind", "")
    if kind in ("step", "smoothstep"):
        start = f"{ref.initial * 1e3:.4g} mm to " if ref.initial else ""
        return f"{kind} {start}{ref.final * 1e3:.4g} mm at {ref.at:.4g} s"
    if kind == "sine":
        offset = f" about {ref.offset * 1e3:.4g} mm" if getattr(ref, "offset", 0.0) else ""
        return f"sine {ref.amplitude * 1e3:.4g} mm, {ref.omega:.4g} rad/s{offset}"
    return kind or type(ref).__name__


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
    ctrl = result.config.get("controller", {}).get("kind", "")
    plant = result.config.get("plant", {}).get("kind", "")
    if extra:
        from ehservo.sim.timeseries import column_units

        units = column_units(extra, ctrl, plant)
        for name in extra:
            unit = units[name]
            axes[3].plot(result.t, result.signals[name], lw=0.8,
                         label=f"{name} [{unit}]" if unit else name)
        axes[3].legend(loc="best", fontsize=8)
        shown = {units[n] for n in extra}
        axes[3].set_ylabel(f"{' / '.join(extra)} [{shown.pop()}]" if len(shown) == 1 and None not in shown
                           else "internal")
    axes[-1].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.suptitle(title or f"{ctrl} on {plant}: {short_reference(result.reference)}", fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig
