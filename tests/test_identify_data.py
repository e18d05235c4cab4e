"""The data contract of `ehservo identify`, the sampled reference and `ehservo excite`."""

from __future__ import annotations

import numpy as np
import pytest

from ehservo.cli import main
from ehservo.identify.data import DataError, dataset_from_arrays, read_dataset
from ehservo.identify.excite import design
from ehservo.identify.parameters import parse_bounds
from ehservo.sim.signals import SampledReference, Sine, parse_reference, reference_from_dict


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def _good_rows(n=20):
    return [[k * 1e-3, 0.1 * np.sin(k / 3), 0.001 * k / n] for k in range(n)]


def test_read_dataset_reads_columns_and_restarts_time(tmp_path):
    rows = [[1.0 + r[0], r[1], r[2], 0.5e6, 0.4e6] for r in _good_rows()]
    data = read_dataset(_write(tmp_path / "a.csv", "t,u,y,P1,P2", rows))
    assert data.n == 20 and data.t[0] == 0.0 and data.ts == pytest.approx(1e-3)
    assert set(data.pressures) == {"P1", "P2"} and data.r is None


@pytest.mark.parametrize(
    "header, edit, words",
    [
        ("t,u", None, ["column y", "missing column"]),
        ("t,u,y", (5, 0, 0.0), ["column t", "row 6", "not increasing"]),
        ("t,u,y", (5, 0, 0.00502), ["column t", "row 6", "non-uniform"]),
        ("t,u,y", (7, 2, "nan"), ["column y", "row 8", "non-finite"]),
        ("t,u,y", (7, 1, "abc"), ["column u", "row 8", "not a number"]),
        ("t,u,y", (9, 2, 12.0), ["column y", "row 10", "millimetres"]),
    ],
)
def test_bad_files_name_file_column_row(tmp_path, capsys, header, edit, words):
    rows = _good_rows()
    if header == "t,u":
        rows = [r[:2] for r in rows]
    if edit is not None:
        k, j, value = edit
        rows[k][j] = value
    path = _write(tmp_path / "bad.csv", header, rows)
    with pytest.raises(DataError) as err:
        read_dataset(path)
    for word in words + [str(path)]:
        assert word in str(err.value)
    # the CLI: one line, exit 2
    with pytest.raises(SystemExit) as code:
        main(["identify", "--data", str(path), "--free", "mt", "--out", str(tmp_path / "o")])
    assert code.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words[0] in lines[0]


def test_pressures_in_bar_and_too_few_samples(tmp_path, capsys):
    rows = [r + [50.0, 40.0] for r in _good_rows()]
    with pytest.raises(DataError, match="column P1.*bar or MPa"):
        read_dataset(_write(tmp_path / "p.csv", "t,u,y,P1,P2", rows))
    path = _write(tmp_path / "short.csv", "t,u,y", _good_rows(3))
    with pytest.raises(SystemExit) as code:
        main(["identify", "--data", str(path), "--plant", "linear3", "--free", "mt,Bp,Ksv",
              "--out", str(tmp_path / "o")])
    assert code.value.code == 2
    assert "3 samples, fewer than needed for 3 free parameter(s)" in capsys.readouterr().err


def test_dataset_from_arrays_rejects_length_mismatch():
    with pytest.raises(DataError, match="column u: 3 values, but t has 4"):
        dataset_from_arrays({"t": np.arange(4.0), "u": np.zeros(3), "y": np.zeros(4)})


def test_sampled_reference_matches_sine_derivatives(tmp_path):
    sine = Sine(amplitude=0.01, omega=2 * np.pi * 2.0)
    t = np.arange(2001) * 1e-3
    path = tmp_path / "r.csv"
    np.savetxt(path, np.column_stack([t, sine.value(t)]), delimiter=",", header="t,r", comments="",
               fmt="%.15g")
    ref = parse_reference(f"file:{path}")
    probe = np.linspace(0.1, 1.9, 37) + 0.37e-3  # between samples
    got, exact = ref.evaluate(probe), sine.evaluate(probe)
    for k in range(4):
        scale = np.max(np.abs(exact[:, k]))
        assert np.max(np.abs(got[:, k] - exact[:, k])) < 1e-4 * scale, k
    assert reference_from_dict(ref.to_dict()).spec() == ref.spec()
    held = ref.evaluate([-1.0, 5.0])
    assert held[:, 1:].tolist() == [[0, 0, 0], [0, 0, 0]] and held[0, 0] == 0.0
    assert held[1, 0] == ref.values[-1]
    with pytest.raises(ValueError, match="strictly increasing"):
        SampledReference([0, 1, 1, 2, 3, 4], [0] * 6)


@pytest.mark.parametrize("kind", ["chirp", "multisine", "prbs"])
def test_excitation_peak_band_and_ends(kind):
    sig = design(kind, amplitude=0.01, band=(1.0, 10.0), duration=8.0, ts=1e-3)
    x = sig.values
    assert np.max(np.abs(x)) == pytest.approx(0.01) and x[0] == 0.0 and x[-1] == 0.0
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1e-3)
    inside = power[(f >= 0.5) & (f <= 20.0)].sum() / power.sum()
    assert inside > 0.8  # most of the power where it was asked for (fades and PRBS edges leak)


def test_excite_cli_writes_reference_and_refuses_beyond_stroke(tmp_path, capsys):
    out = tmp_path / "cmd.csv"
    with pytest.raises(SystemExit) as code:
        main(["excite", "--kind", "chirp", "--amp", "10mm", "--band", "0.5..5Hz", "--duration", "2s",
              "--out", str(out)])
    assert code.value.code == 0
    ref = SampledReference.from_csv(str(out))
    assert ref.times.size == 2001 and np.max(np.abs(ref.values)) == pytest.approx(0.01)
    with pytest.raises(SystemExit) as code:
        main(["excite", "--kind", "chirp", "--amp", "150mm", "--band", "0.5..5Hz", "--duration", "2s",
              "--out", str(out)])
    assert code.value.code == 2 and "half stroke" in capsys.readouterr().err


def test_parse_bounds_units():
    assert parse_bounds("mt=10..100kg,beta_e=0.3GPa..1.5GPa,Ksv=0.003..0.01") == {
        "mt": (10.0, 100.0), "beta_e": (3e8, 1.5e9), "Ksv": (0.003, 0.01)}
    with pytest.raises(ValueError, match="mt: '10' has no unit"):
        parse_bounds("mt=10..100")
    with pytest.raises(ValueError, match="0 < low < high"):
        parse_bounds("Bp=500..100")


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.floats(0.2, 3.0))
def test_sampled_reference_is_exact_on_quintics(coeffs, span):
    """A quintic spline reproduces any polynomial of degree <= 5 and its derivatives (numpy.polyder)."""
    poly = np.poly1d(coeffs)
    t = np.linspace(0.0, span, 40)
    ref = SampledReference(t, poly(t))
    probe = np.linspace(0.01 * span, 0.99 * span, 17)
    got = ref.evaluate(probe)
    for k in range(4):
        exact = np.polyder(poly, k)(probe) if k else poly(probe)
        scale = 1.0 + np.max(np.abs(exact))
        assert np.max(np.abs(got[:, k] - exact)) < 1e-7 * scale * max(1.0, span ** -k), k


def test_hac_covariance_matches_the_direct_sum():
    """The FFT Newey-West sandwich against the Bartlett-weighted double sum written out."""
    from ehservo.identify.uncertainty import hac_covariance

    rng = np.random.default_rng(5)
    n, k = 300, 3
    jac = rng.standard_normal((2 * n, k))
    e = np.convolve(rng.standard_normal(2 * n + 20), np.ones(8) / 8, mode="same")[: 2 * n]  # coloured
    cov, lag = hac_covariance(jac, e, n)
    g = (jac * e[:, None]).reshape(2, n, k).sum(axis=0)
    # the bandwidth rule by direct sums: twice the first lag where the autocorrelation of the summed
    # residual falls below 0.1, within [4, N/4] (not the FFT of _bandwidth, the function under test)
    x = e.reshape(2, n).sum(axis=0)
    x = x - x.mean()
    r = np.array([x[: n - ell] @ x[ell:] for ell in range(n)]) / (x @ x)
    assert lag == min(max(2 * int(np.flatnonzero(r < 0.1)[0]), 4), n // 4) and lag > 4
    s = g.T @ g
    for ell in range(1, lag + 1):
        gamma = sum(np.outer(g[t], g[t - ell]) for t in range(ell, n))
        s += (1 - ell / (lag + 1)) * (gamma + gamma.T)
    inv = np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(cov, inv @ s @ inv, rtol=1e-9, atol=1e-14)


def test_fit_percent_is_matlab_compare():
    from ehservo.identify.experiment import fit_percent

    y = np.array([1.0, 2.0, 4.0, 3.0])
    yhat = np.array([1.5, 2.0, 3.0, 3.0])
    assert fit_percent(y, yhat) == pytest.approx(100 * (1 - np.sqrt(1.25) / np.sqrt(5.0)))
    assert fit_percent(y, y) == 100.0 and fit_percent(y, np.full(4, np.nan)) == -np.inf


def test_headers_with_units_are_read_and_wrong_units_refused(tmp_path):
    rows = _good_rows()
    data = read_dataset(_write(tmp_path / "u.csv", "t [s],u [V],y [m]", rows))
    assert data.n == 20
    with pytest.raises(DataError, match=r"column y, row 0: unit \[mm\]; ehservo reads y in m"):
        read_dataset(_write(tmp_path / "mm.csv", "t [s],u [V],y [mm]", rows))
    ref_rows = [[k * 1e-3, 1e-3 * k] for k in range(10)]
    assert SampledReference.from_csv(str(_write(tmp_path / "r.csv", "t [s],r [m]", ref_rows))).times.size == 10
    with pytest.raises(ValueError, match=r"column r: unit \[mm\]"):
        SampledReference.from_csv(str(_write(tmp_path / "rmm.csv", "t [s],r [mm]", ref_rows)))


def test_identify_reads_simulate_timeseries_csv(tmp_path, capsys):
    """ehservo's own timeseries.csv (``name [unit]`` header) is valid input, end to end."""
    import json

    rig = tmp_path / "rig.toml"
    rig.write_text("[plant]\nKsv = 0.0065\n")
    run = tmp_path / "run"
    for argv in (["simulate", "--plant", "linear3", "--params", str(rig), "--controller", "pid", "--gains",
                  "kp=5", "--reference", "sine:amp=10mm,omega=2pi", "--duration", "2s", "--out", str(run)],
                 ["identify", "--data", str(run / "timeseries.csv"), "--plant", "linear3", "--free", "Ksv",
                  "--controller", "pid", "--gains", "kp=5", "--iterations", "0", "--quiet",
                  "--out", str(tmp_path / "fit")]):
        with pytest.raises(SystemExit) as code:
            main(argv)
        assert code.value.code == 0, capsys.readouterr().err
    fitted = json.loads((tmp_path / "fit" / "fit.json").read_text())["parameters"]["Ksv"]
    assert fitted["estimate"] == pytest.approx(0.0065, rel=1e-6)
