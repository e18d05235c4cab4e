"""The sliding surface's Hurwitz check at its edges (issue 25): c1 = 0, c2 = 0, non-finite.

``p^2 + c2 p + c1`` has both roots in the open left half-plane iff c1 > 0 and c2 > 0; the
roots are checked here with numpy, independently of the check in ``control/sliding.py``.
"""

import math

import numpy as np
import pytest

from ehservo.control import SMC


def _hurwitz(c1, c2):
    return bool(np.all(np.real(np.roots([1.0, c2, c1])) < 0.0))


@pytest.mark.parametrize("c1, c2", [(0.0, 60.0), (900.0, 0.0), (0.0, 0.0), (-1.0, 60.0), (900.0, -1e-12),
                                    (-0.0, 60.0)])
def test_a_surface_on_or_past_the_stability_edge_is_refused(c1, c2):
    assert not _hurwitz(c1, c2)  # c1 = 0: a root at p = 0; c2 = 0: roots on the imaginary axis
    with pytest.raises(ValueError) as exc:
        SMC(c1=c1, c2=c2)
    assert str(exc.value) == (f"c1, c2: p^2 + c2 p + c1 must be Hurwitz, i.e. c1 > 0 and c2 > 0 "
                              f"(got c1={float(c1)!r}, c2={float(c2)!r})")


@pytest.mark.parametrize("c1, c2", [(1e-300, 1e-300), (900.0, 60.0), (1.0, 1e-6)])
def test_a_hurwitz_surface_is_accepted(c1, c2):
    assert _hurwitz(c1, c2)
    smc = SMC(c1=c1, c2=c2)
    assert (smc.c1, smc.c2) == (c1, c2) and type(smc.c1) is float


@pytest.mark.parametrize("c1, c2, name", [(math.nan, 60.0, "c1"), (900.0, math.inf, "c2")])
def test_non_finite_surface_coefficients_name_the_coefficient(c1, c2, name):
    with pytest.raises(ValueError, match=f"^{name}"):
        SMC(c1=c1, c2=c2)
