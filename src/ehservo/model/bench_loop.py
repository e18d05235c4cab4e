"""The bench's loop kernels: one step kernel per integrator, so a run compiles only its own.

``BenchPlant.step_kernels`` names them; ``ehservo.sim.codegen`` generates the loop once per
integrator (loop families ``bench_rk4`` and ``bench_dp54``, ``Plant.loop_family``). Both
integrators are large compiled functions (RK4 with the contact split, ``bench.bench_step``:
about 30 s of compilation; DP54, ``bench_adaptive.dp54_period``: about 60-90 s), and a loop
that chose between them at run time compiled both into every entry point, although the
default ``"rk4"`` never calls DP54 (docs/performance.md, "Compilation").

The loop's state tuple is the 7 bench states, the DP54 step-size proposal, its
controller's memory and the right-hand side at the state with its load and validity
(``bench_adaptive.bench_loop_state``); RK4 carries the last eleven through unchanged.
The arithmetic is that of the former run-time choice, bit for bit.
"""

from __future__ import annotations

from numba import njit

from ehservo.model.bench import bench_step
from ehservo.model.bench_adaptive import bench_loop_state, bench_mech, loop_period
from ehservo.model.integrator import I_SUBSTEPS, I_TOL

__all__ = ["bench_loop_state", "bench_loop_step_rk4", "bench_loop_step_dp54", "bench_mech"]


@njit(cache=True, inline="always")
def bench_loop_step_rk4(pp, x, u, load, ts, integ):
    """One controller period of the loop's state tuple by RK4 (``integ``'s sub-steps)."""
    n = bench_step(pp, (x[0], x[1], x[2], x[3], x[4], x[5], x[6]), u, load, ts, int(integ[I_SUBSTEPS]))
    return (n[0], n[1], n[2], n[3], n[4], n[5], n[6], x[7], x[8], x[9], x[10], x[11], x[12], x[13], x[14], x[15],
            x[16], x[17])


@njit(cache=True, inline="always")
def bench_loop_step_dp54(pp, x, u, load, ts, integ):
    """One controller period of the loop's state tuple by DP54 (``integ``'s tolerance)."""
    return loop_period(pp, x, u, load, ts, integ[I_TOL])
