"""Tasks: errors and Jacobians against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from _arms import IIWA_DH, UR5_DH, dh_forward, iiwa, ur5
from numpy.typing import NDArray

from taskctl.control.tasks import AlignmentTask, PositionTask, PostureTask, TargetNotSet
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel
from taskctl.model.rotations import quat_xyzw_to_matrix

FloatArray = NDArray[np.float64]
H = 1e-6


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(params=["ur5", "iiwa"])
def arm(request: pytest.FixtureRequest) -> tuple[RobotModel, list[tuple[float, float, float]]]:
    return (ur5(), UR5_DH) if request.param == "ur5" else (iiwa(), IIWA_DH)


def _random_q(robot: RobotModel, rng: np.random.Generator) -> FloatArray:
    return rng.uniform(0.8 * robot.lower, 0.8 * robot.upper)


def _skew(w: FloatArray) -> FloatArray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _axis_angle(R: FloatArray) -> FloatArray:
    """Axis·angle of R, independent of pinocchio: skew part and atan2, or the quaternion near π."""
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s, c = float(np.linalg.norm(v)), (float(np.trace(R)) - 1.0) / 2.0
    if c > -0.5:
        return np.zeros(3) if s == 0.0 else v / s * math.atan2(s, c)
    return _axis_angle_from_quaternion(R)


def _axis_angle_from_quaternion(R: FloatArray) -> FloatArray:
    """Axis·angle of R via its quaternion (well conditioned for large angles)."""
    tr = float(np.trace(R))
    w = math.sqrt(max(0.0, 1.0 + tr)) / 2.0
    x = math.copysign(
        math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2]
    )
    y = math.copysign(
        math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0]
    )
    z = math.copysign(
        math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1]
    )
    v = np.array([x, y, z])
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.zeros(3)
    out: FloatArray = v / s * 2.0 * math.atan2(s, w)
    return out


def test_urdf_forward_kinematics_matches_dh_product(
    arm: tuple[RobotModel, list[tuple[float, float, float]]], rng: np.random.Generator
) -> None:
    """The test arm's end-effector pose equals the hand-written DH product at random q."""
    robot, dh = arm
    cfg = Configuration(robot)
    for _ in range(10):
        q = _random_q(robot, rng)
        cfg.update(q)
        np.testing.assert_allclose(
            cfg.end_effector_transform.homogeneous, dh_forward(dh, q), atol=1e-12
        )


def test_position_jacobian_matches_finite_differences(
    arm: tuple[RobotModel, list[tuple[float, float, float]]], rng: np.random.Generator
) -> None:
    """(η(q + h·e_i) − η(q)) / h equals −J[:, i] at 10 random configurations."""
    robot, _ = arm
    task = PositionTask("ee_link")
    task.set_target(np.array([0.3, -0.2, 0.5]))
    cfg, cfg_h = Configuration(robot), Configuration(robot)
    for _ in range(10):
        q = _random_q(robot, rng)
        cfg.update(q)
        e0, J = task.compute_error(cfg), task.compute_jacobian(cfg)
        for i in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[i] = H
            cfg_h.update(q + dq)
            fd = (task.compute_error(cfg_h) - e0) / H
            np.testing.assert_allclose(fd, -J[:, i], atol=1e-5)


def test_alignment_jacobian_is_the_angular_velocity_jacobian(
    arm: tuple[RobotModel, list[tuple[float, float, float]]], rng: np.random.Generator
) -> None:
    """log(R(q + h·e_i) R(q)ᵀ) / h (independent log) equals the alignment Jacobian's column i."""
    robot, _ = arm
    task = AlignmentTask("ee_link")
    cfg, cfg_h = Configuration(robot), Configuration(robot)
    fid = robot.frame_id("ee_link")
    for _ in range(10):
        q = _random_q(robot, rng)
        cfg.update(q)
        J = task.compute_jacobian(cfg)
        R0 = cfg.rotation(fid)
        for i in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[i] = H
            cfg_h.update(q + dq)
            w = _axis_angle(cfg_h.rotation(fid) @ R0.T) / H
            np.testing.assert_allclose(w, J[:, i], atol=1e-5)


def test_alignment_error_derivative_matches_finite_differences(
    arm: tuple[RobotModel, list[tuple[float, float, float]]], rng: np.random.Generator
) -> None:
    """dρ/dq by finite differences equals −Jlog3(R_err)·J_ω, and −J_ω near the goal."""
    robot, _ = arm
    task = AlignmentTask("ee_link")
    cfg, cfg_h = Configuration(robot), Configuration(robot)
    fid = robot.frame_id("ee_link")
    for k in range(6):
        q = _random_q(robot, rng)
        cfg.update(q)
        near = k % 2 == 0
        tilt = pin.exp3(rng.normal(size=3) * (1e-7 if near else 0.8))
        task.set_target(tilt @ cfg.rotation(fid))
        e0, J = task.compute_error(cfg), task.compute_jacobian(cfg)
        expected = -pin.Jlog3(pin.exp3(e0)) @ J
        fd = np.empty_like(J)
        for i in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[i] = H
            cfg_h.update(q + dq)
            fd[:, i] = (task.compute_error(cfg_h) - e0) / H
        np.testing.assert_allclose(fd, expected, atol=1e-5)
        if near:
            np.testing.assert_allclose(fd, -J, atol=1e-5)


def test_alignment_error_is_the_axis_angle_from_ee_to_goal(
    arm: tuple[RobotModel, list[tuple[float, float, float]]], rng: np.random.Generator
) -> None:
    """ρ equals the quaternion-derived axis·angle of R_goal R_eeᵀ and rotates ee onto goal."""
    robot, _ = arm
    task = AlignmentTask("ee_link")
    cfg = Configuration(robot)
    fid = robot.frame_id("ee_link")
    for _ in range(20):
        cfg.update(_random_q(robot, rng))
        quat = rng.normal(size=4)
        Rg = quat_xyzw_to_matrix(quat)
        task.set_target(Rg)
        rho = task.compute_error(cfg)
        Re = cfg.rotation(fid)
        np.testing.assert_allclose(rho, _axis_angle(Rg @ Re.T), atol=1e-9)
        # Rodrigues: exp([ρ]×) Re = Rg
        th = float(np.linalg.norm(rho))
        K = _skew(rho / th)
        Rexp = np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * K @ K
        np.testing.assert_allclose(Rexp @ Re, Rg, atol=1e-9)


def test_quaternion_to_matrix_matches_pinocchio(rng: np.random.Generator) -> None:
    """quat_xyzw_to_matrix equals pinocchio's Quaternion(w, x, y, z).matrix()."""
    for _ in range(10):
        x, y, z, w = rng.normal(size=4)
        ref = pin.Quaternion(w, x, y, z).normalized().matrix()
        np.testing.assert_allclose(quat_xyzw_to_matrix(np.array([x, y, z, w])), ref, atol=1e-12)


def test_posture_error_and_jacobian(rng: np.random.Generator) -> None:
    """Posture error is q_rest − q and its Jacobian the identity."""
    robot = iiwa()
    rest = _random_q(robot, rng)
    task = PostureTask(rest, gain=0.5)
    q = _random_q(robot, rng)
    cfg = Configuration(robot, q)
    np.testing.assert_allclose(task.compute_error(cfg), rest - q)
    np.testing.assert_array_equal(task.compute_jacobian(cfg), np.eye(robot.nq))
    np.testing.assert_allclose(task.compute_target_velocity(cfg), 0.5 * (rest - q))


def test_target_velocity_adds_feed_forward_and_saturates() -> None:
    """ẋ* = gain·η + v_goal, scaled down to max_velocity when longer."""
    robot = ur5()
    cfg = Configuration(robot)
    p = cfg.position(robot.end_effector_id)
    task = PositionTask("ee_link", gain=2.0)
    task.set_target(p + np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.05, 0.0]))
    np.testing.assert_allclose(task.compute_target_velocity(cfg), [0.2, 0.05, 0.0], atol=1e-12)
    slow = PositionTask("ee_link", gain=2.0, max_velocity=0.1)
    slow.set_target(p + np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(slow.compute_target_velocity(cfg), [0.1, 0.0, 0.0], atol=1e-12)


def test_objective_matches_least_squares() -> None:
    """compute_objective gives H = 2w JᵀJ and c = −2w Jᵀẋ*."""
    robot = ur5()
    cfg = Configuration(robot)
    task = PositionTask("ee_link", gain=1.5, weight=3.0)
    task.set_target(np.array([0.2, 0.2, 0.2]))
    J, v = task.compute_jacobian(cfg), task.compute_target_velocity(cfg)
    obj = task.compute_objective(cfg)
    np.testing.assert_allclose(obj.H, 6.0 * J.T @ J)
    np.testing.assert_allclose(obj.c, -6.0 * J.T @ v)


@pytest.mark.parametrize("gain", [0.0, -1.0, math.nan, math.inf])
def test_bad_gain_is_rejected(gain: float) -> None:
    """A non-positive or non-finite gain raises TaskDefinitionError naming the task."""
    with pytest.raises(TaskDefinitionError, match=r"PositionTask 'distance': gain must be"):
        PositionTask("ee_link", gain=gain)


def test_error_without_target_raises() -> None:
    """Evaluating a task before set_target raises TargetNotSet."""
    cfg = Configuration(ur5())
    with pytest.raises(TargetNotSet, match="target not set"):
        AlignmentTask("ee_link").compute_error(cfg)
