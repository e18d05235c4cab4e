"""Dynamic soft variable structure controller (paper section 4, spec section 5) -- PLACEHOLDER.

To be implemented (issue 5).
"""

from __future__ import annotations

import numpy as np
from numba import njit

CTRL_DSVSC = 5


@njit(cache=True)
def dsvsc_step(cp, cs, rd, xh, ts, log):
    return np.nan
