"""Mutation-testing gaps of ``identify/envelope.py`` (issue 25): ``measure`` on fake records,
plants and simulations, so that each rule of the loop is seen alone."""

from __future__ import annotations

import numpy as np


class _Record:
    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)


class _Plant:
    def __init__(self, names):
        self.state_names = names


def test_measure_takes_every_records_peak_and_simulates_only_the_plants_states(monkeypatch):
    """identify.envelope.measure: the command peak over all records (also without states to
    simulate), the states asked for are the plant's own among the envelope's (never the command
    ``u``, even for a plant naming a state so), and a record whose simulation failed is skipped,
    not the end of the records."""
    import ehservo.identify.experiment as experiment_mod
    from ehservo.identify.envelope import measure

    records = [_Record([0.5, -1.0]), _Record([2.5, 0.1]), _Record([-0.2, 0.3])]
    env = measure(_Plant(()), None, records)  # nothing to simulate: the command alone
    assert env.to_dict() == {"command": 2.5, "spool_position": 0.0, "spool_speed": 0.0, "piston_speed": 0.0}

    asked = []
    outputs = iter([({"x_vel": np.array([[9.0, -9.0]])}, np.array([True])),  # failed: skipped
                    ({"x_vel": np.array([[0.1, -0.4]])}, np.array([False])),
                    ({"x_vel": np.array([[0.3, 0.2]])}, np.array([False]))])

    def fake(experiment, data, plants, channels, *, noisy, rng):
        asked.append(list(channels))
        assert noisy is True and rng == 0
        return next(outputs)

    monkeypatch.setattr(experiment_mod, "simulate_experiment", fake)
    env = measure(_Plant(("x_pos", "x_vel", "u", "P1")), None, records)
    assert asked == [["x_vel"]] * 3
    assert env.to_dict() == {"command": 2.5, "spool_position": 0.0, "spool_speed": 0.0, "piston_speed": 0.4}
