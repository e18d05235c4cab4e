"""The parameters of the virtual bench beyond Table 1: what the linear model ignores.

``BenchParameters`` holds the effects of ``BenchPlant`` (``model/bench.py``; the
equations are in its docstring and ``docs/equations.md`` §8) and their values;
every effect can be switched off by its flag (``BENCH_FLAGS``). The effects of
real hardware added for identification (issue 20: spool lap, direction-dependent
friction, entrained air, unequal dead volumes, supply droop, spool rate limit) have no flag: each
is off at its neutral value (``NEUTRAL_EFFECTS``), which leaves the bench
bitwise unchanged.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping

import numpy as np

from ehservo.core.checks import check_finite, check_nonnegative, check_positive, dataclass_from_dict

__all__ = ["BenchParameters", "BENCH_FLAGS", "NEUTRAL_EFFECTS"]

#: the switchable effects, in the order of ``BenchParameters``
BENCH_FLAGS: tuple[str, ...] = (
    "amplifier_limit",
    "valve_dynamics",
    "spool_limit",
    "orifice",
    "leakage",
    "friction",
    "end_stops",
    "pressure_limits",
)

#: the hardware effects without a flag and the value of each that switches it off
NEUTRAL_EFFECTS: dict[str, float] = {
    "spool_lap": 0.0,
    "friction_asymmetry": 1.0,
    "air_fraction": 0.0,
    "dead_volume_ratio": 1.0,
    "supply_drop": 0.0,
    "spool_rate_limit": 0.0,
}


@dataclass(frozen=True)
class BenchParameters:
    """Effects of the virtual bench beyond the linear model, and their parameters.

    Every effect has a flag (``True`` = modelled). Values are SI. Where a value
    comes from is stated per field; "assumption" means an engineering choice of
    this project within the ranges of docs/equations.md §8, not a number of the paper.

    Parameters
    ----------
    amplifier_limit : bool
        Servo amplifier output limited to the rated current ``+/-rated_current``.
    valve_dynamics : bool
        Second-order spool (``omega_sv``, ``xi_sv`` of Table 1); off: the spool
        follows the amplifier current instantly (proportional valve).
    spool_limit : bool
        Mechanical spool stops at ``+/-spool_max``.
    orifice : bool
        Four-orifice flow with signed square roots of the pressure drops; off:
        flow proportional to the spool position (``Q = Ksv i``, the linear model).
    leakage : bool
        Internal (across the piston) and external (to drain) leakage; off: none.
        The valve's flow-pressure coefficient ``Kc`` stays (it is part of the
        linear model of Table 1).
    friction : bool
        Coulomb and Stribeck friction; the viscous part ``Bp`` (Table 1, part of
        the linear model) always acts.
    end_stops : bool
        Inelastic end stops at ``+/-stroke`` (Table 1: +/-100 mm).
    pressure_limits : bool
        Chamber pressures kept in ``[0, Ps]`` (cavitation at 0, relief at Ps).
    rated_current : float
        Rated valve current [A]; default 0.04 A = Ka u0 of Table 1 (docs/equations.md §8).
    spool_max : float
        Spool travel at the stops as a multiple of the rated opening [-];
        default 1.1 (assumption: stop 10 % beyond the rated opening).
    dead_volume : float
        Dead volume of each chamber (ports, hoses, end clearance) [m^3]; must be
        > 0 so a chamber never empties at a stroke end (Ap * 0.2 m = Vt).
        Default 2e-5 m^3, 10 % of Vt per chamber (assumption).
    transition_pressure : float
        Pressure drop below which the orifice flow turns from the square root
        to laminar (linear) [Pa]; default 1e5 Pa = 1 bar (assumption, as in
        common orifice models; it also bounds the stiffness for RK4).
    external_leakage_fraction : float
        Share f of Table 1's total leakage ``Ctp`` that is external:
        ``Cep = 2 f Ctp``, ``Cip = (1 - f) Ctp`` (so ``Cip + Cep/2 = Ctp``).
        Default 0.5 (assumption: the paper gives only the total).
    coulomb_force : float
        Coulomb friction Fc [N]; default 100 N (docs/equations.md §8: 50-250 N).
    static_force : float
        Break-away (static) friction Fs >= Fc [N]; default 130 N = 1.3 Fc
        (docs/equations.md §8: 1.2-1.5 Fc).
    stribeck_velocity : float
        Stribeck velocity v_s [m/s]; default 0.01 m/s (docs/equations.md §8: 5-20 mm/s).
    smoothing_velocity : float
        Velocity v_t of the tanh that smooths sgn(v) in the friction [m/s];
        default 1e-3 m/s (assumption: keeps the friction slope Fs/v_t =
        1.3e5 N s/m integrable by RK4 at 0.1 ms sub-steps).
    spool_lap : float
        Signed lap e of the four metering edges as a fraction of the rated
        opening, in (-1, 1): > 0 overlap (closed centre, dead band |xv| < e),
        < 0 underlap (all four edges open by -e at the centre), 0 critical
        centre (default; Merritt 1967, ch. 5). Edge openings
        ``x_PA = x_BT = max(0, xv - e)``, ``x_AT = x_PB = max(0, -xv - e)``.
    friction_asymmetry : float
        Ratio > 0 of the retraction (v < 0) to the extension (v > 0) Coulomb
        and break-away forces; ``coulomb_force`` and ``static_force`` are the
        extension values. Default 1 (symmetric).
    air_fraction : float
        Entrained (undissolved) air volume fraction of the oil at atmospheric
        pressure, in [0, 0.5); the bulk modulus becomes pressure dependent
        (docs/bench.md). Default 0: ``beta_e`` of Table 1 at every pressure.
    polytropic_index : float
        Polytropic index n of the entrained air, in [1, 1.4] (1 isothermal,
        1.4 adiabatic); used only with ``air_fraction > 0``. Default 1.
    atmospheric_pressure : float
        Absolute pressure of tank / gauge zero [Pa]; used only with
        ``air_fraction > 0``. Default 101325 Pa.
    dead_volume_ratio : float
        Dead volume of chamber 2 over that of chamber 1 (``dead_volume``), > 0.
        Default 1 (equal dead volumes).
    supply_drop : float
        Static supply-pressure drop at the rated flow ``Ksv rated_current`` [Pa],
        >= 0: ``Ps_static = Ps - supply_drop Q_s / Q_rated`` with ``Q_s`` the
        flow through the two supply (P) edges. Default 0 (ideal supply).
    supply_time_constant : float
        Time constant of the first-order lag of the supply pressure [s], > 0;
        used only with ``supply_drop > 0``. Default 0.01 s (assumption).
    spool_rate_limit : float
        Largest spool speed [rated openings per second, 1/s], >= 0: the
        flow-limited pilot stage of a two-stage valve (a datasheet's 0-100 %
        step time ``T`` gives about ``1 / T``); with ``valve_dynamics`` only.
        Default 0: no limit.

    Examples
    --------
    >>> BenchParameters(coulomb_force=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: coulomb_force: must be >= 0 (got -1.0)
    >>> BenchParameters.linear().friction
    False
    """

    amplifier_limit: bool = True
    valve_dynamics: bool = True
    spool_limit: bool = True
    orifice: bool = True
    leakage: bool = True
    friction: bool = True
    end_stops: bool = True
    pressure_limits: bool = True
    rated_current: float = 0.04
    spool_max: float = 1.1
    dead_volume: float = 2.0e-5
    transition_pressure: float = 1.0e5
    external_leakage_fraction: float = 0.5
    coulomb_force: float = 100.0
    static_force: float = 130.0
    stribeck_velocity: float = 0.01
    smoothing_velocity: float = 1.0e-3
    spool_lap: float = 0.0
    friction_asymmetry: float = 1.0
    air_fraction: float = 0.0
    polytropic_index: float = 1.0
    atmospheric_pressure: float = 101325.0
    dead_volume_ratio: float = 1.0
    supply_drop: float = 0.0
    supply_time_constant: float = 0.01
    spool_rate_limit: float = 0.0

    def __post_init__(self) -> None:
        for name in BENCH_FLAGS:
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name}: must be true or false (got {value!r})")
            object.__setattr__(self, name, bool(value))
        for name in ("rated_current", "spool_max", "dead_volume", "transition_pressure",
                     "stribeck_velocity", "smoothing_velocity"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("coulomb_force", "static_force"):
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))
        f = check_finite("external_leakage_fraction", self.external_leakage_fraction)
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"external_leakage_fraction: must be in [0, 1] (got {f!r})")
        object.__setattr__(self, "external_leakage_fraction", f)
        for name in ("friction_asymmetry", "atmospheric_pressure", "dead_volume_ratio",
                     "supply_time_constant"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("supply_drop", "spool_rate_limit"):
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))
        for name, inside, rule in (("spool_lap", lambda v: -1.0 < v < 1.0, "in (-1, 1)"),
                                   ("air_fraction", lambda v: 0.0 <= v < 0.5, "in [0, 0.5)"),
                                   ("polytropic_index", lambda v: 1.0 <= v <= 1.4, "in [1, 1.4]")):
            value = check_finite(name, getattr(self, name))
            if not inside(value):
                raise ValueError(f"{name}: must be {rule} (got {value!r})")
            object.__setattr__(self, name, value)
        if self.static_force < self.coulomb_force:
            raise ValueError(
                f"static_force: must be >= coulomb_force ({self.coulomb_force!r}) "
                f"(got {self.static_force!r})"
            )

    @classmethod
    def linear(cls, **changes: Any) -> "BenchParameters":
        """Every nonlinear effect off; the (linear) valve dynamics stay on.

        The bench then linearises exactly to ``linear5`` at mid-stroke; pass
        ``valve_dynamics=False`` for ``linear3``.
        """
        return cls(**{**{name: False for name in BENCH_FLAGS}, "valve_dynamics": True, **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-able dict of all fields."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "bench") -> "BenchParameters":
        """Build from a mapping; unknown keys raise ``ValueError`` naming them; text values carry units."""
        from ehservo.core.units import with_units
        from ehservo.model.fields import BENCH_UNITS

        return dataclass_from_dict(cls, with_units(data, BENCH_UNITS, source), source)
