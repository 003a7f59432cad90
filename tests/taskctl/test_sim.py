"""SimulatedRobot: integration, saturation and angle wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _arms import UR5_DH, iiwa, make_arm

from taskctl.errors import TaskDefinitionError
from taskctl.robot.sim import SimulatedRobot


def test_step_integrates_and_saturates_at_limits() -> None:
    """Each step integrates q + q̇·dt and clips to [lower, upper]."""
    robot = iiwa()
    sim = SimulatedRobot(robot)
    q0 = sim.q
    qdot = np.full(robot.nq, 0.5)
    np.testing.assert_allclose(sim.step(qdot, 0.1), q0 + 0.05)
    for _ in range(200):
        q = sim.step(np.full(robot.nq, 3.0), 0.1)
    np.testing.assert_allclose(q, robot.upper)
    assert sim.within_limits()


def test_joint_with_more_than_a_turn_wraps_into_minus_pi_pi() -> None:
    """A ±2π joint wraps to [−π, π]; a joint limited to ±π saturates and never wraps."""
    limits = [(-2 * math.pi, 2 * math.pi)] + [(-math.pi, math.pi)] * 5
    robot = make_arm("wrap", UR5_DH, limits, [3.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    sim = SimulatedRobot(robot)
    q = sim.step(np.array([1.0, 1.0, 0, 0, 0, 0]), 0.5)
    assert q[0] == pytest.approx(3.5 - 2 * math.pi)
    assert q[1] == pytest.approx(math.pi)
    assert sim.wrapped.tolist() == [True, False, False, False, False, False]


def test_wrap_window_shifts_to_fit_asymmetric_limits() -> None:
    """Limits [0, 7] wrap into [0, 2π] (the window nearest to [−π, π] inside the limits)."""
    limits = [(0.0, 7.0)] + [(-math.pi, math.pi)] * 5
    robot = make_arm("wrap2", UR5_DH, limits, [6.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    sim = SimulatedRobot(robot)
    q = sim.step(np.array([1.0, 0, 0, 0, 0, 0]), 0.5)
    assert q[0] == pytest.approx(6.5 - 2 * math.pi)
    assert 0.0 <= q[0] <= 2 * math.pi


def test_non_finite_qdot_holds_and_bad_dt_raises() -> None:
    """A NaN q̇ leaves q unchanged; dt <= 0 raises TaskDefinitionError."""
    sim = SimulatedRobot(iiwa())
    q0 = sim.q
    np.testing.assert_array_equal(sim.step(np.full(7, np.nan), 0.01), q0)
    with pytest.raises(TaskDefinitionError, match="dt must be a positive"):
        sim.step(np.zeros(7), 0.0)
