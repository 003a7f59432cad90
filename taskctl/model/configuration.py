"""Configuration: joint positions q with forward kinematics and Jacobians computed once."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


class Configuration:
    """q of a RobotModel, with every frame placement and the end-effector Jacobian cached.

    Call `update(q)` once per tick; tasks then read poses and Jacobians without recomputing.
    Poses are in the world (URDF root) frame. Jacobians are LOCAL_WORLD_ALIGNED: rows 0-2
    map q̇ to the frame origin's linear velocity [m/s], rows 3-5 to its angular velocity
    [rad/s], both in world axes.
    """

    def __init__(self, robot: RobotModel, q: FloatArray | None = None) -> None:
        self.robot = robot
        self.data = robot.model.createData()
        self.q: FloatArray = np.array(robot.initial_q if q is None else q, dtype=float)
        self._jacobians: dict[int, FloatArray] = {}
        self.update(self.q)

    def update(self, q: FloatArray) -> None:
        """Set q [rad or m] and recompute FK, frame placements and joint Jacobians."""
        self.q = np.array(q, dtype=float)
        pin.computeJointJacobians(self.robot.model, self.data, self.q)
        pin.updateFramePlacements(self.robot.model, self.data)
        self._jacobians.clear()

    def transform(self, frame_id: int) -> pin.SE3:
        """World placement of frame `frame_id` (a Pinocchio SE3)."""
        return self.data.oMf[frame_id]

    def position(self, frame_id: int) -> FloatArray:
        """Origin of frame `frame_id` in world coordinates [m]."""
        return np.array(self.data.oMf[frame_id].translation)

    def rotation(self, frame_id: int) -> FloatArray:
        """Rotation matrix of frame `frame_id` in world coordinates (3×3)."""
        return np.array(self.data.oMf[frame_id].rotation)

    def jacobian(self, frame_id: int) -> FloatArray:
        """6×nv LOCAL_WORLD_ALIGNED Jacobian of `frame_id`: [linear; angular]. Cached per q."""
        cached = self._jacobians.get(frame_id)
        if cached is None:
            cached = pin.getFrameJacobian(
                self.robot.model, self.data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            self._jacobians[frame_id] = cached
        return cached

    @property
    def end_effector_transform(self) -> pin.SE3:
        """World placement of the robot's end-effector frame."""
        return self.data.oMf[self.robot.end_effector_id]

    @property
    def end_effector_jacobian(self) -> FloatArray:
        """6×nv Jacobian of the end-effector frame ([linear; angular], world axes)."""
        return self.jacobian(self.robot.end_effector_id)
