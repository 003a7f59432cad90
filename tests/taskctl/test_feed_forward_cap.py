"""The envelope bounds a goal's feed-forward twist by the end effector's speed caps."""

from __future__ import annotations

import numpy as np
import pytest

from taskctl.link.messages import Goal
from taskctl.serve.envelope import Envelope


@pytest.mark.parametrize(
    ("linear", "angular", "rejected"),
    [
        ([0.5, -0.5, 0.0], [0.0, 0.0, 2.9], None),
        ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], "linear_velocity"),  # the case
        ([0.0, 0.0, -0.61], [0.0, 0.0, 0.0], "linear_velocity"),
        ([0.0, 0.0, 0.0], [3.5, 0.0, 0.0], "angular_velocity"),
    ],
)
def test_a_feed_forward_over_the_speed_caps_is_rejected(
    linear: list[float], angular: list[float], rejected: str | None
) -> None:
    """Any axis over max_ee_linear_speed (0.6 m/s) or max_ee_angular_speed (3 rad/s) rejects."""
    envelope = Envelope(max_ee_linear_speed=0.6, max_ee_angular_speed=3.0)
    assert envelope.checks_goals
    goal = Goal(
        position=np.zeros(3), linear_velocity=np.array(linear), angular_velocity=np.array(angular)
    )
    reason = envelope.check_goal(goal, None)
    if rejected is None:
        assert reason is None
    else:
        assert (
            reason is not None and f"feed-forward {rejected}" in reason and "speed cap" in reason
        )


def test_without_caps_a_feed_forward_is_not_checked() -> None:
    """No speed caps: the twist is not limited by the envelope (and it checks nothing)."""
    goal = Goal(position=np.zeros(3), linear_velocity=np.array([5.0, 0.0, 0.0]))
    assert Envelope().check_goal(goal, None) is None and not Envelope().checks_goals
