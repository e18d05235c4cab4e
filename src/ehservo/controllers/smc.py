"""Sliding mode controllers (paper section 3, spec section 4) -- PLACEHOLDER.

To be implemented (issue 4): SMC with exponential reaching law and selectable
switching function, super-twisting, integral sliding mode, terminal sliding mode.
"""

from __future__ import annotations

import numpy as np
from numba import njit

CTRL_SMC = 1
CTRL_STSMC = 2
CTRL_ISMC = 3
CTRL_TSMC = 4


@njit(cache=True)
def smc_step(cp, cs, rd, xh, ts, log):
    return np.nan


@njit(cache=True)
def stsmc_step(cp, cs, rd, xh, ts, log):
    return np.nan


@njit(cache=True)
def ismc_step(cp, cs, rd, xh, ts, log):
    return np.nan


@njit(cache=True)
def tsmc_step(cp, cs, rd, xh, ts, log):
    return np.nan
