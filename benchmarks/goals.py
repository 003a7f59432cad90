"""The benchmark robots and their goal sets: poses of random in-limit configurations."""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]

ROBOTS_DIR = Path(__file__).resolve().parent.parent / "robots"

ARMS: dict[str, Path] = {
    "iiwa14": ROBOTS_DIR / "iiwa14.toml",
    "panda": ROBOTS_DIR / "panda.toml",
    "ur5": ROBOTS_DIR / "ur5.dh",
}
"""The arms of the step section: two 7-DOF, one 6-DOF."""

CONVERGENCE_ARMS: dict[str, Path] = {
    **ARMS,
    "puma560": ROBOTS_DIR / "puma560.dh",
    "stanford": ROBOTS_DIR / "stanford.dh",
    "ur5_urdf": ROBOTS_DIR / "ur5_urdf.toml",
}
"""Every 6/7-DOF arm in robots/: the convergence section."""

GOAL_SEED = 20261206
"""Base seed of every goal set; each robot adds a hash of its name (stable across runs)."""


@dataclass(frozen=True)
class PoseGoal:
    """A reachable full-pose goal: the configuration q it came from and its end-effector pose."""

    q: FloatArray
    pose: pin.SE3

    @property
    def goal(self) -> Goal:
        """The taskctl Goal (position [m], quaternion x y z w), base frame."""
        quat = pin.Quaternion(self.pose.rotation).coeffs()
        return Goal(position=np.array(self.pose.translation), quat_xyzw=np.array(quat))


def load_arm(name: str) -> tuple[RobotModel, RobotFile]:
    """Model and robot file of one of CONVERGENCE_ARMS (ARMS included)."""
    return load_robot(CONVERGENCE_ARMS[name])


def seed_for(name: str, salt: int = 0) -> int:
    """A stable seed for robot `name` (crc32, not Python's randomised hash)."""
    return GOAL_SEED + salt + zlib.crc32(name.encode("utf-8"))


def random_goals(robot: RobotModel, n: int, *, salt: int = 0) -> list[PoseGoal]:
    """Draw n goals: the end-effector poses of q drawn uniformly inside the joint limits."""
    rng = np.random.default_rng(seed_for(robot.name, salt))
    data = robot.model.createData()
    goals: list[PoseGoal] = []
    for _ in range(n):
        q = rng.uniform(robot.lower, robot.upper)
        pin.framesForwardKinematics(robot.model, data, q)
        goals.append(PoseGoal(q=q, pose=data.oMf[robot.end_effector_id].copy()))
    return goals


def frame_positions(robot: RobotModel, q: FloatArray, frames: list[int]) -> list[FloatArray]:
    """World positions [m] of `frames` at q (targets for extra position tasks)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return [np.array(data.oMf[f].translation) for f in frames]
