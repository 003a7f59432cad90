"""Guard.hold: the driver stopped the arm (a stale measurement); the guard follows it."""

from __future__ import annotations

import numpy as np
from test_guard import DT, Clock, armed_guard, offer


def test_hold_zeroes_the_output_disarms_and_counts_once() -> None:
    """While moving: hold → q̇ 0 at once, disarmed, one 'stale' stop however often repeated.

    The old epoch's commands are then only held; a new epoch moves again, from rest.
    """
    clock = Clock()
    guard = armed_guard(clock)
    q = np.zeros(2)
    for _ in range(50):  # ramp up toward 1 rad/s on joint 0
        assert offer(guard, clock, [1.0, 0.0])[0] == "accepted"
        guard.tick(q, clock.now, DT)
        clock.advance(DT)
    assert guard.output[0] > 0.05
    for _ in range(3):
        guard.hold("stale", "driver: stale measurement")
    assert np.array_equal(guard.output, [0.0, 0.0])
    assert not guard.armed
    assert guard.health()["stops"]["stale"] == 1
    assert guard.health()["awaiting"] == "driver: stale measurement"
    assert offer(guard, clock, [1.0, 0.0])[0] == "held"  # same epoch: not armed again
    assert offer(guard, clock, [1.0, 0.0], epoch=2)[0] == "accepted"
    out = guard.tick(q, clock.now, DT)
    assert 0.0 < out[0] <= 10.0 * DT + 1e-12  # from rest, within a_max·dt
