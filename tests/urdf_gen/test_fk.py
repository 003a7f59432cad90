"""Pinocchio kinematics on the emitted URDF equal independent DH products, for every robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from _dh_reference import Rx, Ry, Rz, dh_frames, origin
from numpy.typing import NDArray

from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
ROBOT_FILES = sorted([*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")])
DH_FILES = [p for p in ROBOT_FILES if p.name != "ur5_urdf.toml"]
N_CONFIGURATIONS = 120
TOL = 1e-9


def _random_q(robot: RobotModel, rng: np.random.Generator) -> FloatArray:
    return rng.uniform(robot.lower, robot.upper)


def test_robot_files_are_found() -> None:
    """The glob sees the seed, at least six DH arms and the URDF-input robot."""
    names = {p.name for p in ROBOT_FILES}
    assert "zrobot.dh" in names and "ur5_urdf.toml" in names
    assert len(DH_FILES) >= 7


@pytest.mark.parametrize("path", DH_FILES, ids=lambda p: p.name)
def test_fk_matches_dh_product(path: Path) -> None:
    """At 120 random in-limit q, every link{i} and the end effector equal the DH product."""
    robot, rf = load_robot(path)
    configuration = Configuration(robot)
    link_ids = [robot.frame_id(f"link{i}") for i in range(1, rf.n_joints + 1)]
    rng = np.random.default_rng(20261213)
    for _ in range(N_CONFIGURATIONS):
        q = _random_q(robot, rng)
        configuration.update(q)
        frames, ee = dh_frames(rf, list(q))
        for i, (frame_id, expected) in enumerate(zip(link_ids, frames, strict=True), start=1):
            actual = configuration.transform(frame_id).homogeneous
            np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL, err_msg=f"link{i}")
        actual = configuration.end_effector_transform.homogeneous
        np.testing.assert_allclose(actual, ee, rtol=0, atol=TOL, err_msg=rf.end_effector_frame)


def test_base_link_is_dh_frame_zero() -> None:
    """Without a base transform, base_link is the root: identity at every q."""
    robot, _ = load_robot(ROBOTS / "puma560.dh")
    configuration = Configuration(robot, _random_q(robot, np.random.default_rng(1)))
    T = configuration.transform(robot.frame_id("base_link")).homogeneous
    np.testing.assert_allclose(T, np.eye(4), atol=0)


# The UR5 URDF's joint origins and axes, copied from ur_description by hand (not parsed).
_UR5_JOINTS: list[tuple[tuple[float, float, float], tuple[float, float, float], str]] = [
    ((0.0, 0.0, 0.089159), (0.0, 0.0, 0.0), "z"),
    ((0.0, 0.13585, 0.0), (0.0, np.pi / 2, 0.0), "y"),
    ((0.0, -0.1197, 0.425), (0.0, 0.0, 0.0), "y"),
    ((0.0, 0.0, 0.39225), (0.0, np.pi / 2, 0.0), "y"),
    ((0.0, 0.093, 0.0), (0.0, 0.0, 0.0), "z"),
    ((0.0, 0.0, 0.09465), (0.0, 0.0, 0.0), "y"),
]
_UR5_TOOL0 = origin((0.0, 0.0823, 0.0), (-np.pi / 2, 0.0, 0.0))
_AXIS = {"x": Rx, "y": Ry, "z": Rz}


def _ur5_urdf_frames(q: FloatArray) -> tuple[list[FloatArray], FloatArray]:
    T = np.eye(4)
    frames = []
    for (xyz, rpy, axis), qi in zip(_UR5_JOINTS, q, strict=True):
        T = T @ origin(xyz, rpy) @ _AXIS[axis](float(qi))
        frames.append(T)
    return frames, T @ _UR5_TOOL0


def test_urdf_input_fk_matches_joint_origin_product() -> None:
    """For the UR5 URDF input, every link and tool0 equal the product of its joint origins."""
    robot, _ = load_robot(ROBOTS / "ur5_urdf.toml")
    links = ["shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link"]
    links += ["wrist_2_link", "wrist_3_link"]
    ids = [robot.frame_id(name) for name in links]
    configuration = Configuration(robot)
    rng = np.random.default_rng(7)
    for _ in range(N_CONFIGURATIONS):
        q = _random_q(robot, rng)
        configuration.update(q)
        frames, tool0 = _ur5_urdf_frames(q)
        for name, frame_id, expected in zip(links, ids, frames, strict=True):
            actual = configuration.transform(frame_id).homogeneous
            np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL, err_msg=name)
        actual = configuration.end_effector_transform.homogeneous
        np.testing.assert_allclose(actual, tool0, rtol=0, atol=TOL)


def test_ur5_urdf_and_ur5_dh_agree_up_to_base_rotation() -> None:
    """UR5 from its URDF and from its DH table: tool0 = Rz(π)·(DH end effector), same q."""
    urdf_robot, _ = load_robot(ROBOTS / "ur5_urdf.toml")
    dh_robot, _ = load_robot(ROBOTS / "ur5.dh")
    a, b = Configuration(urdf_robot), Configuration(dh_robot)
    base_link_to_dh0 = Rz(np.pi)  # ur_description's `base` frame is Rz(-π) from base_link
    rng = np.random.default_rng(3)
    for _ in range(N_CONFIGURATIONS):
        q = _random_q(dh_robot, rng)
        a.update(q)
        b.update(q)
        expected = base_link_to_dh0 @ b.end_effector_transform.homogeneous
        actual = a.end_effector_transform.homogeneous
        np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL)


def _frames_to_check(robot: RobotModel, rf: RobotFile) -> list[int]:
    ids = [robot.end_effector_id]
    if rf.urdf is None:
        ids += [robot.frame_id(f"link{i}") for i in range(1, rf.n_joints + 1)]
    return ids


@pytest.mark.parametrize("path", ROBOT_FILES, ids=lambda p: p.name)
def test_frame_jacobians_match_finite_differences(path: Path) -> None:
    """J = [dp/dq; ω/q̇] (world axes) equals central differences of the pose, h = 1e-6."""
    robot, rf = load_robot(path)
    ids = _frames_to_check(robot, rf)
    configuration = Configuration(robot)
    probe = Configuration(robot)
    rng = np.random.default_rng(11)
    h = 1e-6
    for _ in range(10):
        q = _random_q(robot, rng)
        configuration.update(q)
        for frame_id in ids:
            J = configuration.jacobian(frame_id)
            assert J.shape == (6, robot.nq)
            for i in range(robot.nq):
                step = np.zeros(robot.nq)
                step[i] = h
                probe.update(q + step)
                p_plus, R_plus = probe.position(frame_id), probe.rotation(frame_id)
                probe.update(q - step)
                p_minus, R_minus = probe.position(frame_id), probe.rotation(frame_id)
                linear = (p_plus - p_minus) / (2 * h)
                angular = pin.log3(R_plus @ R_minus.T) / (2 * h)
                np.testing.assert_allclose(J[:3, i], linear, rtol=0, atol=1e-7)
                np.testing.assert_allclose(J[3:, i], angular, rtol=0, atol=1e-7)


@pytest.mark.parametrize("path", ROBOT_FILES, ids=lambda p: p.name)
def test_initial_configuration_is_inside_limits_and_regular(path: Path) -> None:
    """q0 is 10% or more inside each limit range; 6+ DOF arms are far from singular there."""
    robot, _ = load_robot(path)
    span = robot.upper - robot.lower
    margin = np.minimum(robot.initial_q - robot.lower, robot.upper - robot.initial_q)
    assert np.all(margin >= 0.1 * span)
    J = Configuration(robot).end_effector_jacobian
    if robot.nq >= 6:
        assert np.linalg.svd(J, compute_uv=False)[5] > 0.05
    elif path.name != "zrobot.dh":  # the seed's joints 1 and 2 are coaxial: rank 2 everywhere
        assert np.linalg.matrix_rank(J[:3], tol=1e-3) == 3
