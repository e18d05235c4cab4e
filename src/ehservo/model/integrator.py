"""How a nonlinear plant is integrated over each controller period: the ``integrator`` option.

Linear plants are advanced exactly (``x+ = Ad x + Bd u``) and ignore it. The bench
(``ehservo.model.bench``) has two integrators:

``"dp54"`` (default, ``DEFAULT_METHOD``)
    Dormand-Prince 5(4) with error control inside each period
    (``ehservo.model.bench_adaptive``; docs/bench.md, "Integration"): the step
    size follows the local error, estimated by the embedded 4th-order solution,
    against ``tol`` times a scale per state. ``tol`` (default ``DEFAULT_TOL``)
    is the one accuracy option.
``"rk4"``
    Classic Runge-Kutta with ``substeps`` fixed sub-steps per period (default:
    the plant's ``default_substeps``, 10 on the bench), the integrator of
    earlier versions, bit for bit; it refuses a sub-step beyond its stability
    limit (``BenchPlant.stiffness``).

Why ``"dp54"`` is the default (docs/bench.md, "Integration"): it meets 0.1 um and 1 kPa
against RK4 x200 in every closed-loop case where RK4 x10 does not (7 um on the SMC, whose
switching feeds a small error back into a different switching sequence), runs plants RK4
x10 refuses (a stiffer oil column) without a setting, and costs 0.4-0.6x RK4 x10 on a
PID run and on the Monte Carlo's DSVSC runs. On the noisy SMC of a GWO tuning on the bench
it costs more than RK4 x10 (its candidates reverse the spool every period), which the
tuner's pruning more than makes up (docs/tuning.md, "Pruning").

``Integrator.resolve(integrator, substeps, tol)`` turns the options of
``simulate`` into one ``Integrator``: no ``integrator`` but a ``substeps``
means ``"rk4"``, a ``tol`` alone ``"dp54"`` (so the calls and ``run.json`` files of earlier versions repeat
bit for bit); ``substeps`` belongs to ``"rk4"`` only, ``tol`` to ``"dp54"`` only.

Examples
--------
>>> Integrator.resolve(None, None, None)
Integrator(method='dp54', substeps=None, tol=None)
>>> Integrator.resolve(None, None, 1e-8).method
'dp54'
>>> Integrator.resolve(None, 10, None).method
'rk4'
>>> Integrator("dp54").tol_used
1e-07
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ehservo.core.layout import Layout

__all__ = ["Integrator", "DEFAULT_METHOD", "INTEGRATORS", "INTEGRATOR_LAYOUT", "DEFAULT_TOL", "RK4", "DP54"]

#: integrator names, in code order (the code is the ``method`` field of the packed array)
INTEGRATORS = ("rk4", "dp54")
RK4, DP54 = 0, 1
#: the integrator of a run that names none (see the module docstring)
DEFAULT_METHOD = "dp54"
#: the array the plant's step kernel reads (common to a batch): method code, RK4 sub-steps,
#: the error tolerance of the adaptive method
INTEGRATOR_LAYOUT = Layout("method", "substeps", "tol")
I_METHOD, I_SUBSTEPS, I_TOL = INTEGRATOR_LAYOUT.constants()
#: default tolerance of "dp54" (docs/bench.md, "Integration": it meets 0.1 um and 1 kPa
#: against RK4 with 200 sub-steps in closed loop)
DEFAULT_TOL = 1e-7


@dataclass(frozen=True)
class Integrator:
    """The integrator of a run: ``method`` with its ``substeps`` (rk4) or ``tol`` (dp54).

    ``None`` fields take the defaults: the plant's ``default_substeps`` and
    ``DEFAULT_TOL``.
    """

    method: str = DEFAULT_METHOD
    substeps: int | None = None
    tol: float | None = None

    def __post_init__(self) -> None:
        if self.method not in INTEGRATORS:
            raise ValueError(f"integrator: must be one of {', '.join(INTEGRATORS)} (got {self.method!r})")
        s = self.substeps
        if s is not None:
            if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
                raise ValueError(f"substeps: must be an integer >= 1 (got {s!r})")
            if self.method != "rk4":
                raise ValueError(f"substeps: only with integrator 'rk4' (got integrator {self.method!r}; "
                                 f"'dp54' takes tol)")
        t = self.tol
        if t is not None:
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and 0 < t <= 0.1):
                raise ValueError(f"tol: must be a number in (0, 0.1] (got {t!r})")
            if self.method != "dp54":
                raise ValueError(f"tol: only with integrator 'dp54' (got integrator {self.method!r}; "
                                 f"'rk4' takes substeps)")

    @classmethod
    def resolve(cls, integrator: "str | Integrator | None", substeps: int | None = None,
                tol: float | None = None) -> "Integrator":
        """The ``Integrator`` of ``simulate``'s options (see the module docstring)."""
        if isinstance(integrator, Integrator):
            if substeps is not None or tol is not None:
                raise ValueError("integrator: an Integrator object carries its own substeps and tol")
            return integrator
        if integrator is None:
            integrator = "rk4" if substeps is not None else ("dp54" if tol is not None else DEFAULT_METHOD)
        if not isinstance(integrator, str):
            raise ValueError(f"integrator: must be one of {', '.join(INTEGRATORS)} (got {integrator!r})")
        return cls(integrator, substeps, tol)

    @property
    def tol_used(self) -> float:
        """``tol``, or ``DEFAULT_TOL``."""
        return DEFAULT_TOL if self.tol is None else float(self.tol)

    def substeps_used(self, default_substeps: int) -> int | None:
        """RK4's sub-steps (``substeps`` or the plant's default); None for "dp54"."""
        if self.method != "rk4":
            return None
        return int(default_substeps if self.substeps is None else self.substeps)

    def pack(self, default_substeps: int) -> np.ndarray:
        """The ``INTEGRATOR_LAYOUT`` array for a plant with ``default_substeps``."""
        return INTEGRATOR_LAYOUT.pack({
            "method": float(INTEGRATORS.index(self.method)),
            "substeps": float(self.substeps_used(default_substeps) or 0),
            "tol": self.tol_used if self.method == "dp54" else 0.0,
        })

    def to_config(self, default_substeps: int) -> dict[str, Any]:
        """The ``run.json`` keys ``integrator``, ``substeps`` and ``tol`` (values used)."""
        return {"integrator": self.method, "substeps": self.substeps_used(default_substeps),
                "tol": self.tol_used if self.method == "dp54" else None}
