"""RobotModel and Configuration built from robot files: names, limits, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taskctl.errors import ModelError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import DEFAULT_VELOCITY_LIMIT, RobotModel, load_robot


def test_seed_model_has_the_file_values(zrobot_path: Path) -> None:
    """zrobot: 3 revolute joints, the file's limits, q0 = the θ column, default speeds."""
    robot, rf = load_robot(zrobot_path)
    assert robot.name == "zrobot" and robot.nq == 3
    assert robot.joint_names == ("joint1", "joint2", "joint3")
    assert robot.revolute.tolist() == [True, True, True]
    np.testing.assert_array_equal(robot.lower, [-3.14, -3, -3])
    np.testing.assert_array_equal(robot.upper, [3.14, 3, 3])
    np.testing.assert_array_equal(robot.initial_q, [1.5708, 0, 0])
    np.testing.assert_array_equal(robot.rest_q, robot.initial_q)
    np.testing.assert_array_equal(robot.velocity_limit, [DEFAULT_VELOCITY_LIMIT] * 3)
    assert robot.end_effector_frame == "ee_link" and rf.mode == "sim"


def test_prismatic_joint_is_detected(robots_dir: Path) -> None:
    """Stanford arm: joint 3 is prismatic, q0[2] is its d value."""
    robot, _ = load_robot(robots_dir / "stanford.dh")
    assert robot.revolute.tolist() == [True, True, False, True, True, True]
    assert robot.initial_q[2] == 0.6


def test_toml_velocity_limits_and_rest_q(robots_dir: Path) -> None:
    """Panda (TOML): velocity limits, the named TCP frame and rest_q reach the model."""
    robot, rf = load_robot(robots_dir / "panda.toml")
    np.testing.assert_array_equal(robot.velocity_limit, [2.175] * 4 + [2.61] * 3)
    assert robot.end_effector_frame == "tcp" and rf.convention == "modified"
    assert rf.rest_q is not None
    np.testing.assert_array_equal(robot.rest_q, rf.rest_q)
    assert not np.array_equal(robot.rest_q, robot.initial_q)


def test_a_urdf_file_is_a_robot_like_its_toml(robots_dir: Path) -> None:
    """ur5.urdf given directly builds the model its TOML URDF input builds (joints, limits)."""
    direct, rf = load_robot(robots_dir / "ur5_urdf" / "ur5.urdf")
    via_toml, _ = load_robot(robots_dir / "ur5_urdf.toml")
    assert direct.joint_names == via_toml.joint_names
    np.testing.assert_array_equal(direct.lower, via_toml.lower)
    np.testing.assert_array_equal(direct.upper, via_toml.upper)
    np.testing.assert_array_equal(direct.velocity_limit, via_toml.velocity_limit)
    assert direct.end_effector_frame == rf.end_effector_frame == "ee_link"
    np.testing.assert_array_equal(direct.initial_q, np.zeros(6))


def test_unknown_frame_lists_frames(zrobot_path: Path) -> None:
    """frame_id of a missing frame raises ModelError naming it and listing the frames."""
    robot, _ = load_robot(zrobot_path)
    with pytest.raises(ModelError, match=r"frame 'tool1' is not in the model; frames: .*ee_link"):
        robot.frame_id("tool1")


def test_continuous_joint_is_rejected() -> None:
    """A continuous joint (nq = 2 in Pinocchio) is refused with a clear ModelError."""
    urdf = """<robot name="c"><link name="a"/><link name="b"/>
      <joint name="j" type="continuous"><parent link="a"/><child link="b"/>
      <axis xyz="0 0 1"/></joint></robot>"""
    with pytest.raises(ModelError, match=r"joint 'j' .* is not supported"):
        RobotModel.from_urdf(urdf, end_effector_frame="b", source="c.urdf")


def test_bad_urdf_text_is_a_model_error() -> None:
    """URDF text Pinocchio cannot read raises ModelError naming the source."""
    with pytest.raises(ModelError, match=r"^x\.urdf: cannot build a Pinocchio model"):
        RobotModel.from_urdf("<robot", end_effector_frame="b", source="x.urdf")


def test_configuration_caches_jacobian_per_update(zrobot_path: Path) -> None:
    """The Jacobian is computed once per q and recomputed after update()."""
    robot, _ = load_robot(zrobot_path)
    configuration = Configuration(robot)
    first = configuration.end_effector_jacobian
    assert configuration.end_effector_jacobian is first
    configuration.update(robot.initial_q + 0.1)
    assert not np.allclose(configuration.end_effector_jacobian, first)
