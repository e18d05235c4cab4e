"""The controllers' small shared modules, pinned by hand (issue 25, mutation testing).

``control/space.py`` (a tuned parameter's map from the unit box, its checks, which
parameters a problem tunes), ``control/base.py`` (the controller interface),
``control/registry.py`` (the dispatch codes), ``control/defaults.py`` (the bench's
DSVSC, against ``study/data/tuned.toml``) and ``control/openloop.py`` (the played-back
commands). Every expected value is written out by hand or read from the data file,
never computed with the function under test.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from dataclasses import dataclass
from importlib import resources
from typing import ClassVar

import numpy as np
import pytest

from ehservo.control import DSVSC, PID, SMC, IntegralSMC, OpenLoop, SuperTwistingSMC, TerminalSMC
from ehservo.control.base import Controller
from ehservo.control.defaults import PLANT_DEFAULTS, plant_defaults
from ehservo.control.openloop import openloop_step
from ehservo.control.registry import CONTROLLER_CLASSES, CONTROLLERS, controller_code
from ehservo.control.space import Parameter, SearchSpace, class_defaults
from ehservo.model.parameters import SystemParameters


# --------------------------------------------------------------------------- space.py: Parameter
def test_log_parameter_maps_the_unit_box_by_hand():
    p = Parameter("k", 1.0, 100.0)  # the default scale is "log"
    assert p.scale == "log"
    x = p.from_unit(np.array([-1.0, -0.5, 0.0, 0.5, 1.0]))
    np.testing.assert_allclose(x, [1.0, 10 ** 0.5, 10.0, 10 ** 1.5, 100.0], rtol=1e-14)
    # outside [-1, 1] the coordinate is clipped first
    assert float(p.from_unit(3.0)) == 100.0 and float(p.from_unit(-7.0)) == 1.0
    assert p.from_unit([[0.0, 2.0]]).shape == (1, 2)
    np.testing.assert_allclose(p.to_unit([1.0, 10.0, 100.0, 1000.0]), [-1.0, 0.0, 1.0, 2.0], atol=1e-15)


def test_linear_parameter_maps_the_unit_box_by_hand():
    p = Parameter("g", 2.0, 6.0, "linear")
    np.testing.assert_allclose(p.from_unit([-1.0, -0.5, 0.0, 0.5, 1.0, 4.0, -4.0]),
                               [2.0, 3.0, 4.0, 5.0, 6.0, 6.0, 2.0], rtol=0, atol=1e-15)
    # the inverse is not clipped: 8 lies half a range past the top
    np.testing.assert_allclose(p.to_unit([2.0, 3.0, 4.0, 6.0, 8.0, 0.0]), [-1.0, -0.5, 0.0, 1.0, 2.0, -2.0],
                               rtol=0, atol=1e-15)
    # a linear range may start at or below zero
    q = Parameter("k1", -10.0, 10.0, "linear")
    assert float(q.from_unit(0.0)) == 0.0 and float(q.from_unit(-1.0)) == -10.0
    assert float(Parameter("z", 0.0, 1.0, "linear").from_unit(1.0)) == 1.0


def test_from_unit_stays_in_the_range_despite_round_off():
    """exp(log(5)) = 4.999999999999999 and exp(log(1) + log(3)) = 3.0000000000000004: the clip keeps the ends."""
    assert math.exp(math.log(5.0)) < 5.0 and math.exp(math.log(3.0)) > 3.0  # the round-off is real
    assert float(Parameter("k", 5.0, 35.0).from_unit(-1.0)) == 5.0
    assert float(Parameter("k", 1.0, 3.0).from_unit(1.0)) == 3.0


def test_log_to_unit_of_zero_or_negative_values_is_silent():
    p = Parameter("k", 1.0, 100.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        z = p.to_unit([0.0, -1.0])
    assert z[0] == -math.inf and math.isnan(z[1])


@pytest.mark.parametrize("kwargs, message", [
    ({"name": "", "low": 1.0, "high": 2.0}, "name: must be a non-empty string (got '')"),
    ({"name": None, "low": 1.0, "high": 2.0}, "name: must be a non-empty string (got None)"),
    ({"name": "k", "low": math.nan, "high": 2.0}, "k: low: must be finite (got nan)"),
    ({"name": "k", "low": 1.0, "high": math.inf}, "k: high: must be finite (got inf)"),
    ({"name": "k", "low": 2.0, "high": 1.0}, "k: needs low < high (got low=2.0, high=1.0)"),
    ({"name": "k", "low": 2, "high": 2}, "k: needs low < high (got low=2.0, high=2.0)"),
    ({"name": "k", "low": 1.0, "high": 2.0, "scale": "cubic"}, "k: scale must be 'log' or 'linear' (got 'cubic')"),
    ({"name": "k", "low": -1.0, "high": 2.0}, "k: a log-scaled parameter needs low > 0 (got low=-1.0)"),
    ({"name": "k", "low": 0.0, "high": 2.0, "scale": "log"}, "k: a log-scaled parameter needs low > 0 (got low=0.0)"),
])
def test_parameter_refusals_are_one_exact_message(kwargs, message):
    with pytest.raises(ValueError) as info:
        Parameter(**kwargs)
    assert str(info.value) == message


def test_parameter_bounds_become_floats():
    p = Parameter("k", 1, 4, "linear")
    assert type(p.low) is float and type(p.high) is float and (p.low, p.high) == (1.0, 4.0)
    assert Parameter("k", -1, 0, "linear").high == 0.0


def test_parameters_and_spaces_are_frozen():
    from dataclasses import FrozenInstanceError

    p = Parameter("k", 1.0, 4.0)
    with pytest.raises(FrozenInstanceError):
        p.low = 2.0
    with pytest.raises(FrozenInstanceError):
        SearchSpace((p,)).parameters = ()


# --------------------------------------------------------------------------- space.py: SearchSpace
def test_tuned_leaves_out_the_fixed_and_the_unless_parameters():
    a, b, c = Parameter("a", 1.0, 2.0), Parameter("b", 1.0, 2.0), Parameter("phi", 1.0, 2.0)
    space = SearchSpace((a, b, c), unless=(("phi", "switching", "sign"),))
    assert space.names == ("a", "b", "phi")
    assert space.tuned({}, {}) == (a, b, c)  # the gain unknown: phi tuned
    assert space.tuned({}, {"switching": "sign"}) == (a, b)  # the default says sign
    assert space.tuned({}, {"switching": "tanh"}) == (a, b, c)
    assert space.tuned({"switching": "tanh"}, {"switching": "sign"}) == (a, b, c)  # the fixed gain wins
    assert space.tuned({"switching": "sign"}, {"switching": "tanh"}) == (a, b)
    assert space.tuned({"a": 1.5}, {}) == (b, c)
    assert space.tuned({"a": 1.5, "b": 1.2, "phi": 1.1}, {}) == ()
    assert SearchSpace((a,)).unless == () and SearchSpace((a,)).fixable == () and SearchSpace((a,)).to_gains is None


def test_to_gains_is_left_out_of_the_comparison():
    p = (Parameter("a", 1.0, 2.0),)
    assert SearchSpace(p, to_gains=lambda model, point: {}) == SearchSpace(p)
    assert SearchSpace(p, fixable=("x",)) != SearchSpace(p)


def test_class_defaults_are_the_fields_with_a_default():
    from dataclasses import field

    @dataclass(frozen=True)
    class Gains:
        a: float
        b: float = 2.0
        c: str = "x"
        d: tuple = field(default_factory=tuple)

    assert class_defaults(Gains) == {"b": 2.0, "c": "x"}
    assert class_defaults(PID) == PID().gains() and list(class_defaults(PID)) == ["kp", "ki", "kd"]


@pytest.mark.parametrize("cls, box", [
    # docs/tuning.md, "Standard problems": the variants' boxes
    (SuperTwistingSMC, [("c1", 1e2, 1e5, "log"), ("c2", 10.0, 1e3, "log"), ("k1", 1.0, 1e4, "log"),
                        ("k2", 10.0, 1e7, "log"), ("k3", 1.0, 3e3, "log")]),
    (IntegralSMC, [("c1", 1e2, 1e5, "log"), ("c2", 10.0, 1e3, "log"), ("k", 1.0, 3e3, "log"),
                   ("eps", 1.0, 1e6, "log"), ("phi", 0.1, 1e4, "log")]),
    (TerminalSMC, [("lam", 2.0, 500.0, "log"), ("beta", 1.0, 1e5, "log"), ("gamma", 1.05, 1.95, "linear"),
                   ("eta", 1.0, 1e6, "log"), ("phi", 1e-3, 10.0, "log")]),
])
def test_variant_search_boxes_are_the_documented_ones(cls, box):
    space = cls.search_space
    assert [(p.name, p.low, p.high, p.scale) for p in space.parameters] == box
    assert space.unless == () and space.to_gains is None


# --------------------------------------------------------------------------- base.py
def test_the_base_class_declares_an_empty_controller():
    assert Controller.name == "controller" and Controller.kernel == "" and Controller.search_space is None
    assert Controller.layout.names == () and Controller.n_state == 0
    assert Controller.signal_names == () and Controller.signal_units == ()


def test_the_base_class_is_a_frozen_dataclass_without_fields():
    from dataclasses import FrozenInstanceError, fields

    assert fields(Controller) == () and Controller() == Controller() and repr(Controller()) == "Controller()"
    with pytest.raises(FrozenInstanceError):
        Controller().kp = 1.0


def test_initial_state_is_n_state_zeros():
    model = SystemParameters()
    for ctrl, n in ((PID(), 1), (IntegralSMC(), 2), (TerminalSMC(), 0), (OpenLoop(), 1)):
        cs = ctrl.initial_state(model)
        assert cs.dtype == np.float64 and cs.tolist() == [0.0] * n


def test_gains_and_to_dict_are_the_fields():
    c = PID(kp=3.0, ki=0.5)
    assert c.gains() == {"kp": 3.0, "ki": 0.5, "kd": 0.0}
    assert c.to_dict() == {"kind": "pid", "gains": {"kp": 3.0, "ki": 0.5, "kd": 0.0}}
    assert TerminalSMC().to_dict()["kind"] == "tsmc"


def test_from_gains_builds_or_names_every_unknown_gain():
    assert PID.from_gains({"kp": 2.0}) == PID(kp=2.0)
    assert PID.from_gains({}) == PID()
    with pytest.raises(ValueError) as info:
        PID.from_gains({"zeta": 1.0, "alpha": 2.0, "kp": 1.0})
    assert str(info.value) == "gains: unknown gain(s) alpha, zeta for controller 'pid'; known: kp, ki, kd"
    with pytest.raises(ValueError) as info:
        PID.from_gains({"x": 1.0}, source="run.toml [controller]")
    assert str(info.value).startswith("run.toml [controller]: unknown gain(s) x for controller 'pid'")


# --------------------------------------------------------------------------- registry.py
def test_dispatch_codes_are_the_registry_order():
    assert CONTROLLER_CLASSES == (PID, SMC, SuperTwistingSMC, IntegralSMC, TerminalSMC, DSVSC, OpenLoop)
    assert [controller_code(c) for c in (PID, SMC, SuperTwistingSMC, IntegralSMC, TerminalSMC, DSVSC,
                                         OpenLoop)] == [0, 1, 2, 3, 4, 5, 6]
    assert CONTROLLERS == {"pid": PID, "smc": SMC, "stsmc": SuperTwistingSMC, "ismc": IntegralSMC,
                           "tsmc": TerminalSMC, "dsvsc": DSVSC}

    @dataclass(frozen=True)
    class Unregistered(PID):
        name: ClassVar[str] = "unregistered"

    with pytest.raises(ValueError) as info:
        controller_code(Unregistered)
    assert str(info.value) == "controller: Unregistered is not in ehservo.control.registry"


# --------------------------------------------------------------------------- defaults.py
def test_the_bench_dsvsc_defaults_are_the_tuned_toml_entry():
    tuned = tomllib.loads(resources.files("ehservo.study.data").joinpath("tuned.toml").read_text())
    expected = {k: v for k, v in tuned["dsvsc"]["gains"].items() if k != "feedforward"}
    got = plant_defaults("bench", "dsvsc")
    assert got == expected  # exact: the same decimal literals
    assert list(PLANT_DEFAULTS) == ["bench"] and list(PLANT_DEFAULTS["bench"]) == ["dsvsc"]
    got["k1"] = 0.0  # a copy: the table itself cannot change
    assert plant_defaults("bench", "dsvsc")["k1"] == expected["k1"]
    assert type(got) is dict
    assert plant_defaults("bench", "smc") == {} and plant_defaults("linear3", "dsvsc") == {}
    with pytest.raises(TypeError):
        PLANT_DEFAULTS["bench"]["dsvsc"]["k1"] = 0.0  # read-only


# --------------------------------------------------------------------------- openloop.py
def test_open_loop_plays_back_then_holds_the_last_command():
    ctrl = OpenLoop(u=(0.5, -1.0, 2.0))
    assert ctrl.name == "openloop" and ctrl.kernel == "openloop_step" and ctrl.n_state == 1
    assert ctrl.packed(SystemParameters(), 1e-3) == {"n": 3.0, "u": (0.5, -1.0, 2.0)}
    cp = ctrl.pack(SystemParameters(), 1e-3)
    assert cp.tolist() == [3.0, 0.5, -1.0, 2.0]
    cs = ctrl.initial_state(SystemParameters())
    rd, xh, log = np.zeros(4), np.array([9.0, 9.0, 9.0]), np.zeros(0)
    got = [openloop_step(cp, cs, rd, xh, 1e-3, log) for _ in range(5)]
    assert got == [0.5, -1.0, 2.0, 2.0, 2.0] and cs[0] == 5.0


def test_open_loop_commands_are_checked_and_flattened():
    assert OpenLoop(u=np.array([[1, 2], [3, 4]])).u == (1.0, 2.0, 3.0, 4.0)
    assert OpenLoop().u == (0.0,) and OpenLoop(u=7.0).u == (7.0,)
    assert all(type(v) is float for v in OpenLoop(u=(1, 2)).u)
    with pytest.raises(ValueError) as info:
        OpenLoop(u=(0.0, math.nan))
    assert str(info.value) == "u[1]: must be finite (got nan)"
    with pytest.raises(ValueError) as info:
        OpenLoop(u=())
    assert str(info.value) == "u: needs at least one value"
