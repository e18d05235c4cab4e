"""The ``--vary`` grammar's edges and the design's columns, pinned to hand values and scipy.

Every expected value here is typed by hand from the grammar (docs/robustness.md) or comes
from scipy (``scipy.stats.norm``, ``scipy.stats.qmc``) or numpy's ``SeedSequence`` directly,
never from ``ehservo.robust`` itself (issue 25: found by mutation testing).
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from scipy.stats import norm, truncnorm, qmc

from ehservo.model.bench import BenchPlant
from ehservo.model.bench_parameters import BenchParameters
from ehservo.model.linear import Linear3Plant
from ehservo.model.parameters import SystemParameters
from ehservo.robust.design import DESIGNS, sample_design
from ehservo.robust.uncertainty import (
    Factor, UncertaintySpace, combined_space, parse_factor, parse_vary, uncertainty_table,
)

P0 = SystemParameters()  # Ps 5 MPa, mt 25 kg, Bp 400 N s/m, xi_sv 0.5, Ksv 5.79e-3
B0 = BenchParameters()   # coulomb_force 100 N, static_force 130 N


def _err(text, params=P0, bench=B0, **kw):
    with pytest.raises(ValueError) as exc:
        parse_vary(text, params, bench, **kw)
    return str(exc.value)


# --------------------------------------------------------------------------- ±N %
@pytest.mark.parametrize("text", ["mt=±30%", "mt=+-30%", "mt=+/-30%", "mt= ± 30 % "])
def test_plus_minus_spellings(text):
    f = parse_vary(text, P0).factors[0]
    assert (f.dist, f.target, f.a, f.b) == ("uniform", "plant", pytest.approx(17.5), pytest.approx(32.5))


def test_plus_minus_100_percent_is_refused_and_99_is_not():
    msg = _err("mt=±100%")
    assert msg == "--vary: mt: ±100% reaches zero; use a percentage below 100"
    f = parse_vary("mt=±99%", P0).factors[0]
    assert f.a == pytest.approx(0.25) and f.b == pytest.approx(49.75)


def test_plus_minus_of_a_negative_nominal_is_ordered():
    f = parse_factor("Ps", "±10%", -2e6)
    assert (f.a, f.b) == (pytest.approx(-2.2e6), pytest.approx(-1.8e6))
    assert f.text == "Ps=±10%"


def test_plus_minus_of_a_zero_nominal_is_no_range():
    with pytest.raises(ValueError) as exc:
        parse_factor("mt", "±10%", 0.0)
    assert str(exc.value) == "mt: ±% of a zero nominal value is no range; give a..b"


@pytest.mark.parametrize("pct, fragment", [
    ("0", "mt: the percentage must be > 0 (got 0%)"), ("-5", "mt: the percentage must be > 0 (got -5%)"),
    ("inf", "mt: the percentage must be > 0 (got inf%)"), ("nan", "mt: the percentage must be > 0 (got nan%)"),
    ("abc", "mt: 'abc'% is not a number"),
])
def test_bad_percentages(pct, fragment):
    assert _err(f"mt=±{pct}%") == f"--vary: {fragment}"


# --------------------------------------------------------------------------- a..b
def test_zero_width_and_reversed_ranges_are_refused():
    assert _err("mt=20..20kg") == "--vary: mt: the range a..b needs a < b (got 20.0..20.0)"
    assert "needs a < b (got 60.0..20.0)" in _err("mt=60kg..20kg")


def test_range_units_left_optional_mixed_and_compound():
    f = {x.name: x for x in parse_vary("mt=20..60kg,Ps=4000kPa..6MPa,xi_sv=0.4..0.6,"
                                       "Ksv=0.003..0.01m^3/(s A),Ap=0.9e-3m^2..1.1e-3m^2", P0).factors}
    assert (f["mt"].a, f["mt"].b) == (20.0, 60.0)
    assert (f["Ps"].a, f["Ps"].b) == (4e6, 6e6)
    assert (f["xi_sv"].a, f["xi_sv"].b) == (0.4, 0.6)
    assert (f["Ksv"].a, f["Ksv"].b) == (0.003, 0.01)
    assert (f["Ap"].a, f["Ap"].b) == (0.9e-3, 1.1e-3)


def test_range_errors():
    assert _err("Ap=1..2mm") == ("--vary: Ap: write the value in m^2 (SI), e.g. 1m^2, or as a percentage "
                                 "(got '1mm')")
    assert "Ksv: write the value in m^3/(s A) (SI)" in _err("Ksv=0.003..0.01")  # compound: unit needed
    assert _err("mt=20kg..abc") == "--vary: mt: 'abc' is not a number with a unit"
    assert "xi_sv" in _err("xi_sv=0.4..0.6x")
    assert _err("mt=uniform") == ("--vary: mt: 'uniform' is not a range; write ±N%, A..B with units, "
                                  "normal(MEAN, SIGMA) or normal(N%)")


# --------------------------------------------------------------------------- normal(...)
def test_normal_mean_and_percent_sigma_with_a_mean_other_than_the_nominal():
    f = parse_vary("Bp=normal(300N s/m, 10%)", P0).factors[0]  # nominal Bp is 400
    assert (f.dist, f.a, f.b) == ("normal", 300.0, pytest.approx(30.0))
    g = parse_vary("Bp=normal(300N s/m, 10 %)", P0).factors[0]
    assert g.b == pytest.approx(30.0)


def test_normal_forms():
    f = {x.name: x for x in parse_vary("coulomb_force=normal(150N, 30N),mt=normal(20%),"
                                       "Ps=normal(4MPa, 0.5MPa)", P0, B0).factors}
    assert (f["coulomb_force"].target, f["coulomb_force"].a, f["coulomb_force"].b) == ("bench", 150.0, 30.0)
    assert (f["mt"].a, f["mt"].b) == (25.0, pytest.approx(5.0))
    assert (f["Ps"].a, f["Ps"].b) == (4e6, 5e5)
    neg = parse_factor("Ps", "normal(20%)", -2e6)  # sigma from |mean|
    assert (neg.a, neg.b) == (-2e6, pytest.approx(4e5))
    neg2 = parse_factor("Ps", "normal(-1MPa, 10%)", 5e6)
    assert (neg2.a, neg2.b) == (-1e6, pytest.approx(1e5))


@pytest.mark.parametrize("text", ["mt=normal(25kg)", "mt=normal(1kg, 2kg, 3kg)", "mt=normal()"])
def test_normal_with_the_wrong_arguments(text):
    assert _err(text) == (f"--vary: mt: write normal(MEAN, SIGMA), normal(MEAN, N%) or normal(N%) "
                          f"(got {text[3:]!r})")


def test_normal_sigma_zero_is_refused():
    assert _err("mt=normal(25kg, 0kg)") == "--vary: mt: sigma must be > 0 (got 0.0)"


# --------------------------------------------------------------------------- Factor
def test_factor_checks_and_floats():
    f = Factor("mt", "plant", "uniform", 1, 2)
    assert type(f.a) is float and type(f.b) is float and f.text == ""
    n = Factor("mt", "plant", "normal", 5, 1)  # a mean above its sigma is fine
    assert (n.a, n.b) == (5.0, 1.0)
    for kw, msg in [(dict(dist="triangular", a=1, b=2), "mt: distribution must be uniform or normal (got 'triangular')"),
                    (dict(dist="uniform", a=0, b=math.inf), "mt: bounds must be finite (got inf)"),
                    (dict(dist="uniform", a=math.nan, b=1), "mt: bounds must be finite (got nan)"),
                    (dict(dist="normal", a=1, b=0), "mt: sigma must be > 0 (got 0.0)"),
                    (dict(dist="normal", a=1, b=-1), "mt: sigma must be > 0 (got -1.0)")]:
        with pytest.raises(ValueError) as exc:
            Factor("mt", "plant", **kw)
        assert str(exc.value) == msg


def test_uniform_ppf_and_bounds_by_hand():
    f = Factor("mt", "plant", "uniform", 20.0, 60.0)
    np.testing.assert_allclose(f.ppf([0.0, 0.25, 1.0]), [20.0, 30.0, 60.0], rtol=0, atol=1e-12)
    assert f.bounds == (20.0, 60.0)


def test_normal_ppf_at_0_half_and_1_and_its_bounds():
    f = Factor("Bp", "plant", "normal", 300.0, 30.0)
    got = f.ppf(np.array([0.0, 0.5, 0.975, 1.0]))
    assert np.all(np.isfinite(got))
    # truncated at mean +/- 3 sigma (NORMAL_TRUNCATION): the ends of the unit interval map onto them
    np.testing.assert_allclose(got, [210.0, 300.0, truncnorm.ppf(0.975, -3.0, 3.0, 300.0, 30.0), 390.0],
                               rtol=1e-12)
    np.testing.assert_allclose(f.ppf([0.1, 0.9]), truncnorm.ppf([0.1, 0.9], -3.0, 3.0, 300.0, 30.0), rtol=1e-12)
    assert f.bounds == (210.0, 390.0)


def test_factor_to_dict():
    assert Factor("mt", "plant", "uniform", 20.0, 60.0, "mt=20..60kg").to_dict() == {
        "name": "mt", "target": "plant", "dist": "uniform", "low": 20.0, "high": 60.0, "unit": "kg",
        "text": "mt=20..60kg"}
    assert Factor("coulomb_force", "bench", "normal", 150.0, 30.0).to_dict() == {
        "name": "coulomb_force", "target": "bench", "dist": "normal", "mean": 150.0, "sigma": 30.0,
        "unit": "N", "text": ""}


# --------------------------------------------------------------------------- names and items
def test_unknown_and_switch_parameters():
    msg = _err("nonsense=1..2kg")
    assert msg.startswith("--vary: nonsense: not a variable parameter; known: Ap, Bp, Ctp, Ka, Kc, Kf, Ksv, Ps, Vt, ")
    assert "switch" not in msg
    assert _err("friction=0..1").startswith("--vary: friction: not a variable parameter (a switch, not a number); known: ")


@pytest.mark.parametrize("text, item", [("=5", "'=5'"), ("mt=", "'mt='"), ("mt", "'mt'"), ("mt= ", "'mt='")])
def test_malformed_items(text, item):
    assert _err(text) == f"--vary: malformed item {item}; write name=range, e.g. mt=20..60kg"


def test_items_split_outside_parentheses_and_empty_items_skipped():
    space = parse_vary(" Bp=normal(300N s/m, 10%) ,, mt=20..60kg, ", P0)
    assert space.names == ("Bp", "mt") and space.spec() == "Bp=normal(300N s/m, 10%),mt=20..60kg"
    assert _err(" , ") == "--vary: no parameter given"
    assert _err("") == "--vary: no parameter given"
    assert _err("mt=20..60kg, mt=±5%", source="x.toml") == "x.toml: mt given twice"


def test_bench_nominal_and_errors_carry_the_source():
    f = parse_vary("coulomb_force=±10%", P0, B0).factors[0]
    assert (f.target, f.a, f.b) == ("bench", pytest.approx(90.0), pytest.approx(110.0))
    assert _err("coulomb_force=±10%", bench=None, source="p.toml") == \
        "p.toml: coulomb_force: is a bench parameter; it needs --plant bench"
    assert _err("mt=uniform", source="s").startswith("s: mt: ")


def test_uncertainty_table_forms():
    assert uncertainty_table(None, P0).factors == ()
    space = uncertainty_table({"mt": "20..60kg"}, P0)
    assert space.names == ("mt",) and space.factors[0].b == 60.0
    for table, msg in [("mt", "[uncertainty]: must be a table"),
                       ({"mt": 3}, "[uncertainty]: mt: must be a string such as \"±30%\" (got 3)"),
                       ({"nonsense": "1..2"}, "[uncertainty]: nonsense: not a variable parameter")]:
        with pytest.raises(ValueError) as exc:
            uncertainty_table(table, P0)
        assert str(exc.value).startswith(msg)


# --------------------------------------------------------------------------- space
def test_space_ppf_shapes_merge_and_duplicates():
    a = Factor("mt", "plant", "uniform", 20.0, 60.0, "mt=20..60kg")
    b = Factor("Ps", "plant", "uniform", 4e6, 6e6, "Ps=4..6MPa")
    space = UncertaintySpace([a, b])
    assert isinstance(space.factors, tuple) and space.dim == 2 and space.names == ("mt", "Ps")
    np.testing.assert_allclose(space.ppf([0.5, 0.25]), [[40.0, 4.5e6]])
    with pytest.raises(ValueError) as exc:
        space.ppf(np.zeros((2, 3)))
    assert str(exc.value) == "unit: needs 2 columns (got 3)"
    assert UncertaintySpace(()).ppf(np.zeros((5, 0))).shape == (5, 0)
    with pytest.raises(ValueError, match=r"uncertainty: a parameter is given twice \(\['mt', 'mt'\]\)"):
        UncertaintySpace((a, a))
    c = Factor("mt", "plant", "uniform", 1.0, 2.0)
    d = Factor("Bp", "plant", "uniform", 1.0, 2.0)
    merged = space.merged(UncertaintySpace((d, c)))
    assert merged.names == ("mt", "Ps", "Bp") and merged.factors[0] is c
    assert space.to_dict()[1]["low"] == 4e6 and space.spec() == "mt=20..60kg,Ps=4..6MPa"


def test_apply_plant_bench_and_coupling():
    space = parse_vary("mt=20..60kg,Ps=4..6MPa", P0)
    plant = space.apply(Linear3Plant(), [30.0, 5.5e6])
    assert (plant.params.mt, plant.params.Ps) == (30.0, 5.5e6)
    empty = Linear3Plant()
    assert UncertaintySpace(()).apply(empty, []) is empty
    bench_space = parse_vary("coulomb_force=50..250N", P0, B0)
    with pytest.raises(ValueError) as exc:
        bench_space.apply(Linear3Plant(), [80.0])
    assert str(exc.value) == "coulomb_force: bench parameters need the bench plant"
    moved = bench_space.apply(BenchPlant(), [80.0])
    assert (moved.bench.coulomb_force, moved.bench.static_force) == (80.0, pytest.approx(104.0))  # 80 * 130/100
    both = parse_vary("coulomb_force=50..250N,static_force=260..300N", P0, B0).apply(BenchPlant(), [80.0, 280.0])
    assert (both.bench.coulomb_force, both.bench.static_force) == (80.0, 280.0)
    no_coulomb = BenchPlant(bench=dataclasses.replace(B0, coulomb_force=0.0, static_force=50.0))
    kept = bench_space.apply(no_coulomb, [20.0])  # no ratio of a zero Coulomb force: static stays
    assert (kept.bench.coulomb_force, kept.bench.static_force) == (20.0, 50.0)
    mixed = parse_vary("mt=20..60kg,coulomb_force=50..250N", P0, B0).apply(BenchPlant(), [30.0, 80.0])
    assert (mixed.params.mt, mixed.bench.coulomb_force) == (30.0, 80.0)


# --------------------------------------------------------------------------- design
def test_design_columns_are_scipy_sobol_at_seed_0():
    space = parse_vary("mt=20..60kg,Bp=normal(300N s/m, 10%)", P0)
    d = sample_design(space, 8, seed=0)
    ref = qmc.Sobol(2, scramble=True, rng=np.random.default_rng(0)).random(8)
    np.testing.assert_array_equal(d.unit, ref)
    np.testing.assert_allclose(d.values[:, 0], 20.0 + 40.0 * ref[:, 0], rtol=1e-14)
    np.testing.assert_allclose(d.values[:, 1], truncnorm.ppf(ref[:, 1], -3.0, 3.0, 300.0, 30.0), rtol=1e-12)
    assert (d.method, d.seed, len(d), d.space) == ("sobol", 0, 8, space)
    assert type(d.seed) is int
    seed0 = np.random.SeedSequence([0, 0x5EED]).generate_state(1).astype(np.int64)[0]
    assert d.noise_seeds.dtype == np.int64 and np.all(d.noise_seeds == seed0)


def test_noise_seed_dimension_is_the_last_sobol_column():
    space = parse_vary("mt=20..60kg,Ps=4..6MPa", P0)
    d = sample_design(space, 16, seed=4, noise_seeds=3)
    ref = qmc.Sobol(3, scramble=True, rng=np.random.default_rng(4)).random(16)
    np.testing.assert_array_equal(d.unit, ref[:, :2])
    seeds = np.random.SeedSequence([4, 0x5EED]).generate_state(3).astype(np.int64)
    pick = np.minimum(np.floor(ref[:, 2] * 3).astype(int), 2)
    np.testing.assert_array_equal(d.noise_seeds, seeds[pick])
    assert len(set(d.noise_seeds.tolist())) == 3
    only_noise = sample_design(UncertaintySpace(()), 5, seed=4, noise_seeds=2)
    assert only_noise.unit.shape == (5, 0) and only_noise.values.shape == (5, 0)
    assert set(only_noise.noise_seeds.tolist()) <= set(
        np.random.SeedSequence([4, 0x5EED]).generate_state(2).astype(np.int64).tolist())


def test_a_noise_coordinate_of_exactly_1_picks_the_last_seed(monkeypatch):
    import ehservo.robust.design as design

    monkeypatch.setattr(design, "_points", lambda d, n, method, seed: np.array([[0.5, 1.0], [0.5, 0.0]]))
    d = sample_design(parse_vary("mt=20..60kg", P0), 2, seed=1, noise_seeds=4)
    seeds = np.random.SeedSequence([1, 0x5EED]).generate_state(4).astype(np.int64)
    np.testing.assert_array_equal(d.noise_seeds, [seeds[3], seeds[0]])


def test_design_is_frozen_and_one_sample_is_enough():
    d = sample_design(parse_vary("mt=20..60kg", P0), 1, seed=0)
    assert len(d) == 1 and d.values.shape == (1, 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.seed = 3


def test_lhs_is_scipy_latin_hypercube_and_no_balance_warning_escapes():
    space = parse_vary("mt=20..60kg,Ps=4..6MPa", P0)
    d = sample_design(space, 10, seed=2, method="lhs")
    np.testing.assert_array_equal(d.unit, qmc.LatinHypercube(2, rng=np.random.default_rng(2)).random(10))
    assert d.method == "lhs" and DESIGNS == ("sobol", "lhs")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sample_design(space, 10, seed=2)  # 10 is no power of 2


@pytest.mark.parametrize("kw, msg", [
    (dict(n=0), "n: must be an integer >= 1 (got 0)"), (dict(n=True), "n: must be an integer >= 1 (got True)"),
    (dict(n=2.0), "n: must be an integer >= 1 (got 2.0)"), (dict(seed=-1), "seed: must be an integer >= 0 (got -1)"),
    (dict(seed=False), "seed: must be an integer >= 0 (got False)"),
    (dict(noise_seeds=0), "noise_seeds: must be an integer >= 1 (got 0)"),
    (dict(method="halton"), "method: must be one of sobol, lhs (got 'halton')"),
])
def test_design_arguments_are_checked(kw, msg):
    args = {"n": 4, "seed": 1, **kw}
    with pytest.raises(ValueError) as exc:
        sample_design(parse_vary("mt=20..60kg", P0), args.pop("n"), **args)
    assert str(exc.value) == msg


def test_design_accepts_numpy_integers_and_refuses_nothing_to_vary():
    d = sample_design(parse_vary("mt=20..60kg", P0), np.int64(4), seed=np.int64(0), noise_seeds=np.int64(1))
    assert len(d) == 4
    with pytest.raises(ValueError) as exc:
        sample_design(UncertaintySpace(()), 4, seed=0)
    assert str(exc.value) == "uncertainty: nothing varies; give parameters to vary or noise_seeds > 1"


# --------------------------------------------------------------------------- units of every kind
def test_values_take_the_units_of_their_kind():
    f = {x.name: x for x in parse_vary(
        "u0=9000mV..11V,omega_sv=90Hz..110Hz,stroke=90mm..0.11m,coulomb_force=0.05kN..250N,"
        "mt=20000g..60kg,beta_e=0.5GPa..9000bar,spool_max=1..1.2", P0, B0).factors}
    assert (f["u0"].a, f["u0"].b) == (9.0, 11.0)
    assert (f["omega_sv"].a, f["omega_sv"].b) == (pytest.approx(2 * np.pi * 90), pytest.approx(2 * np.pi * 110))
    assert (f["stroke"].a, f["stroke"].b) == (pytest.approx(0.09), 0.11)
    assert (f["coulomb_force"].a, f["coulomb_force"].b) == (50.0, 250.0)
    assert (f["mt"].a, f["mt"].b) == (20.0, 60.0)
    assert (f["beta_e"].a, f["beta_e"].b) == (5e8, 9e8)
    assert (f["spool_max"].target, f["spool_max"].a, f["spool_max"].b) == ("bench", 1.0, 1.2)


def test_bench_units_are_those_of_the_bench_parameters():
    from ehservo.robust.uncertainty import BENCH_UNITS, FIELD_UNITS

    assert BENCH_UNITS == {"rated_current": "A", "spool_max": "1", "dead_volume": "m^3",
                           "transition_pressure": "Pa", "external_leakage_fraction": "1", "coulomb_force": "N",
                           "static_force": "N", "stribeck_velocity": "m/s", "smoothing_velocity": "m/s",
                           "spool_lap": "1", "friction_asymmetry": "1", "air_fraction": "1", "polytropic_index": "1",
                           "atmospheric_pressure": "Pa", "dead_volume_ratio": "1", "supply_drop": "Pa",
                           "supply_time_constant": "s", "spool_rate_limit": "1/s"}
    assert FIELD_UNITS["Ksv"] == ("plant", "m^3/(s A)") and FIELD_UNITS["dead_volume"] == ("bench", "m^3")
    f = parse_vary("rated_current=0.03..0.05A,dead_volume=1e-5..3e-5m^3,stribeck_velocity=0.005..0.02m/s,"
                   "transition_pressure=0.5bar..2bar", P0, B0).factors
    assert [(x.a, x.b) for x in f] == [(0.03, 0.05), (1e-5, 3e-5), (0.005, 0.02), (5e4, 2e5)]


def test_normal_is_case_blind_and_a_percent_mean_is_refused():
    f = parse_vary("mt=NORMAL(20%)", P0).factors[0]
    assert (f.dist, f.a, f.b) == ("normal", 25.0, pytest.approx(5.0))
    assert "mt" in _err("mt=normal(10%, 2kg)")


def test_coupling_for_a_small_coulomb_force():
    base = BenchPlant(bench=dataclasses.replace(B0, coulomb_force=0.5, static_force=0.65))
    moved = parse_vary("coulomb_force=0.1..2N", P0, base.bench).apply(base, [1.0])
    assert (moved.bench.coulomb_force, moved.bench.static_force) == (1.0, pytest.approx(1.3))


# --------------------------------------------------------------------------- second mutation run (issue 25)
def test_normal_ppf_outside_the_unit_interval_stays_at_the_truncation_ends():
    f = Factor("Bp", "plant", "normal", 300.0, 30.0)
    np.testing.assert_allclose(f.ppf([-0.5, 1.5]), [210.0, 390.0], rtol=1e-12)  # mean -/+ 3 sigma


def test_the_left_end_of_a_range_borrows_the_right_unit_only_when_the_right_parses():
    assert _err("mt=20..abc") == "--vary: mt: '20' has no unit; write e.g. 25kg"
    f = parse_vary("mt=20..60kg", P0).factors[0]
    assert (f.a, f.b) == (20.0, 60.0)


def test_bench_factors_on_a_linear_plant_are_refused_before_any_value_is_set():
    space = parse_vary("mt=20..60kg,coulomb_force=50..250N,static_force=260..300N", P0, B0)
    with pytest.raises(ValueError) as exc:  # mt = -1 would fail too: the plant check comes first
        space.apply(Linear3Plant(), [-1.0, 80.0, 280.0])
    assert str(exc.value) == "coulomb_force, static_force: bench parameters need the bench plant"
    with pytest.raises(ValueError) as exc:
        space.changed(P0, None, [30.0, 80.0, 280.0])
    assert str(exc.value) == "coulomb_force, static_force: bench parameters need the bench plant"


@pytest.mark.parametrize("text, message", [
    ("mt=-5..10kg", "--vary: mt=-5..10kg: its range -5 kg..10 kg reaches -5 kg, an invalid value "
                    "(mt: must be > 0 (got -5.0))"),
    ("mt=normal(25kg, 10kg)", "--vary: mt=normal(25kg, 10kg): its support (mean ± 3 sigma) -5 kg..55 kg reaches "
                              "-5 kg, an invalid value (mt: must be > 0 (got -5.0))"),
    ("xi_sv=-0.1..0.6", "--vary: xi_sv=-0.1..0.6: its range -0.1..0.6 reaches -0.1, an invalid value "
                        "(xi_sv: must be > 0 (got -0.1))"),  # dimensionless: no unit printed
    ("static_force=50..300N", "--vary: static_force=50..300N: its range 50 N..300 N reaches 50 N, an invalid "
                              "value (static_force: must be >= coulomb_force (100.0) (got 50.0))"),
])
def test_support_messages_name_the_item_the_support_and_the_end(text, message):
    assert _err(text) == message


def test_two_valid_factors_with_an_invalid_corner_are_refused():
    # corners in itertools.product order: (50, 120), (50, 300), (250, 120) is the first invalid one
    assert _err("coulomb_force=50..250N,static_force=120..300N") == (
        "--vary: the combination coulomb_force=250 N, static_force=120 N is invalid (static_force: must be "
        ">= coulomb_force (250.0) (got 120.0)); narrow the ranges")


_TEN = "Ps=4..6MPa,beta_e=±10%,mt=20..30kg,Bp=±10%,Kf=±10%,Ka=±10%,u0=9..11V,omega_sv=±10%,xi_sv=0.4..0.6,Ksv=±10%"


def test_corners_are_checked_up_to_twelve_factors():
    """docs: every corner of the box is checked for up to 12 factors (4096 corners), not beyond."""
    clash = "coulomb_force=50..250N,static_force=120..300N"
    assert len(_TEN.split(",")) == 10
    with pytest.raises(ValueError, match=r"^--vary: the combination .* is invalid"):
        parse_vary(f"{_TEN},{clash}", P0, B0)  # 12 factors: checked
    space = parse_vary(f"{_TEN},Kc=±10%,{clash}", P0, B0)  # 13: only each factor's own ends
    assert space.dim == 13


def test_combined_space_sources_their_precedence_and_messages(tmp_path):
    unc = tmp_path / "u.toml"
    unc.write_text('[uncertainty]\nmt = "20..40kg"\nPs = "4..6MPa"\n')
    table = {"mt": "±10%", "Bp": "±20%"}
    assert combined_space(P0, table=None).factors == ()
    only_table = combined_space(P0, table=table)
    assert only_table.names == ("mt", "Bp") and only_table.factors[0].a == pytest.approx(22.5)
    for space in (combined_space(P0, table=table, file=unc), combined_space(P0, table=table, vary=f"@{unc}"),
                  combined_space(P0, table=table, vary=f" @ {unc} ")):
        f = {x.name: x for x in space.factors}
        assert space.names == ("mt", "Bp", "Ps") and (f["mt"].a, f["mt"].b) == (20.0, 40.0)
    space = combined_space(P0, table=table, file=unc, vary="mt=25..26kg,Kf=±1%")
    f = {x.name: x for x in space.factors}
    assert space.names == ("mt", "Bp", "Ps", "Kf") and (f["mt"].a, f["mt"].b) == (25.0, 26.0)
    with pytest.raises(ValueError) as exc:
        combined_space(P0, file=unc, vary=f"@{unc}", vary_source="--tune-vary")
    assert str(exc.value) == (f"--tune-vary: one uncertainty file only (got {unc}, {unc}: --uncertainty and "
                              f"--vary @FILE name the same thing)")
    with pytest.raises(ValueError) as exc:
        combined_space(P0, table={"mt": 3}, table_source="p.toml [uncertainty]")
    assert str(exc.value) == "p.toml [uncertainty]: mt: must be a string such as \"±30%\" (got 3)"
    with pytest.raises(ValueError) as exc:
        combined_space(P0, file=unc, vary="mt=-1..2kg")
    assert str(exc.value).startswith("--vary: mt=-1..2kg: its range")
    with pytest.raises(ValueError) as exc:
        combined_space(P0, file=tmp_path / "missing.toml")
    assert "missing.toml" in str(exc.value)


def test_combined_sources_are_checked_together_under_the_vary_source(tmp_path):
    clash = tmp_path / "c.toml"
    clash.write_text('[uncertainty]\nstatic_force = "120..300N"\n')
    for kw in (dict(file=clash), dict(vary="static_force=120..300N"), dict(vary=f"@{clash}")):
        with pytest.raises(ValueError) as exc:  # each source valid alone
            combined_space(P0, B0, table={"coulomb_force": "100..200N"}, table_source="T", vary_source="V", **kw)
        assert str(exc.value).startswith("V: the combination coulomb_force=200 N, static_force=120 N is invalid")


def test_read_uncertainty_file_messages(tmp_path):
    from ehservo.robust.uncertainty import read_uncertainty_file

    cases = {"both.toml": '[plant]\nmt = 3.0\n[uncertainty]\nmt = "1..2kg"\n[x]\na = 1\n',
             "none.toml": "[plant]\nmt = 3.0\n", "scalar.toml": "uncertainty = 3\n"}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
    good = tmp_path / "good.toml"
    good.write_text('[uncertainty]\nmt = "1..2kg"\nBp = "±5%"\n')
    assert read_uncertainty_file(good) == {"mt": "1..2kg", "Bp": "±5%"}
    assert type(read_uncertainty_file(str(good))) is dict
    for name, message in [("both.toml", "holds [plant], [x] besides [uncertainty]; only the [uncertainty] table "
                                        "is read here (give a plant with --params)"),
                          ("none.toml", "has no [uncertainty] table"), ("scalar.toml", "has no [uncertainty] table")]:
        with pytest.raises(ValueError) as exc:
            read_uncertainty_file(tmp_path / name)
        assert str(exc.value) == f"{tmp_path / name}: {message}"


def test_split_files_and_items():
    from ehservo.robust.uncertainty import split_files

    assert split_files("@ a.toml ,mt=1..2kg, Bp=normal(400N s/m, 10%),@b.toml") == (
        ["a.toml", "b.toml"], "mt=1..2kg,Bp=normal(400N s/m, 10%)")
    assert split_files("mt=1..2kg") == ([], "mt=1..2kg")
    space = parse_vary("Bp=normal(400N s/m, 10%),mt=normal(20%),Ps=normal(4MPa, 0.5MPa)", P0)
    assert space.names == ("Bp", "mt", "Ps")  # the depth goes back to 0 after each ")"


def test_a_time_constant_takes_time_units_and_nothing_varied_is_the_same_plant():
    f = parse_vary("supply_time_constant=5ms..0.02s", P0, B0).factors[0]
    assert (f.target, f.a, f.b) == ("bench", pytest.approx(0.005), 0.02)
    bench = BenchPlant()
    assert UncertaintySpace(()).apply(bench, []) is bench  # neither params nor bench replaced
    moved = parse_vary("mt=20..60kg", P0, B0).apply(bench, [30.0])
    assert moved.params.mt == 30.0 and moved.bench is bench.bench


def test_a_parameter_given_twice_in_a_space_is_one_exact_message():
    a = Factor("mt", "plant", "uniform", 20.0, 60.0)
    with pytest.raises(ValueError) as exc:
        UncertaintySpace((a, a))
    assert str(exc.value) == "uncertainty: a parameter is given twice (['mt', 'mt'])"


# --------------------------------------------------------------------------- an FMU's own parameters
def _fmu(text, nominal=0.1, unit="m3/s"):
    return parse_factor("kv", text, nominal, target="fmu", unit=unit)


def test_an_fmu_parameter_takes_bare_numbers_or_exactly_its_unit():
    for text in ("0.08..0.12", "0.08m3/s..0.12m3/s", "0.08..0.12m3/s", " 0.08 .. 0.12 m3/s "):
        f = _fmu(text)
        assert (f.name, f.target, f.dist, f.a, f.b, f.unit, f.text) == (
            "kv", "fmu", "uniform", 0.08, 0.12, "m3/s", f"kv={text}")
    assert _fmu("0.08..0.12").to_dict()["unit"] == "m3/s"
    f = _fmu("±10%")
    assert (f.dist, f.a, f.b) == ("uniform", pytest.approx(0.09, rel=1e-15), pytest.approx(0.11, rel=1e-15))
    f = _fmu("normal(0.2m3/s, 0.01)")
    assert (f.dist, f.a, f.b) == ("normal", 0.2, 0.01)
    f = _fmu("normal(5%)", nominal=-4.0)
    assert (f.dist, f.a, f.b) == ("normal", -4.0, pytest.approx(0.2, rel=1e-15))


def test_an_fmu_parameter_without_a_declared_unit():
    f = parse_factor("gain", "2..3", 2.5, target="fmu")  # the FMU declares no unit: unit defaults to ''
    assert (f.a, f.b, f.unit) == (2.0, 3.0, "")
    with pytest.raises(ValueError) as exc:
        parse_factor("gain", "2..3kg", 2.5, target="fmu")
    assert str(exc.value) == "gain: write the value as a bare number in its unit (got '2kg')"  # the left end, first


def test_an_fmu_parameter_in_another_unit_or_not_a_number_is_one_exact_message():
    with pytest.raises(ValueError) as exc:
        _fmu("0.08l/s..0.12m3/s")
    assert str(exc.value) == "kv: write the value as a bare number in m3/s or as 0.08m3/s (got '0.08l/s')"
    with pytest.raises(ValueError) as exc:
        _fmu("0.08..0.12l/s")  # the right end's unit is the left end's too: the left is checked first, with it
    assert str(exc.value) == "kv: write the value as a bare number in m3/s or as 0.08m3/s (got '0.08l/s')"
    with pytest.raises(ValueError) as exc:
        _fmu("abc..0.12")
    assert str(exc.value) == "kv: 'abc' is not a number"
