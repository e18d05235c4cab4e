"""``ehservo.sim.gtext.g12_table``: the compiled ``%.12g`` text must be Python's, character for character.

The reference is Python's own ``"%.12g" % value`` (David Gay's correctly rounded conversion),
joined by hand; the values cover every layout of ``%g`` (fixed, ``0.000ddd``, exponent with two
and three digits), the switch points, the exact and near ties of the twelfth digit (where the
compiled arithmetic must hand the value to Python), the magnitudes it leaves to Python, and
hypothesis-drawn floats of any bit pattern.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ehservo.sim.gtext import g12_bytes, g12_table
from ehservo.sim.timeseries import write_table_csv


def _python(data: np.ndarray, delimiter: str = ",") -> str:
    return "".join(delimiter.join("%.12g" % v for v in row) + "\n" for row in data.tolist())


#: %g's switch points and layouts, the ends of the compiled range (1e-30, 1e30), ties
_EDGES = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, 2.2250738585072014e-308, 1e-30,
          9.999999999999999e-31, 1e30, 9.99999999999e29, 1.7976931348623157e308, 1.0, -1.0, 0.1, 0.5,
          2.5, 1e-5, 1e-4, 9.99999999999e-5, 0.0001000000000005, 99999999999.5, 999999999999.5,
          999999999999.4, 1e11, 1e12, 123456789012.5, 123456789013.5, 2.0**53 + 2, 1e22, 1e23,
          1e-100, 1.5e-99, 1e100, 123456789012345678.0, 0.30000000000000004, 1 / 3, -2 / 3, 1e16]


def test_edges_and_layouts():
    data = np.array(_EDGES + [-v for v in _EDGES]).reshape(-1, 4)
    assert g12_table(data) == _python(data)


def test_near_ties_of_the_twelfth_digit():
    """Values next to a half unit of the twelfth digit, at many exponents: the rounding the
    compiled arithmetic cannot decide goes to Python, the rest must round as Python does."""
    rng = np.random.default_rng(3)
    n = rng.integers(10**11, 10**12, 2000)
    exp = rng.integers(-35, 35, 2000).astype(float)
    ties = (n + 0.5) * 10.0 ** (exp - 11)
    data = np.concatenate([ties, np.nextafter(ties, 0), np.nextafter(ties, np.inf),
                           ties * (1 + 1e-13), ties * (1 - 1e-13)]).reshape(-1, 5)
    assert g12_table(data) == _python(data)


@settings(max_examples=400, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=10),
                  elements=st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                                     st.floats(min_value=-1e6, max_value=1e6).map(lambda v: round(v, 4)),
                                     st.integers(-10**15, 10**15).map(float),
                                     st.sampled_from(_EDGES))),
       st.sampled_from([",", ";", "\t"]))
def test_any_float_table_is_pythons_text(data, delimiter):
    assert g12_table(data, delimiter) == _python(data, delimiter)


def test_random_magnitudes_bit_patterns():
    rng = np.random.default_rng(11)
    data = rng.standard_normal((3000, 7)) * 10.0 ** rng.integers(-40, 40, (3000, 7))
    bits = rng.integers(0, 2**63, 7000, dtype=np.int64).view(np.float64).reshape(-1, 7)
    for block in (data, bits):
        assert g12_table(block) == _python(block)


def test_empty_shapes():
    assert g12_table(np.empty((0, 3))) == ""
    assert g12_table(np.empty((2, 0))) == "\n\n"


def test_invalid_arguments():
    with pytest.raises(ValueError, match="2-D"):
        g12_table(np.ones(3))
    with pytest.raises(ValueError, match="delimiter"):
        g12_table(np.ones((2, 2)), ", ")


def test_bytes_are_the_text():
    data = np.array([[1.5, np.nan, -1e-40], [1e30, -0.0, 2.0 / 3.0]])
    assert g12_bytes(data, ";") == g12_table(data, ";").encode("ascii")


@pytest.mark.parametrize("dtype", [np.float64, np.int64, np.float32])
def test_write_table_csv_writes_the_file_savetxt_writes(tmp_path, dtype):
    """``write_table_csv`` (binary for float64, text otherwise) against ``np.savetxt`` to a file."""
    rng = np.random.default_rng(5)
    data = rng.standard_normal((300, 4)) * 10.0 ** rng.integers(-35, 35, (300, 4))
    data = rng.integers(-10**15, 10**15, (300, 4)) if dtype == np.int64 else data.astype(dtype)
    if dtype == np.float64:
        data[::7, 1] = np.nan
        data[3, 2] = -0.0
    write_table_csv(data, "t [s],y [m],u [V],V", tmp_path / "a.csv")
    np.savetxt(tmp_path / "b.csv", data, fmt="%.12g", delimiter=",", header="t [s],y [m],u [V],V", comments="")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
