"""FrameTask: what the distance and alignment tasks share — a frame, a target, its velocity."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from taskctl.control.tasks.task import Task
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


class FrameTask(Task):
    """A task on one frame of the robot toward a target (set by `set_target` in subclasses).

    target: the target (a point [m] or a rotation matrix, base frame); target_velocity: its
    velocity in the task's units, the feed-forward (None or zero: at rest). The name defaults
    to the subclass's `default_name` (the robot file's task name).
    """

    default_name: ClassVar[str]

    def __init__(
        self,
        frame: str,
        *,
        name: str | None = None,
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(
            name or self.default_name, gain=gain, weight=weight, max_velocity=max_velocity
        )
        self.frame = frame
        self.target: FloatArray | None = None
        self.target_velocity: FloatArray | None = None
        self._frame_id: int | None = None

    def frame_id(self, configuration: Configuration) -> int:
        """Pinocchio id of the frame (resolved once)."""
        if self._frame_id is None:
            self._frame_id = configuration.robot.frame_id(self.frame)
        return self._frame_id

    def feed_forward(self) -> FloatArray | None:
        """The target's velocity (None when at rest)."""
        if self.target_velocity is None or not self.target_velocity.any():
            return None
        return self.target_velocity

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(frame={self.frame!r}, name={self.name!r}, gain={self.gain}, "
            f"weight={self.weight}, max_velocity={self.max_velocity})"
        )
