"""Unit, meaning and valid range of every parameter-file field: ``[plant]`` (Table 1) and ``[bench]``.

One table for the readers (a text value carries its unit, ``mt = "30kg"``:
``ehservo.core.units.with_units``) and for ``ehservo params``, which prints a
commented template of every field from it.
"""

from __future__ import annotations

from dataclasses import dataclass

from ehservo.model.parameters import PARAMETER_DOC

__all__ = ["FieldDoc", "PLANT_FIELDS", "BENCH_FIELDS", "PLANT_UNITS", "BENCH_UNITS"]

_RULES = {"positive": "> 0", "nonnegative": ">= 0"}


@dataclass(frozen=True)
class FieldDoc:
    """A field: SI unit (``"1"``: dimensionless, ``"bool"``: a flag), meaning, valid range."""

    unit: str
    meaning: str
    valid: str


#: Table 1's fields (``SystemParameters``)
PLANT_FIELDS: dict[str, FieldDoc] = {name: FieldDoc(unit, meaning, _RULES[rule])
                                     for name, (unit, meaning, rule) in PARAMETER_DOC.items()}

#: the bench's fields (``BenchParameters``; rules as its ``__post_init__`` checks them)
BENCH_FIELDS: dict[str, FieldDoc] = {
    "amplifier_limit": FieldDoc("bool", "servo amplifier output limited to +/-rated_current", "true or false"),
    "valve_dynamics": FieldDoc("bool", "second-order spool (omega_sv, xi_sv); off: proportional valve",
                               "true or false"),
    "spool_limit": FieldDoc("bool", "mechanical spool stops at +/-spool_max", "true or false"),
    "orifice": FieldDoc("bool", "four-orifice square-root flow; off: Q = Ksv i", "true or false"),
    "leakage": FieldDoc("bool", "internal and external leakage", "true or false"),
    "friction": FieldDoc("bool", "Coulomb and Stribeck friction (viscous Bp always acts)", "true or false"),
    "end_stops": FieldDoc("bool", "inelastic end stops at +/-stroke", "true or false"),
    "pressure_limits": FieldDoc("bool", "chamber pressures kept in [0, Ps]", "true or false"),
    "rated_current": FieldDoc("A", "rated valve current", "> 0"),
    "spool_max": FieldDoc("1", "spool travel at the stops, a multiple of the rated opening", "> 0"),
    "dead_volume": FieldDoc("m^3", "dead volume of chamber 1 (chamber 2: times dead_volume_ratio)", "> 0"),
    "transition_pressure": FieldDoc("Pa", "pressure drop below which the orifice flow is laminar", "> 0"),
    "external_leakage_fraction": FieldDoc("1", "share of Ctp that is external leakage", "0 .. 1"),
    "coulomb_force": FieldDoc("N", "Coulomb friction Fc", ">= 0"),
    "static_force": FieldDoc("N", "break-away friction Fs", ">= coulomb_force"),
    "stribeck_velocity": FieldDoc("m/s", "Stribeck velocity", "> 0"),
    "smoothing_velocity": FieldDoc("m/s", "velocity of the tanh smoothing sgn(v) in the friction", "> 0"),
    "spool_lap": FieldDoc("1", "signed lap of the metering edges, fraction of the rated opening "
                               "(> 0 overlap / dead band, < 0 underlap)", "-1 < x < 1"),
    "friction_asymmetry": FieldDoc("1", "retraction / extension ratio of Coulomb and break-away force", "> 0"),
    "air_fraction": FieldDoc("1", "entrained air volume fraction at atmospheric pressure", "0 <= x < 0.5"),
    "polytropic_index": FieldDoc("1", "polytropic index of the entrained air (1 isothermal, 1.4 adiabatic)",
                                 "1 .. 1.4"),
    "atmospheric_pressure": FieldDoc("Pa", "absolute pressure of tank / gauge zero (air law)", "> 0"),
    "dead_volume_ratio": FieldDoc("1", "dead volume of chamber 2 over that of chamber 1", "> 0"),
    "supply_drop": FieldDoc("Pa", "static supply-pressure drop at the rated flow", ">= 0"),
    "supply_time_constant": FieldDoc("s", "time constant of the supply-pressure lag", "> 0"),
    "spool_rate_limit": FieldDoc("1/s", "largest spool speed in rated openings per second (0: no limit)", ">= 0"),
}

#: field -> SI unit, for ``ehservo.core.units.with_units``
PLANT_UNITS: dict[str, str] = {name: doc.unit for name, doc in PLANT_FIELDS.items()}
BENCH_UNITS: dict[str, str] = {name: doc.unit for name, doc in BENCH_FIELDS.items() if doc.unit != "bool"}
