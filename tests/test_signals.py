"""Tests of ehservo.sim.signals against independent computations.

Sine: closed form ``A w^k sin(w t + phi + k pi/2)`` and central finite
differences. SmoothedStep: the prefilter ``1/(tau s + 1)^n`` simulated with
scipy.signal.lsim (``s^k/(tau s + 1)^n``) and python-control (a chain of lags
whose outputs are the derivatives), a numpy.polynomial closed form, and finite
differences.
"""

from __future__ import annotations

import json
import math
import warnings

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.polynomial import Polynomial
from scipy import signal

from ehservo.sim.signals import (
    REFERENCE_KINDS,
    Reference,
    Sine,
    SmoothedStep,
    Step,
    parse_reference,
    reference_from_dict,
)

# 8th-order central first-derivative stencil, offsets -4..4.
FD_OFFSETS = np.arange(-4, 5)
FD_WEIGHTS = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105,
                       -1 / 280])


def central_difference(f, t: np.ndarray, h: float) -> np.ndarray:
    """d/dt of the vectorised function f at times t, 8th-order accurate."""
    return sum(w * f(t + k * h) for k, w in zip(FD_OFFSETS, FD_WEIGHTS)) / h


def assert_columns_close(actual: np.ndarray, expected: np.ndarray, rel: float) -> None:
    """Each column agrees to `rel` times that column's largest magnitude."""
    assert actual.shape == expected.shape
    for k in range(expected.shape[1]):
        scale = np.max(np.abs(expected[:, k]))
        assert scale > 0.0
        np.testing.assert_allclose(actual[:, k], expected[:, k], rtol=0, atol=rel * scale,
                                   err_msg=f"column {k}")


def check_layout(out: np.ndarray, n: int) -> None:
    assert out.shape == (n, 4)
    assert out.dtype == np.float64
    assert out.flags["C_CONTIGUOUS"]


# --- Step ----------------------------------------------------------------------

def test_step_values_and_zero_derivatives() -> None:
    ref = Step(final=0.02, at=1.0, initial=-0.01)
    t = np.array([0.0, 0.999999, 1.0, 1.5, 10.0])
    out = ref.evaluate(t)
    check_layout(out, 5)
    np.testing.assert_array_equal(out[:, 0], [-0.01, -0.01, 0.02, 0.02, 0.02])
    np.testing.assert_array_equal(out[:, 1:], np.zeros((5, 3)))
    assert ref.final_value == 0.02
    assert ref.kind == "step"
    assert ref.value(0.5) == -0.01
    assert isinstance(ref.value(2.0), float)
    np.testing.assert_array_equal(ref.value(t), out[:, 0])


def test_step_defaults() -> None:
    ref = Step(0.02)
    assert (ref.at, ref.initial) == (0.0, 0.0)
    assert ref.value(-1e-9) == 0.0
    assert ref.value(0.0) == 0.02


def test_scalar_and_list_times() -> None:
    ref = Sine(amplitude=1.0, omega=1.0)
    check_layout(ref.evaluate(0.3), 1)
    check_layout(ref.evaluate([0.1, 0.2]), 2)
    check_layout(ref.evaluate(np.arange(10.0)[::2]), 5)
    check_layout(ref.evaluate(np.empty(0)), 0)


@pytest.mark.parametrize("t", [np.zeros((2, 2)), [0.0, math.nan], [math.inf]])
def test_bad_times_rejected(t: object) -> None:
    for ref in (Step(1.0), Sine(1.0, 1.0), SmoothedStep(1.0)):
        with pytest.raises(ValueError, match="^t: "):
            ref.evaluate(t)


# --- Sine ----------------------------------------------------------------------

SINES = [Sine(amplitude=0.02, omega=0.4 * math.pi),
         Sine(amplitude=0.005, omega=31.4, phase=0.7, offset=-0.01),
         Sine(amplitude=1.5, omega=2.0, phase=-2.0, offset=0.3)]


@pytest.mark.parametrize("ref", SINES)
def test_sine_matches_closed_form(ref: Sine) -> None:
    t = np.linspace(-1.0, 12.0, 777)
    out = ref.evaluate(t)
    check_layout(out, t.size)
    a, w, phi, c = ref.amplitude, ref.omega, ref.phase, ref.offset
    expected = np.array([[c + a * math.sin(w * ti + phi)]
                         + [a * w**k * math.sin(w * ti + phi + k * math.pi / 2)
                            for k in (1, 2, 3)] for ti in t])
    assert_columns_close(out, expected, 1e-12)
    assert ref.final_value is None
    assert ref.kind == "sine"


@pytest.mark.parametrize("ref", SINES)
def test_sine_matches_finite_differences(ref: Sine) -> None:
    t = np.linspace(0.0, 3.0, 101)
    h = 1e-3 / ref.omega
    out = ref.evaluate(t)
    for k in (1, 2, 3):
        fd = central_difference(lambda s, k=k: ref.evaluate(s)[:, k - 1], t, h)
        scale = ref.amplitude * ref.omega**k
        np.testing.assert_allclose(out[:, k], fd, rtol=0, atol=1e-9 * scale)


@given(amplitude=st.just(0.0) | st.floats(1e-12, 1e3), omega=st.floats(1e-3, 1e3),
       phase=st.floats(-10.0, 10.0), offset=st.floats(-1.0, 1.0),
       t=st.lists(st.floats(-100.0, 100.0), min_size=1, max_size=20))
def test_sine_satisfies_its_ode(amplitude: float, omega: float, phase: float,
                                offset: float, t: list[float]) -> None:
    out = Sine(amplitude, omega, phase, offset).evaluate(t)
    # r'' = -w^2 (r - offset), r''' = -w^2 r', and (r-offset)^2 + (r'/w)^2 = A^2
    # r - offset cancels when |offset| >> amplitude: allow for its round-off
    size = amplitude + abs(offset)
    tol = 1e-9 * size * max(1.0, omega) ** 3
    np.testing.assert_allclose(out[:, 2], -omega**2 * (out[:, 0] - offset), rtol=1e-9,
                               atol=tol)
    np.testing.assert_allclose(out[:, 3], -omega**2 * out[:, 1], rtol=1e-9, atol=tol)
    np.testing.assert_allclose(np.hypot(out[:, 0] - offset, out[:, 1] / omega),
                               amplitude, rtol=1e-9, atol=1e-12 * size)


# --- SmoothedStep ----------------------------------------------------------------

def prefilter_denominator(tau: float, order: int) -> np.ndarray:
    """Coefficients of (tau s + 1)^order, highest power first."""
    return np.poly1d([tau, 1.0]) ** order


@pytest.mark.parametrize("order", [3, 4, 5, 6])
def test_smoothstep_matches_scipy_lsim(order: int) -> None:
    tau, at, final, initial = 0.005, 0.2, 0.02, -0.01
    ref = SmoothedStep(final=final, at=at, tau=tau, order=order, initial=initial)
    s = np.linspace(0.0, 0.25, 2501)  # time since the step
    den = prefilter_denominator(tau, order)
    columns = []
    for k in range(4):
        num = np.poly1d([1.0] + [0.0] * k)  # s^k
        _, y, _ = signal.lsim((num.coeffs, den.coeffs), U=np.ones_like(s), T=s)
        columns.append((final - initial) * y + (initial if k == 0 else 0.0))
    expected = np.column_stack(columns)
    out = ref.evaluate(at + s)
    check_layout(out, s.size)
    assert_columns_close(out, expected, 1e-9)


def chain_of_lags(tau: float, order: int) -> control.StateSpace:
    """n first-order lags in series; output k is the k-th derivative of the last state.

    Extended state [u, x1..xn] with u constant: x_i' = (x_{i-1} - x_i)/tau.
    The k-th derivative of x_n is e_n^T A_ext^k [u, x].
    """
    a_ext = np.zeros((order + 1, order + 1))
    for i in range(1, order + 1):
        a_ext[i, i - 1] = 1.0 / tau
        a_ext[i, i] = -1.0 / tau
    rows = np.array([np.linalg.matrix_power(a_ext, k)[order] for k in range(4)])
    return control.ss(a_ext[1:, 1:], a_ext[1:, :1], rows[:, 1:], rows[:, :1])


@pytest.mark.parametrize(("order", "tau"), [(3, 0.002), (4, 0.005), (5, 0.01), (8, 0.001)])
def test_smoothstep_matches_python_control(order: int, tau: float) -> None:
    at, final, initial = 1.0, -0.03, 0.01
    ref = SmoothedStep(final=final, at=at, tau=tau, order=order, initial=initial)
    s = np.linspace(0.0, 40 * tau, 2001)
    response = control.forced_response(chain_of_lags(tau, order), T=s, U=np.ones_like(s))
    expected = (final - initial) * np.asarray(response.outputs).T
    expected[:, 0] += initial
    assert_columns_close(ref.evaluate(at + s), expected, 1e-9)


def polynomial_closed_form(ref: SmoothedStep, t: np.ndarray) -> np.ndarray:
    """r..r''' from exp(-x) q(x) with numpy.polynomial: (e^-x q)' = e^-x (q' - q)."""
    n, tau = ref.order, ref.tau
    q = Polynomial([1.0 / math.factorial(k) for k in range(n)])  # r = 1 - e^-x q
    x = (t - ref.at) / tau
    out = np.zeros((t.size, 4))
    delta = ref.final - ref.initial
    out[:, 0] = ref.initial + delta * (1.0 - np.exp(-x) * q(x))
    g = -q  # r / delta - 1 = e^-x g
    for k in (1, 2, 3):
        g = g.deriv() - g
        out[:, k] = delta * np.exp(-x) * g(x) / tau**k
    return out


@pytest.mark.parametrize("order", [3, 4, 7])
def test_smoothstep_matches_polynomial_form(order: int) -> None:
    ref = SmoothedStep(final=0.05, at=0.5, tau=0.01, order=order, initial=0.01)
    t = 0.5 + np.linspace(0.0, 0.3, 600)
    assert_columns_close(ref.evaluate(t), polynomial_closed_form(ref, t), 1e-12)


@pytest.mark.parametrize("order", [3, 4, 6])
def test_smoothstep_matches_finite_differences(order: int) -> None:
    ref = SmoothedStep(final=0.02, at=1.0, tau=0.005, order=order)
    h = 1e-5
    t = 1.0 + 5 * h + np.linspace(0.0, 0.1, 400)  # stencil stays after the step
    out = ref.evaluate(t)
    for k in (1, 2, 3):
        fd = central_difference(lambda s, k=k: ref.evaluate(s)[:, k - 1], t, h)
        scale = np.max(np.abs(out[:, k]))
        np.testing.assert_allclose(out[:, k], fd, rtol=0, atol=1e-7 * scale)


@pytest.mark.parametrize("order", [4, 5, 9])
def test_smoothstep_continuous_at_step(order: int) -> None:
    ref = SmoothedStep(final=0.02, at=1.0, tau=0.005, order=order, initial=0.004)
    eps = 1e-9
    before, at, after = ref.evaluate([1.0 - eps, 1.0, 1.0 + eps])
    np.testing.assert_array_equal(before, [0.004, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(at, [0.004, 0.0, 0.0, 0.0])
    scales = [0.016, 0.016 / 0.005, 0.016 / 0.005**2, 0.016 / 0.005**3]
    for k in range(4):
        assert abs(after[k] - before[k]) < 1e-6 * scales[k]


def test_order_three_jerk_jumps_by_delta_over_tau_cubed() -> None:
    ref = SmoothedStep(final=0.02, at=1.0, tau=0.005, order=3)
    before, at, after = ref.evaluate([1.0 - 1e-9, 1.0, 1.0 + 1e-9])
    jump = 0.02 / 0.005**3
    assert before[3] == 0.0
    assert math.isclose(at[3], jump, rel_tol=1e-12)
    assert math.isclose(after[3], jump, rel_tol=1e-5)
    np.testing.assert_allclose(after[:3], before[:3], atol=1e-6 * jump * 0.005)


@pytest.mark.parametrize("order", [3, 4, 12])
def test_smoothstep_final_value_reached(order: int) -> None:
    ref = SmoothedStep(final=0.02, at=1.0, tau=0.005, order=order, initial=-0.01)
    late = ref.evaluate([1.0 + 200 * 0.005, 100.0, 1e6])
    np.testing.assert_allclose(late[:, 0], 0.02, rtol=0, atol=1e-15)
    np.testing.assert_allclose(late[:, 1:], 0.0, rtol=0, atol=1e-15)
    assert ref.final_value == 0.02
    t = np.linspace(0.0, 2.0, 4001)
    r = ref.evaluate(t)
    assert np.all(np.diff(r[:, 0]) >= 0.0)  # monotone, no overshoot
    assert np.all(r[:, 0] <= 0.02)
    assert np.all(r[:, 1] >= 0.0)


def test_smoothstep_defaults_and_no_warnings() -> None:
    ref = SmoothedStep(0.02)
    assert (ref.at, ref.tau, ref.order, ref.initial) == (0.0, 0.005, 4, 0.0)
    assert ref.kind == "smoothstep"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = SmoothedStep(1.0, at=0.0, tau=1e-6, order=40).evaluate([-1.0, 0.0, 1e-7, 1e6])
    assert np.all(np.isfinite(out))


# --- validation ----------------------------------------------------------------

@pytest.mark.parametrize(
    ("build", "field", "rule"),
    [
        (lambda: Step(math.nan), "final", "finite"),
        (lambda: Step(0.02, at=math.inf), "at", "finite"),
        (lambda: Step(0.02, initial=-math.inf), "initial", "finite"),
        (lambda: Step("0.02"), "final", "real number"),
        (lambda: Step(True), "final", "real number"),
        (lambda: Sine(-0.01, 1.0), "amplitude", ">= 0"),
        (lambda: Sine(0.01, 0.0), "omega", "> 0"),
        (lambda: Sine(0.01, -1.0), "omega", "> 0"),
        (lambda: Sine(0.01, math.nan), "omega", "finite"),
        (lambda: Sine(0.01, 1.0, phase=math.inf), "phase", "finite"),
        (lambda: Sine(0.01, 1.0, offset=math.nan), "offset", "finite"),
        (lambda: Sine(1e200, 1e50), "omega", "overflows"),
        (lambda: SmoothedStep(0.02, tau=0.0), "tau", "> 0"),
        (lambda: SmoothedStep(0.02, tau=-0.005), "tau", "> 0"),
        (lambda: SmoothedStep(0.02, tau=1e-200), "tau", "overflows"),
        (lambda: SmoothedStep(1e308, initial=-1e308), "final", "overflows"),
        (lambda: SmoothedStep(0.02, order=2), "order", ">= 3"),
        (lambda: SmoothedStep(0.02, order=4.0), "order", "integer"),
        (lambda: SmoothedStep(0.02, order=True), "order", "integer"),
        (lambda: SmoothedStep(0.02, at=math.nan), "at", "finite"),
    ],
)
def test_invalid_fields_rejected(build, field: str, rule: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}: .*{rule}"):
        build()


def test_numpy_scalars_are_coerced() -> None:
    ref = SmoothedStep(np.float32(0.5), order=np.int64(5))
    assert type(ref.final) is float and type(ref.order) is int
    assert json.loads(json.dumps(ref.to_dict()))["order"] == 5


def test_frozen() -> None:
    ref = Step(0.02)
    with pytest.raises(AttributeError):
        ref.final = 0.03  # type: ignore[misc]


def test_common_interface() -> None:
    assert REFERENCE_KINDS == ("step", "sine", "smoothstep")
    for ref in (Step(1.0), Sine(1.0, 1.0), SmoothedStep(1.0)):
        assert isinstance(ref, Reference)
        assert ref.to_dict()["kind"] == ref.kind
        assert ref.spec().startswith(ref.kind + ":")


# --- parse_reference --------------------------------------------------------------

@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("step:final=20mm,at=1s", Step(0.02, 1.0, 0.0)),
        ("step:final=20mm", Step(0.02)),
        (" step : final = 2cm , initial = -5 mm , at = 500ms ", Step(0.02, 0.5, -0.005)),
        ("sine:amp=20mm,omega=0.4pi", Sine(0.02, 0.4 * math.pi)),
        ("sine:amp=20mm,omega=0.2Hz,phase=90deg,offset=1cm",
         Sine(0.02, 2 * math.pi * 0.2, math.pi / 2, 0.01)),
        ("sine:omega=1.2566rad/s,amp=0m", Sine(0.0, 1.2566)),
        ("sine:amp=1mm,omega=2*pi rad/s,phase=-0.5pi", Sine(0.001, 2 * math.pi, -math.pi / 2)),
        ("smoothstep:final=20mm,at=1s,tau=5ms,order=4", SmoothedStep(0.02, 1.0, 0.005, 4)),
        ("smoothstep:final=20mm", SmoothedStep(0.02, 0.0, 0.005, 4, 0.0)),
        ("smoothstep:final=1mm,order=3,tau=2ms,initial=1m",
         SmoothedStep(0.001, 0.0, 0.002, 3, 1.0)),
    ],
)
def test_parse_reference_examples(spec: str, expected: Reference) -> None:
    parsed = parse_reference(spec)
    assert type(parsed) is type(expected)
    for name, value in expected.to_dict().items():
        got = parsed.to_dict()[name]
        assert got == value if isinstance(value, (str, int)) else math.isclose(
            got, value, rel_tol=1e-15, abs_tol=0.0)


@pytest.mark.parametrize(
    ("spec", "key", "problem"),
    [
        ("ramp:final=1m", "kind", "unknown reference kind 'ramp'"),
        ("final=1m", "kind", "unknown reference kind"),
        ("", "kind", "unknown reference kind"),
        ("Step:final=1m", "kind", "unknown reference kind"),
        ("step:final=1mm,foo=1s", "foo", "unknown key"),
        ("sine:amplitude=1mm,omega=1rad/s", "amplitude", "unknown key"),
        ("step:at=1s", "final", "missing required key"),
        ("step", "final", "missing required key"),
        ("sine:amp=1mm", "omega", "missing required key"),
        ("sine:omega=1rad/s", "amp", "missing required key"),
        ("step:final=1mm,final=2mm", "final", "more than once"),
        ("sine:amp=1mm,omega=1Hz,omega=2Hz", "omega", "more than once"),
        ("step:final", "'final'", "malformed"),
        ("step:final:1mm", "'final:1mm'", "malformed"),
        ("step:=1mm", "'=1mm'", "malformed"),
        ("step:final=1mm,,at=1s", "empty item", "key=value"),
        ("step:final=1mm,", "empty item", "key=value"),
        ("step:final=", "final", "empty value"),
        ("step:final=20", "final", "has no unit"),
        ("step:final=20mm,at=1", "at", "has no unit"),
        ("smoothstep:final=1mm,tau=5", "tau", "has no unit"),
        ("sine:amp=1mm,omega=3", "omega", "has no unit"),
        ("sine:amp=1mm,omega=1rad/s,phase=0", "phase", "has no unit"),
        ("step:final=20 in", "final", "unknown length unit"),
        ("step:final=nanmm", "final", "finite"),
        ("sine:amp=-1mm,omega=1rad/s", "amp", ">= 0"),
        ("sine:amp=1mm,omega=0rad/s", "omega", "> 0"),
        ("sine:amp=1mm,omega=-2Hz", "omega", "> 0"),
        ("smoothstep:final=1mm,tau=0s", "tau", "> 0"),
        ("smoothstep:final=1mm,order=2", "order", ">= 3"),
        ("smoothstep:final=1mm,order=4.5", "order", "not an integer"),
        ("smoothstep:final=1mm,order=4mm", "order", "not an integer"),
    ],
)
def test_parse_reference_errors(spec: str, key: str, problem: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_reference(spec)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"reference {spec!r}: ")
    detail = message[len(f"reference {spec!r}: "):]
    assert detail.startswith(key), detail
    assert problem in detail


def test_parse_reference_rejects_non_string() -> None:
    with pytest.raises(TypeError, match="^reference: "):
        parse_reference(None)  # type: ignore[arg-type]


# --- round trips -------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(-1e6, 1e6)

steps = st.builds(Step, final=finite, at=finite, initial=finite)
sines = st.builds(Sine, amplitude=st.floats(0.0, 1e6), omega=st.floats(1e-9, 1e4),
                  phase=finite, offset=finite)
smoothsteps = st.builds(SmoothedStep, final=moderate, at=finite,
                        tau=st.floats(1e-6, 1e3), order=st.integers(3, 50),
                        initial=moderate)
references = st.one_of(steps, sines, smoothsteps)


@given(references)
def test_spec_round_trip(ref: Reference) -> None:
    again = parse_reference(ref.spec())
    assert again == ref
    assert type(again) is type(ref)
    assert again.spec() == ref.spec()


@given(references)
def test_dict_round_trip_through_json(ref: Reference) -> None:
    data = json.loads(json.dumps(ref.to_dict(), allow_nan=False))
    again = reference_from_dict(data)
    assert again == ref
    assert type(again) is type(ref)


def test_to_dict_contents() -> None:
    assert Sine(0.02, 2.0, 0.5, 0.1).to_dict() == {
        "kind": "sine", "amplitude": 0.02, "omega": 2.0, "phase": 0.5, "offset": 0.1}
    assert SmoothedStep(0.02, 1.0).to_dict() == {
        "kind": "smoothstep", "final": 0.02, "at": 1.0, "tau": 0.005, "order": 4,
        "initial": 0.0}
    assert Step(0.02, 1.0).spec() == "step:final=0.02m,at=1s,initial=0m"


def test_reference_from_dict_defaults() -> None:
    assert reference_from_dict({"kind": "smoothstep", "final": 0.02}) == SmoothedStep(0.02)
    assert reference_from_dict({"kind": "sine", "amplitude": 1, "omega": 2}) == Sine(1.0, 2.0)


@pytest.mark.parametrize(
    ("data", "key", "problem"),
    [
        ({"final": 0.02}, "kind", "missing"),
        ({"kind": "ramp", "final": 0.02}, "kind", "unknown reference kind"),
        ({"kind": 3}, "kind", "unknown reference kind"),
        ({"kind": "step", "final": 0.02, "amp": 1.0}, "amp", "unknown key"),
        ({"kind": "step"}, "final", "missing required"),
        ({"kind": "sine", "amplitude": 0.02}, "omega", "missing required"),
        ({"kind": "step", "final": "20mm"}, "final", "string"),
        ({"kind": "step", "final": None}, "final", "real number"),
        ({"kind": "sine", "amplitude": 0.02, "omega": 0.0}, "omega", "> 0"),
        ({"kind": "smoothstep", "final": 0.02, "order": 3.5}, "order", "integer"),
    ],
)
def test_reference_from_dict_errors(data: dict, key: str, problem: str) -> None:
    with pytest.raises(ValueError, match=rf"^{key}: .*{problem}"):
        reference_from_dict(data)


def test_reference_from_dict_rejects_non_mapping() -> None:
    with pytest.raises(ValueError, match="^reference: expected a mapping"):
        reference_from_dict([("kind", "step")])  # type: ignore[arg-type]


def test_parse_load_forms():
    from ehservo.sim.signals import Sine, Step, parse_load

    assert parse_load("500N") == Step(final=500.0)
    assert parse_load("step:final=1.5kN,at=2s,initial=100N") == Step(final=1500.0, at=2.0, initial=100.0)
    assert parse_load("sine:amp=200N,omega=2pi") == Sine(amplitude=200.0, omega=2 * np.pi)
    with pytest.raises(ValueError, match="unknown force unit 'mm'"):
        parse_load("step:final=20mm")
    with pytest.raises(ValueError, match="has no unit"):
        parse_load("500")
