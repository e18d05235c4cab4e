"""Writing the report fast without changing it: the CSV text, the figure workers, atomicity.

* ``csv_text`` (``ehservo.sim.timeseries``) must give byte for byte what
  ``np.savetxt(fmt="%.12g", delimiter=",", comments="")`` writes, for any array.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ehservo.sim.timeseries import csv_text, read_timeseries_csv

#: values %.12g treats specially: signed zeros and infinities, NaN, subnormals, the range ends,
#: integers (exact and beyond 2**53), the %g switch points (1e-5 / 1e-4, 1e11 / 1e12) and ties
_SPECIAL = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -5e-324, 2.2250738585072014e-308,
            1.7976931348623157e308, -1.7976931348623157e308, 1.0, -1.0, 3.0, 1e15, 2.0**53 + 2, 1e22,
            1e-5, 9.99999999999e-5, 1e-4, 0.0001000000000005, 99999999999.5, 999999999999.5, 1e12,
            123456789012.5, 0.5, 1.5, 2.5, 0.125, 1e-300, 123456789012345678.0]


def _savetxt(data: np.ndarray, header: str = "") -> str:
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.12g", delimiter=",", header=header, comments="")
    return buf.getvalue()


_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                    st.sampled_from(_SPECIAL),
                    st.integers(-10**18, 10**18).map(float),
                    st.floats(min_value=-1e6, max_value=1e6).map(lambda v: round(v, 3)))


@settings(max_examples=300, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=12),
                  elements=_floats),
       st.sampled_from(["", "t [s],y [m]", "a"]))
def test_csv_text_is_what_savetxt_writes(data, header):
    assert csv_text(data, header) == _savetxt(data, header)


@settings(max_examples=50, deadline=None)
@given(hnp.arrays(st.sampled_from([np.int64, np.int32, np.bool_, np.float32, np.uint8]),
                  hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=6)))
def test_csv_text_other_dtypes(data):
    assert csv_text(data, "h") == _savetxt(data, "h")


def test_csv_text_long_arrays_cross_blocks():
    """More rows than one formatting block (the block size is an implementation detail)."""
    rng = np.random.default_rng(7)
    data = rng.standard_normal((10_001, 5)) * np.logspace(-12, 12, 5)
    data[::97, 1] = np.nan
    data[::89, 2] = -0.0
    data[5000:5003, 3] = [np.inf, -np.inf, 5e-324]
    assert csv_text(data, "a,b,c,d,e") == _savetxt(data, "a,b,c,d,e")


def test_csv_text_falls_back_for_other_shapes():
    one = np.array([1.5, np.nan])
    assert csv_text(one) == _savetxt(one)
    cplx = np.array([[1 + 2j, -0.5j]])
    assert csv_text(cplx) == _savetxt(cplx)


def test_written_timeseries_reads_back(tmp_path):
    from ehservo.sim.timeseries import write_timeseries_csv

    class Result:
        columns = {"t": np.array([0.0, 0.001]), "y": np.array([1e-7, -0.0]), "u": np.array([np.nan, 10.0])}
        config = {"controller": {"kind": "smc"}, "plant": {"kind": "linear3"}}

    path = write_timeseries_csv(Result(), tmp_path / "timeseries.csv")
    assert path.read_bytes() == _savetxt(np.column_stack(list(Result.columns.values())),
                                         "t [s],y [m],u [V]").encode()
    cols, units = read_timeseries_csv(path)
    assert units == {"t": "s", "y": "m", "u": "V"}
    np.testing.assert_array_equal(cols["u"], Result.columns["u"])
