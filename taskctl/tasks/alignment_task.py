"""AlignmentTask: the seed's misalignment vector ρ between end-effector and goal orientations."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.configuration import Configuration
from taskctl.tasks.task import TargetNotSet, Task

FloatArray = NDArray[np.float64]


_last_quat: list[Any] = [b"", None]
"""One-entry cache of quat_xyzw_to_matrix: (the quaternion's bytes, its read-only matrix)."""


def quat_xyzw_to_matrix(quat_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion (x, y, z, w); normalises it first.

    The controller converts the same goal every tick: the last result is cached by value and
    returned read-only.
    """
    q = np.asarray(quat_xyzw, dtype=float)
    key = q.tobytes()
    if key == _last_quat[0]:
        cached: FloatArray = _last_quat[1]
        return cached
    x, y, z, w = q / float(np.linalg.norm(q))
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    R.setflags(write=False)
    _last_quat[0], _last_quat[1] = key, R
    return R


class AlignmentTask(Task):
    """Align the axes of `frame` with a target orientation.

    Error: ρ = log3(R_target R_frameᵀ) [rad], the axis·angle (unit vector lemma) that rotates
    the frame onto the target, in base (world) axes; ‖ρ‖ ∈ [0, π] is the misalignment angle.
    Jacobian: rows 3-5 of the frame's LOCAL_WORLD_ALIGNED Jacobian (angular velocity), (3, nv).
    It is exact at ρ = 0; elsewhere dρ/dq = −Jlog3(R_err)·J_ω, and since Jlog3(ρ)·ρ = ρ the
    closed loop ω = gain·ρ still shrinks ρ along its own axis. Feed-forward: the target's
    angular velocity [rad/s].
    """

    dim = 3

    def __init__(
        self,
        frame: str,
        *,
        name: str = "alignment",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        self.frame = frame
        self.target: FloatArray | None = None
        self.target_velocity: FloatArray | None = None
        self._frame_id: int | None = None

    def set_target(self, rotation: FloatArray, angular_velocity: FloatArray | None = None) -> None:
        """Set the target rotation matrix (3×3, base frame) and its angular velocity [rad/s]."""
        self.target = np.asarray(rotation, dtype=float).reshape(3, 3)
        self.target_velocity = (
            None if angular_velocity is None else np.asarray(angular_velocity, dtype=float)
        )

    def frame_id(self, configuration: Configuration) -> int:
        """Pinocchio id of the frame (resolved once)."""
        if self._frame_id is None:
            self._frame_id = configuration.robot.frame_id(self.frame)
        return self._frame_id

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """ρ = log3(R_target R_frameᵀ) [rad], base axes."""
        if self.target is None:
            raise TargetNotSet(self)
        R = configuration.data.oMf[self.frame_id(configuration)].rotation
        return np.asarray(pin.log3(self.target @ R.T), dtype=float)

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """Angular rows of the world-aligned frame Jacobian, (3, nv)."""
        return configuration.jacobian(self.frame_id(configuration))[3:]

    def feed_forward(self) -> FloatArray | None:
        """The target's angular velocity [rad/s]."""
        if self.target_velocity is None or not self.target_velocity.any():
            return None
        return self.target_velocity

    def __repr__(self) -> str:
        return (
            f"AlignmentTask(frame={self.frame!r}, name={self.name!r}, gain={self.gain}, "
            f"weight={self.weight}, max_velocity={self.max_velocity})"
        )
