"""The data contract of ``identify`` pinned by hand (issue 25, mutation testing): ``identify/data.py``.

Every refusal is compared with its whole one-line message (file, column, row, problem),
each check at its edge (the stroke's 5 %, the amplifier's 50 %, twice the supply, the
sampling tolerance), the properties of a record by hand, the noise floor against its
definition (MAD of the second difference) and the round trip through ``write_dataset``.
Records of a few samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehservo.identify.data import (OPTIONAL, PRESSURES, REQUIRED, UNITS, DataError, Dataset, dataset_from_arrays,
                                   dataset_from_result, noise_floor, read_dataset, require_information,
                                   require_samples, write_dataset)


def _cols(n=6, **extra):
    t = np.arange(n) * 0.01
    return {"t": t, "u": np.linspace(-1.0, 1.0, n), "y": np.linspace(0.0, 0.01, n), **extra}


def _refused(call, *args, **kwargs):
    with pytest.raises(DataError) as info:
        call(*args, **kwargs)
    assert isinstance(info.value, ValueError)
    return str(info.value)


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_the_columns_and_units_of_the_contract():
    assert REQUIRED == ("t", "u", "y") and OPTIONAL == ("r", "P1", "P2", "F_L") and PRESSURES == ("P1", "P2")
    assert UNITS == {"t": "s", "u": "V", "y": "m", "y_meas": "m", "r": "m", "P1": "Pa", "P2": "Pa", "F_L": "N"}


def test_a_record_by_hand():
    d = dataset_from_arrays({"t": [2.0, 2.5, 3.0, 3.5, 4.0], "u": [0, 1, 2, 3, 4], "y": [0, 0.01, 0.02, 0.03, 0.04],
                             "r": [1, 1, 1, 1, 1], "P1": [1e6] * 5, "F_L": [5.0] * 5}, source="x.csv", u0=10.0)
    assert d.n == 5 and d.duration == 2.0 and d.ts == 0.5
    assert d.t.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]  # restarted at 0
    odd = dataset_from_arrays({"t": [1.0, 1.25, 1.5], "u": [0, 1, 2], "y": [0, 0, 0.001]})
    assert odd.ts == 0.25 and odd.duration == 0.5 and odd.n == 3
    assert d.t[0] == 0.0 and d.source == "x.csv" and d.y_column == "y"
    assert d.r.tolist() == [1.0] * 5 and list(d.channels) == ["P1", "F_L"]
    assert list(d.pressures) == ["P1"] and d.load.tolist() == [5.0] * 5
    bare = Dataset("s", np.arange(3.0), np.zeros(3), np.zeros(3))
    assert bare.load is None and bare.r is None and bare.channels == {} and bare.y_column == "y"
    assert bare.segment(1.0, 2.0).t.tolist() == [0.0, 1.0]
    assert dataset_from_arrays(_cols()).source == "data"  # the default name
    # segment's ends: 1e-12 s of round-off is forgiven, more is not
    assert d.segment(0.5 + 0.5e-12, 1.5).n == 3 and d.segment(0.5 + 1.5e-12, 1.5).n == 2
    assert d.segment(0.5, 1.5 - 0.5e-12).n == 3 and d.segment(0.5, 1.5 - 1.5e-12).n == 2
    seg = d.segment(0.5, 1.5)
    assert seg.n == 3 and seg.t[0] == 0.0 and seg.u.tolist() == [1.0, 2.0, 3.0] and seg.r.tolist() == [1.0] * 3
    assert seg.source == "x.csv[0.5..1.5 s]" and seg.channels["F_L"].tolist() == [5.0] * 3
    seg = dataset_from_arrays(_cols(), source="a").segment(0.0, 0.02)
    assert seg.n == 3 and seg.r is None


def test_refusals_of_columns_and_rows():
    assert (_refused(dataset_from_arrays, {**_cols(), "Q": np.zeros(6)}, source="f")
            == "f, column Q: unknown column; known: t, u, y, r, P1, P2, F_L")
    assert _refused(dataset_from_arrays, {"t": [0, 1], "u": [0, 0]}, source="f") == "f, column y: missing column"
    assert (_refused(dataset_from_arrays, {"t": [0.0], "u": [0.0], "y": [0.0]}, source="f")
            == "f: 1 data row(s); need at least 2")
    assert (_refused(dataset_from_arrays, {**_cols(), "r": np.zeros(5)}, source="f")
            == "f, column r: 5 values, but t has 6")
    assert (_refused(dataset_from_arrays, {**_cols(), "y": np.zeros(5)}, source="f", y_column="y_meas")
            == "f, column y_meas: 5 values, but t has 6")
    y = np.zeros(6)
    y[3] = math.inf
    assert (_refused(dataset_from_arrays, {**_cols(), "y": y}, source="f")
            == "f, column y, row 4: non-finite value inf")
    assert dataset_from_arrays({"t": [0, 1], "u": [0, 1], "y": [0, 0]}, source="f").n == 2


def test_time_must_increase_uniformly():
    t = np.arange(6) * 0.01
    t[3] = t[2]
    assert (_refused(dataset_from_arrays, {**_cols(), "t": t}, source="f")
            == "f, column t, row 4: not increasing (0.02 s after 0.02 s)")
    t = np.arange(6) * 0.01
    t[2] += 0.00002  # 2e-3 of the period: beyond the tolerance of 1e-3
    msg = _refused(dataset_from_arrays, {**_cols(), "t": t}, source="f")
    assert msg == "f, column t, row 3: non-uniform sampling: step 0.01002 s, the mean period is 0.01 s"
    # a step off by exactly 1e-3 of the period (1001 s, 999 s around a period of 1000 s) is accepted
    t = np.array([0.0, 1001.0, 2000.0, 3000.0, 4000.0])
    assert 1e-3 * 1000.0 == 1.0
    assert dataset_from_arrays({"t": t, "u": np.arange(5.0), "y": np.zeros(5)}).ts == 1000.0
    t = np.arange(6) * 0.01
    t[2] += 0.000009  # within 1e-3 of the period: accepted, and the grid made exactly uniform
    d = dataset_from_arrays({**_cols(), "t": t})
    np.testing.assert_allclose(d.t, np.arange(6) * 0.01, rtol=0, atol=1e-16)


def test_scale_checks_at_their_edges():
    y = np.zeros(6)
    y[4] = -0.105  # 1.05 x the stroke: allowed
    assert dataset_from_arrays({**_cols(), "y": y}, stroke=0.1).n == 6
    y[4] = -0.10501
    assert (_refused(dataset_from_arrays, {**_cols(), "y": y}, source="f", stroke=0.1)
            == "f, column y, row 5: |y| = 0.10501 beyond the stroke 0.1 m: millimetres? ehservo reads positions in metres")
    u = np.zeros(6)
    u[1] = 15.0  # 1.5 u0: allowed
    assert dataset_from_arrays({**_cols(), "u": u}, u0=10.0).n == 6
    u[1] = -15.001
    assert (_refused(dataset_from_arrays, {**_cols(), "u": u}, source="f", u0=10.0)
            == "f, column u, row 2: |u| = 15.001 far beyond the amplifier limit 10 V: millivolts? "
               "ehservo reads commands in volts")
    p = np.full(6, 1e6)
    p[5] = 1e7  # twice the supply: allowed
    assert dataset_from_arrays({**_cols(), "P2": p}, supply_pressure=5e6).n == 6
    p[5] = 1.0001e7
    assert (_refused(dataset_from_arrays, {**_cols(), "P2": p}, source="f", supply_pressure=5e6)
            == "f, column P2, row 6: 1.0001e+07 Pa, over twice the supply pressure 5e+06 Pa")
    low = np.full(6, 40.0)
    low[2] = 50.0
    assert (_refused(dataset_from_arrays, {**_cols(), "P1": low}, source="f", supply_pressure=5e6)
            == "f, column P1, row 3: largest value 50 is below 5000: bar or MPa? ehservo reads pressures in Pa")
    # exactly 1e-3 Ps is accepted; all-zero pressures and a supply of 1e5 Pa or less skip the check
    assert dataset_from_arrays({**_cols(), "P1": np.full(6, 5000.0)}, supply_pressure=5e6).n == 6
    assert dataset_from_arrays({**_cols(), "P1": np.zeros(6)}, supply_pressure=5e6).n == 6
    assert dataset_from_arrays({**_cols(), "P1": np.full(6, 50.0)}, supply_pressure=1e5).n == 6


def test_information_and_sample_count():
    d = dataset_from_arrays(_cols(), source="f")
    assert require_information(d) is d
    flat = dataset_from_arrays({**_cols(), "y": np.full(6, 0.002)}, source="f")
    assert (_refused(require_information, flat) == "f, column y: constant (0.002 m over 6 samples): the record "
            "holds no information about the plant; excite it (ehservo excite) and record again")
    still = dataset_from_arrays({**_cols(), "u": np.full(6, 0.5)}, source="f")
    assert (_refused(require_information, still) == "f, column u: constant (0.5 V over 6 samples) and no varying "
            "reference r: the plant was not excited; nothing can be identified")
    assert (_refused(require_information, dataset_from_arrays({**_cols(), "u": np.full(6, 0.5), "r": np.zeros(6)},
                                                               source="f")).startswith("f, column u: constant"))
    moving = dataset_from_arrays({**_cols(), "u": np.full(6, 0.5), "r": np.arange(6) * 1e-3})
    assert require_information(moving) is moving
    require_samples(d, 5)  # 6 samples for 5 parameters
    assert _refused(require_samples, d, 6) == "f: 6 samples, fewer than needed for 6 free parameter(s)"
    two = dataset_from_arrays({"t": [0, 1], "u": [0, 1], "y": [0, 1e-3]}, source="g")
    require_samples(two, 0)
    require_samples(two, 1)
    assert _refused(require_samples, two, 2) == "g: 2 samples, fewer than needed for 2 free parameter(s)"


def test_noise_floor_is_the_mad_of_the_second_difference():
    # d2 = -2, 3, -4, 3, 3 by hand: median 3, |d2 - 3| = 5, 0, 7, 0, 0: MAD 0
    assert noise_floor(np.array([0.0, 1.0, 0.0, 2.0, 0.0, 1.0, 5.0])) == 0.0
    x = np.array([0.0, 1.0, 0.0, 2.0, 0.0, 3.0])
    # d2 = -2, 3, -4, 5: median 0.5; |d2 - 0.5| = 2.5, 2.5, 4.5, 4.5: MAD 3.5
    assert noise_floor(x) == pytest.approx(1.4826 * 3.5 / math.sqrt(6.0), rel=1e-15)
    assert noise_floor(np.array([1.0, 2.0])) == 0.0 and noise_floor([1, 2, 4]) == 0.0


def test_read_dataset_refusals(tmp_path):
    missing = tmp_path / "none.csv"
    assert _refused(read_dataset, missing) == f"{missing}: cannot read: No such file or directory"
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"t,u,y\n\xff\xfe\x00\x81\n")
    assert _refused(read_dataset, binary) == f"{binary}: not a text (UTF-8) CSV file"
    empty = _write(tmp_path / "e.csv", "")
    assert _refused(read_dataset, empty) == f"{empty}: empty file; expected a header row t,u,y,..."
    for name, text, message in (  # file text -> the refusal after "<file>"
            ("m", "t,y,r\n0,0,0\n", ", column u: missing column (the file has: t, y, r)"),
            ("unit", "t [s],u [V],y [mm]\n0,0,0\n", ", column y, row 0: unit [mm]; ehservo reads y in m"),
            ("hdr", "t,u,y [m\n0,0,0\n", ", column y [m, row 0: malformed header cell"),
            ("short", "t,u,y\n0,0,0\n0.01,1\n", ", column y, row 2: missing value (row has 2 cells)"),
            ("nan", "t,u,y\n0,0,0\n0.01, x1 ,0\n", ", column u, row 2: not a number: 'x1'")):
        f = _write(tmp_path / f"{name}.csv", text)
        assert _refused(read_dataset, f) == f"{f}{message}", name


def test_read_dataset_takes_y_meas_skips_blank_rows_and_passes_the_limits(tmp_path):
    f = _write(tmp_path / "a.csv", "t [s],y [m],u [V],y_meas [m],Q,P1 [Pa]\n"
                                   "0,0,0,0.001,7,1e6\n, ,\n0.01,0,1,0.002,7,1e6\n0.02,0,2,0.003,7,1e6\n")
    d = read_dataset(f)
    assert d.y_column == "y_meas" and d.y.tolist() == [0.001, 0.002, 0.003] and d.u.tolist() == [0.0, 1.0, 2.0]
    assert list(d.channels) == ["P1"] and d.n == 3
    with pytest.raises(DataError, match=r"beyond the stroke 0.002 m"):
        read_dataset(f, stroke=0.002)
    with pytest.raises(DataError, match=r"beyond the amplifier limit 1 V"):
        read_dataset(f, u0=1.0)
    with pytest.raises(DataError, match=r"over twice the supply pressure 400000 Pa"):
        read_dataset(f, supply_pressure=4e5)
    # the y column named in the messages is the one read
    g = _write(tmp_path / "g.csv", "t,u,y,y_meas\n0,0,0,0\n0.01,0,0,5\n")
    assert _refused(read_dataset, g).startswith(f"{g}, column y_meas, row 2: |y| = 5 beyond")


def test_write_dataset_round_trip(tmp_path):
    d = dataset_from_arrays({**_cols(), "r": np.full(6, 0.004), "P2": np.full(6, 2e6)}, source="w")
    path = write_dataset(d, tmp_path / "w.csv")
    assert path == tmp_path / "w.csv"
    assert path.read_text().splitlines()[0] == "t [s],u [V],y [m],r [m],P2 [Pa]"
    back = read_dataset(path)
    for name in ("t", "u", "y", "r"):
        np.testing.assert_allclose(getattr(back, name), getattr(d, name), rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(back.channels["P2"], 2e6)


class _Result:
    """The part of a ``SimulationResult`` that ``dataset_from_result`` reads."""

    def __init__(self, signals, ps=4e6):
        self.t = np.arange(5) * 0.01
        self.u = np.array([0.0, 1.0, 2.0, 1.0, 0.0])
        self.y = np.array([0.0, 1e-3, 2e-3, 3e-3, 4e-3])
        self.r = np.full(5, 0.005)
        self.signals = signals
        self.config = {"plant": {"parameters": {"Ps": ps}}}


def test_dataset_from_result_noise_quantisation_and_columns():
    p1 = np.array([1.0e6, 1.1e6, 1.2e6, 3.99e6, 4.2e6])
    p2 = np.array([2.0e6, 2.1e6, 2.2e6, 1.0e5, 0.0])
    y_meas = np.array([0.0, 1.1e-3, 2.1e-3, 3.1e-3, 4.1e-3])
    res = _Result({"P1": p1, "P2": p2, "F_L": np.full(5, 7.0), "y_meas": y_meas})
    d = dataset_from_result(res, source="sim")
    assert d.source == "sim" and d.y_column == "y_meas" and d.y.tolist() == [0.0, 1.1e-3, 2.1e-3, 3.1e-3, 4.1e-3]
    assert d.channels["P1"].tolist() == p1.tolist() and d.load.tolist() == [7.0] * 5 and d.r.tolist() == [0.005] * 5
    # noise: the generator's first draws for P1, then P2; quantised on [0, Ps] with Ps / 2^bits steps
    d = dataset_from_result(res, pressure_noise=1e4, rng=5)
    z = np.random.default_rng(5).standard_normal(10)
    np.testing.assert_allclose(d.channels["P1"], p1 + 1e4 * z[:5], rtol=1e-15)
    np.testing.assert_allclose(d.channels["P2"], p2 + 1e4 * z[5:], rtol=1e-15)
    same = dataset_from_result(res, pressure_noise=1e4, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(same.channels["P1"], d.channels["P1"])
    q = 4e6 / 2**4  # 250 kPa
    d = dataset_from_result(res, pressure_bits=4)
    assert d.channels["P1"].tolist() == [q * 4, q * 4, q * 5, 4e6, 4e6]  # 3.99 MPa rounds to 16 q = Ps; 4.2 clipped
    assert d.channels["P2"].tolist() == [q * 8, q * 8, q * 9, 0.0, 0.0]
    # no pressures asked for, or none logged: none; no y_meas: the true y
    assert "P1" not in dataset_from_result(res, pressures=False).channels
    plain = dataset_from_result(_Result({}))
    assert plain.y_column == "y" and plain.y.tolist() == [0.0, 1e-3, 2e-3, 3e-3, 4e-3] and plain.channels == {}
