"""Joint-target, joint-centring and relative-position tasks: Jacobians by finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taskctl.control.tasks import (
    JointCentringTask,
    JointTargetTask,
    RelativePositionTask,
    Task,
)
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


@pytest.fixture
def iiwa() -> RobotModel:
    return load_robot(ROBOTS / "iiwa14.toml")[0]


def _check_jacobian(task: Task, robot: RobotModel, rng: np.random.Generator) -> None:
    """J(q) = −de/dq by central differences at 10 random in-limit q."""
    cfg = Configuration(robot)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(robot.lower, robot.upper)
        cfg.update(q)
        J = task.compute_jacobian(cfg).copy()
        columns = []
        for e in np.eye(robot.nq):
            cfg.update(q + h * e)
            plus = task.compute_error(cfg)
            cfg.update(q - h * e)
            minus = task.compute_error(cfg)
            columns.append(-(plus - minus) / (2 * h))
        np.testing.assert_allclose(J, np.array(columns).T, atol=1e-7)


def test_joint_target_jacobian_and_error(iiwa: RobotModel) -> None:
    """Joint targets: error on the named joints only, identity rows, FD-checked."""
    task = JointTargetTask(iiwa, ["a2", "a4"], [0.3, -0.5])
    cfg = Configuration(iiwa, np.zeros(iiwa.nq))
    np.testing.assert_allclose(task.compute_error(cfg), [0.3, -0.5])
    _check_jacobian(task, iiwa, np.random.default_rng(1))


def test_joint_target_rejects_bad_joints_and_targets(iiwa: RobotModel) -> None:
    """Unknown joints, repeated joints and out-of-limit targets are refused with a reason."""
    with pytest.raises(TaskDefinitionError, match="joint 'nope' is not in the robot"):
        JointTargetTask(iiwa, ["nope"], [0.0])
    with pytest.raises(TaskDefinitionError, match="given twice"):
        JointTargetTask(iiwa, ["a1", "a1"], [0.0, 0.0])
    with pytest.raises(TaskDefinitionError, match="above limits"):
        JointTargetTask(iiwa, ["a2"], [3.0])


def test_joint_centring_jacobian_and_zero_at_mid_range(iiwa: RobotModel) -> None:
    """Centring: zero error at mid-range, ±1 at the limits, FD-checked Jacobian."""
    task = JointCentringTask(iiwa)
    mid = (iiwa.lower + iiwa.upper) / 2
    assert np.allclose(task.compute_error(Configuration(iiwa, mid)), 0.0)
    assert np.allclose(task.compute_error(Configuration(iiwa, iiwa.upper)), -1.0)
    _check_jacobian(task, iiwa, np.random.default_rng(2))


def test_relative_position_jacobian(iiwa: RobotModel) -> None:
    """The flange's position in link3 coordinates: FD-checked Jacobian, hand-checked value."""
    task = RelativePositionTask("flange", "link3")
    task.set_target(np.array([0.1, 0.0, 0.2]))
    _check_jacobian(task, iiwa, np.random.default_rng(3))
    cfg = Configuration(iiwa, iiwa.initial_q)
    R = cfg.rotation(iiwa.frame_id("link3"))
    d = cfg.position(iiwa.frame_id("flange")) - cfg.position(iiwa.frame_id("link3"))
    np.testing.assert_allclose(task.position(cfg), R.T @ d, atol=1e-12)
