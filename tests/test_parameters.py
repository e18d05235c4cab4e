"""Table 1 parameters and the derived quantities of docs/equations.md §2."""

import math
from dataclasses import fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ehservo.model.parameters import PARAMETER_DOC, SystemParameters


def test_derived_values_match_spec():
    p = SystemParameters()
    # the numbers printed in docs/equations.md §2
    assert p.omega_h == pytest.approx(748.33, abs=0.005)
    assert p.xi_h == pytest.approx(0.01518, abs=5e-6)
    assert p.Kv == pytest.approx(1.158, abs=5e-4)
    assert p.b == pytest.approx(6.4848e5, rel=1e-4)
    assert p.a2 == pytest.approx(748.33**2, rel=2e-5)
    assert p.a3 == pytest.approx(2 * 0.01518 * 748.33, rel=5e-4)


def test_table1_defaults_in_si():
    p = SystemParameters()
    assert (p.Ps, p.beta_e, p.Ap, p.Vt, p.mt, p.Bp) == (5e6, 7e8, 1e-3, 2e-4, 25.0, 400.0)
    assert (p.Ksv, p.omega_sv, p.xi_sv, p.Kf, p.Ka, p.u0) == (0.00579, 628.0, 0.5, 50.0, 0.004, 10.0)
    assert p.Kce == p.Kc + p.Ctp


@settings(max_examples=60, deadline=None)
@given(
    beta_e=st.floats(1e8, 2e9), Ap=st.floats(1e-4, 1e-2), mt=st.floats(1.0, 1e3),
    Vt=st.floats(1e-5, 1e-3), Bp=st.floats(0.0, 1e4), Kc=st.floats(0.0, 1e-11),
)
def test_hydraulic_frequency_and_damping_identities(beta_e, Ap, mt, Vt, Bp, Kc):
    p = SystemParameters(beta_e=beta_e, Ap=Ap, mt=mt, Vt=Vt, Bp=Bp, Kc=Kc)
    # The paper's Eq. (5) with K = 0 has the denominator (divided by Ap^2)
    #   mt Vt/(4 beta_e Ap^2) s^3 + (mt Kce/Ap^2 + Bp Vt/(4 beta_e Ap^2)) s^2 + (1 + Bp Kce/Ap^2) s;
    # neglecting Bp Kce/Ap^2 it is s (s^2/omega_h^2 + 2 xi_h s/omega_h + 1).
    c3 = mt * Vt / (4 * beta_e * Ap**2)
    c2 = mt * p.Kce / Ap**2 + Bp * Vt / (4 * beta_e * Ap**2)
    assert 1 / c3 == pytest.approx(p.omega_h**2, rel=1e-12)
    assert c2 == pytest.approx(2 * p.xi_h / p.omega_h, rel=1e-12)


@pytest.mark.parametrize("name", [f.name for f in fields(SystemParameters)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0])
def test_invalid_values_name_the_field(name, bad):
    with pytest.raises(ValueError, match=rf"^{name}: must be"):
        SystemParameters(**{name: bad})


@pytest.mark.parametrize("name", [n for n, doc in PARAMETER_DOC.items() if doc[2] == "positive"])
def test_zero_rejected_where_positive(name):
    with pytest.raises(ValueError, match=rf"^{name}: must be > 0"):
        SystemParameters(**{name: 0.0})


def test_non_numbers_rejected():
    with pytest.raises(ValueError, match="mt: must be a real number"):
        SystemParameters(mt="25")
    with pytest.raises(ValueError, match="Kf: must be a real number"):
        SystemParameters(Kf=True)


def test_toml_round_trip(tmp_path):
    p = SystemParameters(mt=31.5, Bp=123.0)
    path = tmp_path / "p.toml"
    p.to_toml(path)
    assert SystemParameters.from_toml(path) == p


def test_toml_errors_name_file_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[plant]\nmass = 3\n")
    with pytest.raises(ValueError, match=r"bad.toml \[plant\]: unknown parameter\(s\) mass"):
        SystemParameters.from_toml(path)
    path.write_text("[plant]\nmt = -3\n")
    with pytest.raises(ValueError, match=r"bad.toml \[plant\]: mt: must be > 0"):
        SystemParameters.from_toml(path)
    path.write_text("[plant\n")
    with pytest.raises(ValueError, match="bad.toml: not valid TOML"):
        SystemParameters.from_toml(path)


def test_frozen_and_replace():
    p = SystemParameters()
    with pytest.raises(AttributeError):
        p.mt = 3.0
    q = p.replace(mt=50.0)
    assert q.mt == 50.0 and p.mt == 25.0
    assert q.omega_h == pytest.approx(p.omega_h / math.sqrt(2))
