"""Default gains a plant selects for a controller, where the class defaults do not fit it.

The controllers' dataclass defaults are hand-set on the third-order design model
(``docs/smc.md``, ``docs/dsvsc.md``). On the virtual bench the hand-set DSVSC chatters at
full amplitude (its fast law meets the observer's lag, control TV 12,600 V over 3 s), so
the bench selects the DSVSC designed for it: the GWO tuning of ``ehservo/study/data/tuned.toml``
under the DSVSC's constraints (guaranteed ellipsoid holding a 30 mm step, clamp share
<= 0.5 %). The SMC's hand-set defaults keep working on the bench (eps/b = 0.077 V, above the
bench's matched-disturbance bound of 0.024-0.029 V), so the bench selects no SMC entry.

:func:`plant_defaults` is what ``ehservo simulate`` starts from when no gains are given.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, Mapping

__all__ = ["PLANT_DEFAULTS", "plant_defaults"]

#: plant name -> controller name -> default gains (values as in ehservo/study/data/tuned.toml)
PLANT_DEFAULTS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    "bench": MappingProxyType({
        "dsvsc": MappingProxyType({
            "k1": -5.9041287989882045, "k2": -0.0007102084020528602, "k3": -7.938468753731625e-05,
            "l1": 3.530575951535988, "l2": 0.0007038648152353549, "l3": 0.00010787412876594435,
            "Q1": 1.0, "Q2": 0.03714738746928596, "Q3": 1.833599665399164e-07, "q": 0.10492442629443634,
            "mu": 0.0969578492164205, "mu0": 0.055266206599592436, "P": 2.199749272767302,
        }),
    }),
})


def plant_defaults(plant: str, controller: str) -> dict[str, Any]:
    """The default gains ``plant`` selects for ``controller`` (``{}``: the class defaults).

    Examples
    --------
    >>> sorted(plant_defaults("bench", "dsvsc"))[:3]
    ['P', 'Q1', 'Q2']
    >>> plant_defaults("linear3", "dsvsc")
    {}
    """
    return dict(PLANT_DEFAULTS.get(plant, {}).get(controller, {}))
