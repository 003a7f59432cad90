"""AlignmentTask: the seed's misalignment vector ρ between end-effector and goal orientations."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.control.tasks.frame_task import FrameTask
from taskctl.control.tasks.task import TargetNotSet
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


class AlignmentTask(FrameTask):
    """Align the axes of `frame` with a target orientation.

    Error: ρ = log3(R_target R_frameᵀ) [rad], the axis·angle (unit vector lemma) that rotates
    the frame onto the target, in base (world) axes; ‖ρ‖ ∈ [0, π] is the misalignment angle.
    Jacobian: rows 3-5 of the frame's LOCAL_WORLD_ALIGNED Jacobian (angular velocity), (3, nv).
    It is exact at ρ = 0; elsewhere dρ/dq = −Jlog3(R_err)·J_ω, and since Jlog3(ρ)·ρ = ρ the
    closed loop ω = gain·ρ still shrinks ρ along its own axis. Feed-forward: the target's
    angular velocity [rad/s].
    """

    dim = 3
    default_name = "alignment"

    def set_target(self, rotation: FloatArray, angular_velocity: FloatArray | None = None) -> None:
        """Set the target rotation matrix (3×3, base frame) and its angular velocity [rad/s]."""
        self.target = np.asarray(rotation, dtype=float).reshape(3, 3)
        self.target_velocity = (
            None if angular_velocity is None else np.asarray(angular_velocity, dtype=float)
        )

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """ρ = log3(R_target R_frameᵀ) [rad], base axes."""
        if self.target is None:
            raise TargetNotSet(self)
        R = configuration.data.oMf[self.frame_id(configuration)].rotation
        return np.asarray(pin.log3(self.target @ R.T), dtype=float)

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """Angular rows of the world-aligned frame Jacobian, (3, nv)."""
        return configuration.jacobian(self.frame_id(configuration))[3:]
