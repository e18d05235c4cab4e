"""Intervals that stay honest when the model is not exact: the model-error part.

``ehservo.identify.uncertainty`` gives the spread of the estimates under the rig's
noise *if the model structure is right* (the Newey-West and Monte Carlo sandwiches:
"conditional on the model"). A real cylinder differs from the model in structure as
well, and then the residual holds a deterministic part that depends on the
excitation. Two terms measure it (``theta = log((p + offset) / (p_start + offset))``):

1. **Block (cluster) sandwich across records.** Every estimation record is cut into
   blocks of ``BLOCK_SECONDS`` (the last one takes the rest); with ``g_b = J_b^T e_b``
   the score of block ``b`` (its rows of the Jacobian and the scaled residual) and
   ``A = sum_i J_i^T J_i`` over all records::

       Cov_block = B / (B - 1) A^-1 (sum_b g_b g_b^T) A^-1

   the linearised moving-block bootstrap with non-overlapping blocks (Kuensch 1989;
   the cluster-robust sandwich with blocks as clusters, Cameron and Miller 2015):
   it treats a residual correlated over up to a block length, such as model error
   at the excitation's frequencies, as the unit of independence, where the
   Newey-West bandwidth (a few samples) treats it as independent.

2. **Validation discrepancy.** A model with the wrong structure has a
   pseudo-true value that depends on the excitation: fitted to another record it
   moves. The Gauss-Newton step that the validation record asks for from the
   estimate, ``delta = -(J_v^T J_v)^-1 J_v^T e_v`` (its own optimum to first
   order), is one draw of the difference of two records' errors; if each record's
   error has variance ``sigma_m^2``, ``delta`` has ``2 sigma_m^2``, so
   ``se_val = |delta| / sqrt(2)`` per parameter (a one-sample estimate, used only
   with a validation record).

The reported standard error of ``theta`` is::

    se = sqrt( max(se_noise, se_block)^2 + se_val^2 )

and the 95 % interval ``(p + offset) exp(+/- 1.96 se) - offset``. The noise-only
(conditional) standard errors and intervals are kept beside them
(``FitResult.std_error_conditional``, ``ci_conditional``). The coverage of these
intervals over seeded draws of an independent test rig is measured by
``benchmarks/bench_identify_coverage.py`` (docs/identify.md, "Measured").
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ehservo.identify.uncertainty import FitResult, hac_covariance, noise_covariance, summarise

__all__ = ["finish", "block_covariance", "validation_step", "BLOCK_SECONDS"]

#: length of the blocks of the block sandwich [s]
BLOCK_SECONDS = 1.0
_Z95 = 1.959963984540054


def block_covariance(jacs: list[np.ndarray], residuals: list[np.ndarray], samples: list[int],
                     block: int) -> np.ndarray:
    """``B/(B-1) A^-1 (sum_b g_b g_b^T) A^-1`` over blocks of ``block`` samples of every record.

    ``jacs[i]`` (m_i x n) and ``residuals[i]`` (m_i) stack the record's channels,
    ``samples[i]`` samples each (m_i = channels * samples[i]).
    """
    if block < 1:
        raise ValueError(f"block: must be >= 1 sample (got {block!r})")
    n_par = jacs[0].shape[1]
    a_mat = sum(j.T @ j for j in jacs)
    scores = []
    for jac, res, n in zip(jacs, residuals, samples):
        n_ch = jac.shape[0] // n
        g = (jac * res[:, None]).reshape(n_ch, n, n_par).sum(axis=0)  # per sample, summed over channels
        edges = list(range(0, n, block))
        if len(edges) > 1 and n - edges[-1] < block // 2:
            edges.pop()  # a short tail joins the last block
        edges.append(n)
        scores += [g[a:b].sum(axis=0) for a, b in zip(edges[:-1], edges[1:])]
    g_mat = np.array(scores)
    n_blocks = len(scores)
    inv = np.linalg.pinv(a_mat)
    meat = g_mat.T @ g_mat * (n_blocks / max(n_blocks - 1, 1))
    cov = inv @ meat @ inv
    return 0.5 * (cov + cov.T)


def validation_step(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    """The Gauss-Newton step ``-(J^T J)^-1 J^T e`` (least-squares solution of ``J d = -e``)."""
    step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
    return step


def _sandwich_meat(cov: np.ndarray, jac: np.ndarray) -> np.ndarray:
    a_i = jac.T @ jac
    return a_i @ cov @ a_i


def _intervals(free, values: np.ndarray, se: np.ndarray) -> tuple[dict, dict, dict]:
    off = np.array([p.offset for p in free])
    q = values + off
    names = [p.name for p in free]
    return (dict(zip(names, (q * se).tolist())),
            dict(zip(names, (q * np.exp(-_Z95 * se) - off).tolist())),
            dict(zip(names, (q * np.exp(_Z95 * se) - off).tolist())))


def finish(joint, ls, lower: np.ndarray, upper: np.ndarray, *, gwo_result, t_start: float,
           validation=None, mc_runs: int = 24) -> FitResult:
    """The ``FitResult`` of a joint fit: summary of the first record, intervals of all (internal).

    ``validation`` is the validation record's residual problem (``output_error._Problem``)
    or None.
    """
    from scipy.optimize import OptimizeResult

    theta = ls.x
    parts = joint.parts
    jacs = [p.jac(theta, lower, upper) for p in parts]
    ress = [p.fun(theta, lower, upper) for p in parts]
    first = OptimizeResult(dict(ls))
    first.fun = ress[0]
    first.cost = 0.5 * float(ress[0] @ ress[0])
    base = summarise(parts[0], first, jacs[0], gwo_result=gwo_result, wall_time=0.0, mc_runs=0)
    free = joint.free
    names = [p.name for p in free]
    values = joint.values(theta)
    k = theta.size
    a_mat = sum(j.T @ j for j in jacs)
    inv = np.linalg.pinv(a_mat)
    m = sum(r.size for r in ress)
    s2 = sum(float(r @ r) for r in ress) / max(m - k, 1)
    cov_white = s2 * inv
    meat_hac = np.zeros((k, k))
    meat_mc = np.zeros((k, k))
    have_mc = mc_runs > 0
    lag = 0
    for part, jac, res in zip(parts, jacs, ress):
        cov_i, lag_i = hac_covariance(jac, res, part.data.n)
        lag = max(lag, lag_i)
        meat_hac += _sandwich_meat(cov_i, jac)
        if have_mc:
            mc_i = noise_covariance(part, theta, jac, res, n_runs=mc_runs)
            if mc_i is None:
                have_mc = False
            else:
                meat_mc += _sandwich_meat(mc_i, jac)
    cov_hac = inv @ meat_hac @ inv
    se_hac = np.sqrt(np.maximum(np.diag(cov_hac), 0.0))
    se_noise = se_hac.copy()
    cov_corr = cov_hac
    if have_mc:
        cov_mc = inv @ meat_mc @ inv
        se_noise = np.maximum(se_noise, np.sqrt(np.maximum(np.diag(cov_mc), 0.0)))
        cov_corr = cov_mc
    ts = parts[0].data.ts
    block = max(int(round(BLOCK_SECONDS / ts)), 1)
    cov_block = block_covariance(jacs, ress, [p.data.n for p in parts], block)
    se_block = np.sqrt(np.maximum(np.diag(cov_block), 0.0))
    se_val = np.zeros(k)
    val_step = None
    if validation is not None:
        vp = validation
        res_v = vp.fun(theta, lower, upper)
        jac_v = vp._cache["jac"]
        if np.all(np.abs(res_v) < 1e3 - 1):  # the validation run did not fail
            val_step = validation_step(jac_v, res_v)
            se_val = np.abs(val_step) / math.sqrt(2.0)
        for attr in ("nsim", "ncall", "sim_time"):
            setattr(parts[0], attr, getattr(parts[0], attr) + getattr(vp, attr))
    se_total = np.sqrt(np.maximum(se_noise, se_block) ** 2 + se_val**2)
    std, low, high = _intervals(free, values, se_total)
    std_c, low_c, high_c = _intervals(free, values, se_noise)
    sd = np.sqrt(np.maximum(np.diag(cov_corr), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(cov_corr / np.outer(sd, sd))
    from ehservo.identify.uncertainty import CORR_FLAG

    flagged = [(names[i], names[j], float(corr[i, j])) for i in range(k) for j in range(i + 1, k)
               if abs(corr[i, j]) > CORR_FLAG]
    off = np.array([p.offset for p in free])
    q = values + off
    model_part = {n: float(v) for n, v in zip(names, q * np.sqrt(np.maximum(
        se_total**2 - se_noise**2, 0.0)))}
    jac_all = np.vstack(jacs)
    from ehservo.identify.uncertainty import _unidentifiable

    unident, cond = _unidentifiable(jac_all, names)
    return replace(
        base,
        std_error=std, ci_low=low, ci_high=high, correlation=corr, flagged_pairs=flagged,
        unidentifiable=unident, condition=cond,
        cost=float(ls.cost), nsim=joint.nsim, nbatch=joint.ncall, nfev_local=int(ls.nfev),
        wall_time=time.perf_counter() - t_start, sim_time=joint.sim_time,
        std_error_white=dict(zip(names, (q * np.sqrt(np.maximum(np.diag(cov_white), 0.0))).tolist())),
        hac_lag=lag, std_error_hac=dict(zip(names, (q * se_hac).tolist())),
        covariance=("sqrt(max(noise, block)^2 + validation^2); noise = max(newey-west, monte-carlo)"
                    if have_mc else "sqrt(max(newey-west, block)^2 + validation^2)"),
        std_error_conditional=std_c, ci_conditional={n: (low_c[n], high_c[n]) for n in names},
        std_error_model=model_part, block_seconds=block * ts,
        validation_step=(dict(zip(names, val_step.tolist())) if val_step is not None else {}),
        records=[p.data for p in parts],
    )
