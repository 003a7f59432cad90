"""PositionTask: the seed's distance vector η between the end-effector and the goal origins."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from taskctl.control.tasks.frame_task import FrameTask
from taskctl.control.tasks.task import TargetNotSet
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


class PositionTask(FrameTask):
    """Bring the origin of `frame` to a target point.

    Error: η = p_target − p_frame(q) [m], base (world) frame. Jacobian: rows 0-2 of the frame's
    LOCAL_WORLD_ALIGNED Jacobian, (3, nv), exact: dη/dq = −J. Feed-forward: the target's linear
    velocity [m/s].
    """

    dim = 3
    default_name = "distance"

    def set_target(self, position: FloatArray, velocity: FloatArray | None = None) -> None:
        """Set the target point [m] and its linear velocity [m/s] (None: at rest)."""
        self.target = np.asarray(position, dtype=float).reshape(3)
        self.target_velocity = None if velocity is None else np.asarray(velocity, dtype=float)

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """η = p_target − p_frame [m]."""
        if self.target is None:
            raise TargetNotSet(self)
        p: FloatArray = configuration.data.oMf[self.frame_id(configuration)].translation
        return self.target - p

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """Linear rows of the world-aligned frame Jacobian, (3, nv)."""
        return configuration.jacobian(self.frame_id(configuration))[:3]
