"""The peer: Pink (pin-pink) differential IK on the same model, tasks and limits as taskctl.

Pink solves one weighted QP per step (frame task + posture, configuration and velocity limits)
through qpsolvers; we time one full step: configuration update (FK + Jacobians), QP build and
solve, and integration.
"""

from __future__ import annotations

import numpy as np
import pink
import pinocchio as pin
from numpy.typing import NDArray
from pink.tasks import FrameTask, PostureTask

from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


class PinkStepper:
    """One Pink IK loop for `robot`'s end-effector frame: full pose task + low-cost posture."""

    def __init__(
        self, robot: RobotModel, *, solver: str, posture_cost: float = 1e-3, gain: float = 1.0
    ) -> None:
        self.robot = robot
        self.solver = solver
        self.model = robot.model
        self.data = self.model.createData()
        self.frame_task = FrameTask(
            robot.end_effector_frame, position_cost=1.0, orientation_cost=1.0, gain=gain
        )
        self.posture_task = PostureTask(cost=posture_cost)
        self.posture_task.set_target(robot.rest_q)
        self.configuration = pink.Configuration(self.model, self.data, robot.initial_q.copy())

    def reset(self, q: FloatArray) -> None:
        """Restart the loop at q."""
        self.configuration = pink.Configuration(self.model, self.data, q.copy())

    def set_goal(self, goal: pin.SE3) -> None:
        """Set the end-effector target pose (world frame)."""
        self.frame_task.set_target(goal)

    def step(self, dt: float) -> FloatArray:
        """One Pink step: solve for the velocity, integrate in place; returns q."""
        velocity = pink.solve_ik(
            self.configuration,
            [self.frame_task, self.posture_task],
            dt,
            solver=self.solver,
            safety_break=False,
        )
        self.configuration.integrate_inplace(velocity, dt)
        return np.asarray(self.configuration.q)

    def errors(self, goal: pin.SE3) -> tuple[float, float]:
        """Position [m] and orientation [rad] errors of the end effector to `goal`."""
        current = self.configuration.get_transform_frame_to_world(self.robot.end_effector_frame)
        position_error = float(np.linalg.norm(goal.translation - current.translation))
        orientation_error = float(np.linalg.norm(pin.log3(goal.rotation @ current.rotation.T)))
        return position_error, orientation_error
