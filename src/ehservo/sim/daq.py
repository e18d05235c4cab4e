"""The data-acquisition path between controller and plant (docs/equations.md §8.6).

On the paper's bench the controller runs on an industrial PC behind a 12-bit
Advantech card: the position reaches it through the sensor (gain ``Kf``, noise)
and the ADC, the command leaves through the DAC, and the computation costs one
sample of delay. ``Daq`` describes that path; every effect is off by default
(the ideal path of a simulation study), each can be switched on independently.

The loop applies, per controller period ``k``::

    y_meas = Q_adc( Kf x_pos(t_k) + noise_rms n_k )          (n_k ~ N(0, 1), seeded)
    u_k    = Q_dac( clip(controller(...), -u0, u0) )
    u applied on [t_k, t_k+1) = u_(k - delay_samples)  (0 before the first command)

``Q`` rounds to the converter step ``2 range / 2**bits`` and clips to
``[-range, range]``; ``bits = 0`` means an ideal converter.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import numpy as np

from ehservo.core.checks import check_nonnegative, check_positive, dataclass_from_dict

__all__ = ["Daq", "MAX_DELAY"]

#: longest computation delay the compiled loop supports [samples]
MAX_DELAY = 16


@dataclass(frozen=True)
class Daq:
    """Sensor, converters and computation delay.

    Parameters
    ----------
    delay_samples : int
        Computation delay in controller periods (0 = the command acts at once).
    noise_rms : float
        Sensor noise at the feedback voltage [V rms]; one 12-bit step on a
        +/-5 V range is 2.44 mV (49 um at 50 V/m).
    adc_bits, dac_bits : int
        Converter resolutions; 0 = ideal (no quantisation).
    adc_range, dac_range : float
        Converter full scale, +/- [V].
    """

    delay_samples: int = 0
    noise_rms: float = 0.0
    adc_bits: int = 0
    adc_range: float = 5.0
    dac_bits: int = 0
    dac_range: float = 10.0

    def __post_init__(self) -> None:
        for name in ("delay_samples", "adc_bits", "dac_bits"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name}: must be an integer (got {value!r})")
            if value < 0:
                raise ValueError(f"{name}: must be >= 0 (got {value!r})")
            object.__setattr__(self, name, int(value))
        if self.delay_samples > MAX_DELAY:
            raise ValueError(f"delay_samples: must be <= {MAX_DELAY} (got {self.delay_samples})")
        for name in ("adc_bits", "dac_bits"):
            if getattr(self, name) > 24:
                raise ValueError(f"{name}: must be <= 24 (got {getattr(self, name)})")
        object.__setattr__(self, "noise_rms", check_nonnegative("noise_rms", self.noise_rms))
        object.__setattr__(self, "adc_range", check_positive("adc_range", self.adc_range))
        object.__setattr__(self, "dac_range", check_positive("dac_range", self.dac_range))

    @property
    def is_ideal(self) -> bool:
        """True when the path changes nothing (no noise, converters or delay)."""
        return self == Daq()

    @classmethod
    def bench(cls) -> "Daq":
        """The paper's bench: 12-bit converters, one-step noise, one sample delay."""
        return cls(delay_samples=1, noise_rms=10.0 / 4096, adc_bits=12, dac_bits=12)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the settings."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "daq") -> "Daq":
        """Build from a mapping; unknown keys raise ``ValueError``."""
        return dataclass_from_dict(cls, data, source)

    def packed(self) -> dict[str, float]:
        """The fields by name, as the loop configuration reads them (``ehservo.sim.loop.LOOP_LAYOUT``)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}
