"""State sources for the controllers: where ``[y, y', y'']`` comes from.

The SMC and the DSVSC need the output and its first two derivatives. In a
simulation study the plant's true state can be used (``FullState``); on the
bench only the position is measured and the derivatives must be estimated
(paper section 3.3, docs/equations.md §8.7).

Every estimator has two compiled calls per controller period::

    update(ep, es, y_meas, ts, xh)   # before the controller: write [y, y', y''] to xh
    predict(ep, es, u, ts)           # after it: account for the applied command u

``FiniteDifference`` is the simple fallback: backward differences of the
measured voltage. It amplifies noise and quantisation by 1/ts per derivative
and lags by ts/2 per order, so it is only for noise-free studies.

``Observer`` is a steady-state Kalman filter on the nominal linear model
(third order by default, or fifth order with the valve), designed with
``control.dlqe``; it uses the applied command. ``Levant`` is Levant's robust
exact differentiator of second order, model-free. On the virtual bench
(``ehservo.model.bench``) the default is ``Observer()``; docs/bench.md compares
them.
"""

from __future__ import annotations

from typing import Any, Mapping

from ehservo.sim.estimators.base import Estimator
from ehservo.sim.estimators.fd import FiniteDifference, fd_update
from ehservo.sim.estimators.full import FullState
from ehservo.sim.estimators.levant import Levant, levant_update
from ehservo.sim.estimators.observer import Observer, observer_predict, observer_update

__all__ = [
    "Estimator",
    "FullState",
    "FiniteDifference",
    "Observer",
    "Levant",
    "ESTIMATOR_CLASSES",
    "ESTIMATORS",
    "make_estimator",
    "fd_update",
    "observer_update",
    "observer_predict",
    "levant_update",
]

#: every state source the loop can use; the index is the dispatch code (append, never reorder).
#: ``FullState`` must stay first: the loop reads the true state for code 0.
ESTIMATOR_CLASSES: tuple[type[Estimator], ...] = (FullState, FiniteDifference, Observer, Levant)

#: estimator name -> class
ESTIMATORS: dict[str, type[Estimator]] = {cls.name: cls for cls in ESTIMATOR_CLASSES}


def make_estimator(name: str, options: Mapping[str, Any] | None = None) -> Estimator:
    """Build an estimator by name (``"full"``, ``"fd"``, ...)."""
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise ValueError(
            f"estimator: unknown estimator {name!r}; known: {', '.join(sorted(ESTIMATORS))}"
        ) from None
    options = dict(options or {})
    from dataclasses import fields, is_dataclass

    known = [f.name for f in fields(cls) if f.init] if is_dataclass(cls) else None
    unknown = sorted(set(options) - set(known)) if known is not None else []
    if unknown:
        raise ValueError(f"estimator {name}: unknown option(s) {', '.join(map(repr, unknown))}; "
                         f"known: {', '.join(known) or 'none'}")
    return cls(**options)
