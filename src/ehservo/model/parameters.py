"""Physical parameters of the valve-controlled cylinder (docs/equations.md §2).

The defaults are Table 1 of Gao et al. (2023) in SI units, with the table's two
unit typos corrected (``Ap`` is 1e-3 m^2, ``Vt`` is 2e-4 m^3). Derived
quantities (``omega_h``, ``xi_h``, ``Kv``, ``a2``, ``a3``, ``b``) are properties,
so they can never disagree with the primary values.

Examples
--------
>>> p = SystemParameters()
>>> round(p.omega_h, 2), round(p.xi_h, 5), round(p.Kv, 3)
(748.33, 0.01518, 1.158)
>>> SystemParameters(mt=-1.0)
Traceback (most recent call last):
...
ValueError: mt: must be > 0 (got -1.0)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ehservo.core.checks import dataclass_from_dict

__all__ = ["SystemParameters", "PARAMETER_DOC"]

#: name -> (unit, meaning, rule) for every primary parameter; ``rule`` is
#: ``"positive"`` (> 0) or ``"nonnegative"`` (>= 0).
PARAMETER_DOC: dict[str, tuple[str, str, str]] = {
    "Ps": ("Pa", "supply pressure", "positive"),
    "beta_e": ("Pa", "effective bulk modulus", "positive"),
    "stroke": ("m", "half stroke: the piston moves in [-stroke, +stroke]", "positive"),
    "Ap": ("m^2", "effective piston area", "positive"),
    "Vt": ("m^3", "total compressed volume", "positive"),
    "Ctp": ("m^3/(s Pa)", "total leakage coefficient", "nonnegative"),
    "mt": ("kg", "moving mass", "positive"),
    "Bp": ("N s/m", "viscous damping coefficient", "nonnegative"),
    "Kc": ("m^3/(s Pa)", "valve flow-pressure coefficient", "nonnegative"),
    "Ksv": ("m^3/(s A)", "servo valve flow gain (absorbs Kq: Q = Ksv i)", "positive"),
    "omega_sv": ("rad/s", "servo valve natural frequency", "positive"),
    "xi_sv": ("1", "servo valve damping ratio", "positive"),
    "Kf": ("V/m", "displacement sensor gain", "positive"),
    "Ka": ("A/V", "servo amplifier gain", "positive"),
    "u0": ("V", "servo amplifier input limit |u| <= u0", "positive"),
}


@dataclass(frozen=True)
class SystemParameters:
    """Parameters of servo amplifier, servo valve, cylinder and sensor (SI).

    Every field is validated on construction: it must be finite, and positive
    (or non-negative, for leakage and damping terms) as ``PARAMETER_DOC``
    states; a violation raises ``ValueError`` naming the field and the rule.

    Parameters
    ----------
    Ps : float
        Supply pressure [Pa].
    beta_e : float
        Effective bulk modulus [Pa].
    stroke : float
        Half stroke [m]; the piston moves in ``[-stroke, stroke]``.
    Ap : float
        Effective piston area [m^2] (Table 1 prints "mm^2": a unit typo).
    Vt : float
        Total compressed volume [m^3] (Table 1 prints "mm^3": a unit typo).
    Ctp : float
        Total leakage coefficient [m^3/(s Pa)].
    mt : float
        Moving mass [kg].
    Bp : float
        Viscous damping [N s/m].
    Kc : float
        Flow-pressure coefficient of the valve [m^3/(s Pa)].
    Ksv : float
        Servo valve flow gain [m^3/(s A)], flow per ampere at no load.
    omega_sv, xi_sv : float
        Natural frequency [rad/s] and damping ratio of the servo valve.
    Kf : float
        Displacement sensor gain [V/m].
    Ka : float
        Servo amplifier gain [A/V].
    u0 : float
        Controller output (amplifier input) limit [V].
    """

    Ps: float = 5.0e6
    beta_e: float = 7.0e8
    stroke: float = 0.1
    Ap: float = 1.0e-3
    Vt: float = 2.0e-4
    Ctp: float = 5.0e-18
    mt: float = 25.0
    Bp: float = 400.0
    Kc: float = 4.8e-13
    Ksv: float = 0.00579
    omega_sv: float = 628.0
    xi_sv: float = 0.5
    Kf: float = 50.0
    Ka: float = 0.004
    u0: float = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"{f.name}: must be a real number (got {value!r})")
            value = float(value)
            object.__setattr__(self, f.name, value)
            if not math.isfinite(value):
                raise ValueError(f"{f.name}: must be finite (got {value!r})")
            rule = PARAMETER_DOC[f.name][2]
            if rule == "positive" and not value > 0:
                raise ValueError(f"{f.name}: must be > 0 (got {value!r})")
            if rule == "nonnegative" and not value >= 0:
                raise ValueError(f"{f.name}: must be >= 0 (got {value!r})")

    # ----------------------------------------------------------- derived (docs/equations.md §2)
    @property
    def Kce(self) -> float:
        """Total flow-pressure coefficient ``Kc + Ctp`` [m^3/(s Pa)]."""
        return self.Kc + self.Ctp

    @property
    def omega_h(self) -> float:
        """Hydraulic natural frequency ``sqrt(4 beta_e Ap^2 / (mt Vt))`` [rad/s]."""
        return math.sqrt(4.0 * self.beta_e * self.Ap**2 / (self.mt * self.Vt))

    @property
    def xi_h(self) -> float:
        """Hydraulic damping ratio (docs/equations.md §2) [-]."""
        return (self.Kce / self.Ap) * math.sqrt(self.beta_e * self.mt / self.Vt) + (
            self.Bp / (4.0 * self.Ap)
        ) * math.sqrt(self.Vt / (self.beta_e * self.mt))

    @property
    def Kv(self) -> float:
        """Open-loop velocity gain ``Ka Ksv Kf / Ap`` [1/s]."""
        return self.Ka * self.Ksv * self.Kf / self.Ap

    @property
    def a2(self) -> float:
        """``omega_h^2`` [1/s^2], the coefficient of y' in y''' (docs/equations.md §3.2)."""
        return self.omega_h**2

    @property
    def a3(self) -> float:
        """``2 xi_h omega_h`` [1/s], the coefficient of y'' in y''' (docs/equations.md §3.2)."""
        return 2.0 * self.xi_h * self.omega_h

    @property
    def b(self) -> float:
        """Input gain ``Kv omega_h^2`` [V/(V s^3)] of ``y''' = -a2 y' - a3 y'' + b u``."""
        return self.Kv * self.omega_h**2

    def derived(self) -> dict[str, float]:
        """The derived quantities of docs/equations.md §2 as a dict."""
        return {
            name: getattr(self, name) for name in ("Kce", "omega_h", "xi_h", "Kv", "a2", "a3", "b")
        }

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, float]:
        """Primary parameters as a plain dict (SI)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "parameters") -> "SystemParameters":
        """Build from a mapping; unknown keys raise ``ValueError`` naming them.

        Missing keys keep their Table 1 defaults. A number is SI; a text value
        carries its unit (``"30kg"``, ``"5MPa"``: ``ehservo.core.units.with_units``).
        """
        from ehservo.core.units import with_units

        units = {name: doc[0] for name, doc in PARAMETER_DOC.items()}
        return dataclass_from_dict(cls, with_units(data, units, source), source, noun="parameter(s)")

    def replace(self, **changes: float) -> "SystemParameters":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_toml(self, path: str | Path) -> None:
        """Write the parameters as a ``[plant]`` table of a TOML file."""
        import tomli_w

        Path(path).write_text(tomli_w.dumps({"plant": self.to_dict()}), encoding="utf-8")

    @classmethod
    def from_toml(cls, path: str | Path) -> "SystemParameters":
        """Read the ``[plant]`` table of a TOML file (other tables are ignored).

        Raises
        ------
        ValueError
            If the file is not valid TOML or holds unknown or invalid parameters.
        """
        from ehservo.core.toml import read_toml, table

        path = Path(path)
        return cls.from_dict(table(read_toml(path), "plant", path) or {}, source=f"{path} [plant]")
