"""VelocityLimit: |q̇| <= the robot's velocity limit."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from taskctl.control.limits.limit import Bounds, Limit
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


class VelocityLimit(Limit):
    """Box −v_max <= q̇ <= v_max [rad/s or m/s], v_max from RobotModel.velocity_limit."""

    def __init__(self, robot: RobotModel, velocity_limit: FloatArray | None = None) -> None:
        vmax = np.array(
            robot.velocity_limit if velocity_limit is None else velocity_limit, dtype=float
        ).reshape(robot.nq)
        if not np.all(np.isfinite(vmax) & (vmax > 0.0)):
            raise TaskDefinitionError(
                f"velocity limit: every entry must be positive and finite, got {vmax.tolist()}"
            )
        self.velocity_limit = vmax
        self._lower = -vmax
        self._lower.setflags(write=False)
        self.velocity_limit.setflags(write=False)

    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """The constant box ±v_max."""
        return Bounds(self._lower, self.velocity_limit)

    def __repr__(self) -> str:
        return f"VelocityLimit(velocity_limit={self.velocity_limit.tolist()})"
