"""The position set point of position-interface drivers (taskctl.robot.setpoint)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _arms import iiwa

from taskctl.robot.setpoint import LEAD_S, PositionSetpoint

DT = 0.002


def test_target_integrates_the_velocity_while_the_measurement_lags() -> None:
    """Against a q that does not move, k ticks of q̇ give q0 + k·q̇·dt, then stop at the lead."""
    robot = iiwa()
    q0 = robot.initial_q.copy()
    qdot = np.array([0.5, -0.3, 0.2, 0.1, -0.4, 0.25, 0.05])
    setpoint = PositionSetpoint(robot)
    for k in range(1, 21):
        target = setpoint.advance(q0, qdot, DT)
        expected = q0.copy()
        for _ in range(k):  # a sum, not k·q̇·dt, so the check is not the formula itself
            expected += qdot * DT
        assert np.allclose(target, expected, atol=1e-12), k
    lead = robot.velocity_limit * LEAD_S
    for _ in range(1000):
        target = setpoint.advance(q0, qdot, DT)
    travel = 1020 * np.abs(qdot) * DT  # 20 + 1000 ticks
    assert np.allclose(np.abs(target - q0), np.minimum(lead, travel))
    assert np.all(np.abs(target - q0) <= lead + 1e-12)


def test_an_arm_that_reports_every_fifth_tick_moves_at_the_commanded_speed() -> None:
    """A 100 Hz /joint_states against a 500 Hz loop: the arm still moves q̇·T in T.

    The arm applies the latest target at every fifth tick and reports it; the rule
    `q_measured + q̇·dt` would move it one fifth as far.
    """
    robot = iiwa()
    q_arm = robot.initial_q.copy()
    qdot = np.full(robot.nq, 0.2)
    setpoint = PositionSetpoint(robot)
    naive = robot.initial_q.copy()
    target = q_arm
    for tick in range(1, 501):  # 1 s
        target = setpoint.advance(q_arm, qdot, DT)
        naive_target = naive + qdot * DT
        if tick % 5 == 0:
            q_arm = target.copy()
            naive = naive_target
    assert np.allclose(q_arm - robot.initial_q, qdot * 1.0, atol=1e-9)
    assert np.allclose(naive - robot.initial_q, qdot * 0.2, atol=1e-9)


def test_limits_reset_and_the_short_way_round() -> None:
    """The target stays in the limits, restarts at q after reset(), follows a wrapped angle.

    A measured angle wrapped by 2π is followed the short way round, not by a 2π jump.
    """
    robot = iiwa()
    upper = robot.upper
    setpoint = PositionSetpoint(robot)
    q = upper - 0.001
    target = setpoint.advance(q, np.full(robot.nq, 2.0), DT)
    assert np.all(target <= upper) and np.allclose(target, upper)
    setpoint.reset()
    assert setpoint.target is None
    q_other = robot.initial_q
    assert np.allclose(setpoint.advance(q_other, np.zeros(robot.nq), DT), q_other)

    setpoint.reset()
    q = robot.initial_q.copy()
    q[0] = math.pi - 0.001  # outside the ±170° limits: the target may not go further out
    target = setpoint.advance(q, np.zeros(robot.nq), DT)
    assert target[0] == pytest.approx(q[0])
    q_wrapped = q.copy()
    q_wrapped[0] = q[0] - 2.0 * math.pi  # the same angle, reported wrapped
    target = setpoint.advance(q_wrapped, np.zeros(robot.nq), DT)
    assert target[0] == pytest.approx(q_wrapped[0])  # not a 2π jump back


def test_lead_must_be_positive() -> None:
    """A non-positive or non-finite lead is refused."""
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="lead must be a positive number"):
            PositionSetpoint(iiwa(), bad)
