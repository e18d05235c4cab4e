"""The envelope an identification's records exercised (``ehservo.sim.envelope``: the table,
the quantities and the check of a run against it; docs/identify.md, "Envelope")."""

from __future__ import annotations

from typing import Sequence

from ehservo.sim.envelope import QUANTITIES, Envelope, peak

__all__ = ["measure"]


def measure(plant, experiment, records: Sequence) -> Envelope:
    """The envelope of ``records`` (``identify.data.Dataset``) for the identified ``plant``.

    The command is the records' measured ``u``; the spool and piston quantities are the
    identified model's states simulated through ``experiment`` with the rig's DAQ and its
    sensor noise (noise seed 0): the noise moves the spool too, as it did on the rig.
    A plant without a state contributes 0 for it (a linear model has no spool speed
    state: ``spool_speed`` 0 means "not exercised").
    """
    from ehservo.identify.experiment import simulate_experiment

    names = getattr(plant, "state_names", ())
    states = [key for _n, (_u, _w, key) in QUANTITIES.items() if key != "u" and key in names]
    peaks = dict.fromkeys(QUANTITIES, 0.0)
    for data in records:
        peaks["command"] = max(peaks["command"], peak(data.u))
        if not states:
            continue
        out, failed = simulate_experiment(experiment, data, [plant], states, noisy=True, rng=0)
        if failed[0]:
            continue
        for name, (_u, _w, key) in QUANTITIES.items():
            if key in out:
                peaks[name] = max(peaks[name], peak(out[key][0]))
    return Envelope(**peaks)
