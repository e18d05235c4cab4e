"""The independent test rig (tests/rigplant.py) against hand computations."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).parent))
import rigplant  # noqa: E402


def test_bulk_modulus_with_air_by_hand():
    g = rigplant.RigTruth()
    # p = 2.5 MPa gauge: p_abs = 2.6 MPa; (0.1/2.6)^(1/1.4) = 0.09764; beta/(n p_abs) = 225.27
    ratio = (1e5 / 2.6e6) ** (1 / 1.4)
    expect = 8.2e8 / (1 + 0.002 * ratio * (8.2e8 / (1.4 * 2.6e6) - 1))
    assert rigplant.effective_bulk_modulus(g, 2.5e6) == pytest.approx(expect, rel=1e-12)
    assert expect == pytest.approx(7.856e8, rel=1e-3)
    assert rigplant.effective_bulk_modulus(rigplant.with_changes(g, air_fraction=0.0), 1e6) == 8.2e8


def _run(current, duration=0.3):
    g = rigplant.RigTruth()
    x0 = [0.0, 0.0, 0.5 * g.Ps, 0.5 * g.Ps, 0.0, 0.0]
    sol = solve_ivp(rigplant._rhs(g, current), (0.0, duration), x0, method="LSODA", rtol=1e-8, atol=1e-10)
    return g, sol.y[:, -1]


def test_dead_band_blocks_flow_inside_the_lap():
    g, x = _run(0.5 * rigplant.LAP * 0.04)  # half the lap: the edges stay closed
    assert abs(x[4] - 0.5 * rigplant.LAP) < 1e-6  # spool settled at its command
    assert abs(x[0]) < 1e-6  # the piston has not moved


def test_open_valve_velocity_is_the_orifice_flow():
    """Beyond the lap the piston runs at Q/Ap with Q = Kor (xv - lap) sqrt(Ps - P1) (no load)."""
    xv = 0.3
    g, x = _run(xv * 0.04, duration=0.25)
    v, p1, p2 = x[1], x[2], x[3]
    q = g.Kor * (xv - g.lap) * math.sqrt(g.Ps - p1)
    q_out = g.Kor * (xv - g.lap) * math.sqrt(p2)
    leak = g.Kc * (g.Ps - 2 * p1)
    assert v == pytest.approx((q + leak - g.Ci * (p1 - p2)) / g.Ap, rel=2e-3)
    assert q == pytest.approx(q_out, rel=2e-3)  # continuity: in and out flows equal at steady speed
    # the force balance at steady speed: Ap (P1 - P2) = Bp v + Fc (Stribeck part gone)
    assert g.Ap * (p1 - p2) == pytest.approx(g.Bp * v + g.coulomb_extend, rel=2e-3)
