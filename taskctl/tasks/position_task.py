"""PositionTask: the seed's distance vector η between the end-effector and the goal origins."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from taskctl.configuration import Configuration
from taskctl.tasks.task import TargetNotSet, Task

FloatArray = NDArray[np.float64]


class PositionTask(Task):
    """Bring the origin of `frame` to a target point.

    Error: η = p_target − p_frame(q) [m], base (world) frame. Jacobian: rows 0-2 of the frame's
    LOCAL_WORLD_ALIGNED Jacobian, (3, nv), exact: dη/dq = −J. Feed-forward: the target's linear
    velocity [m/s].
    """

    dim = 3

    def __init__(
        self,
        frame: str,
        *,
        name: str = "distance",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        self.frame = frame
        self.target: FloatArray | None = None
        self.target_velocity: FloatArray | None = None
        self._frame_id: int | None = None

    def set_target(self, position: FloatArray, velocity: FloatArray | None = None) -> None:
        """Set the target point [m] and its linear velocity [m/s] (None: at rest)."""
        self.target = np.asarray(position, dtype=float).reshape(3)
        self.target_velocity = None if velocity is None else np.asarray(velocity, dtype=float)

    def frame_id(self, configuration: Configuration) -> int:
        """Pinocchio id of the frame (resolved once)."""
        if self._frame_id is None:
            self._frame_id = configuration.robot.frame_id(self.frame)
        return self._frame_id

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """η = p_target − p_frame [m]."""
        if self.target is None:
            raise TargetNotSet(self)
        p: FloatArray = configuration.data.oMf[self.frame_id(configuration)].translation
        return self.target - p

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """Linear rows of the world-aligned frame Jacobian, (3, nv)."""
        return configuration.jacobian(self.frame_id(configuration))[:3]

    def feed_forward(self) -> FloatArray | None:
        """The target's linear velocity [m/s]."""
        if self.target_velocity is None or not self.target_velocity.any():
            return None
        return self.target_velocity

    def __repr__(self) -> str:
        return (
            f"PositionTask(frame={self.frame!r}, name={self.name!r}, gain={self.gain}, "
            f"weight={self.weight}, max_velocity={self.max_velocity})"
        )
