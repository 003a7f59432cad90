"""RelativePositionTask: the position of one frame expressed in another frame of the robot."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from taskctl.control.tasks.task import TargetNotSet, Task
from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class RelativePositionTask(Task):
    """Bring the origin of `frame` to a target point given in `reference` coordinates.

    x(q) = R_refᵀ (p_frame − p_ref) [m], in the reference frame's axes (e.g. a tool held at a
    fixed offset from the wrist, or two hands of one chain). Error: x_target − x(q).
    Jacobian (LOCAL_WORLD_ALIGNED inputs, world axes): dx/dt = R_refᵀ (v_frame − v_ref +
    [d]× ω_ref) with d = p_frame − p_ref, so J = R_refᵀ (J_frame,lin − J_ref,lin + [d]× J_ref,ang).
    """

    dim: ClassVar[int] = 3

    def __init__(
        self,
        frame: str,
        reference: str,
        *,
        name: str = "relative",
        gain: float = 1.0,
        weight: float = 1.0,
        max_velocity: float | None = None,
    ) -> None:
        super().__init__(name, gain=gain, weight=weight, max_velocity=max_velocity)
        self.frame = frame
        self.reference = reference
        self.target: FloatArray | None = None
        self._ids: tuple[int, int] | None = None

    def set_target(self, position: FloatArray) -> None:
        """The target point [m] in the reference frame's coordinates."""
        self.target = np.asarray(position, dtype=float).reshape(3)

    def _frame_ids(self, configuration: Configuration) -> tuple[int, int]:
        if self._ids is None:
            robot = configuration.robot
            self._ids = (robot.frame_id(self.frame), robot.frame_id(self.reference))
        return self._ids

    def position(self, configuration: Configuration) -> FloatArray:
        """x(q) = R_refᵀ (p_frame − p_ref) [m]."""
        f, r = self._frame_ids(configuration)
        rotation = configuration.rotation(r)
        return rotation.T @ (configuration.position(f) - configuration.position(r))

    def compute_error(self, configuration: Configuration) -> FloatArray:
        """x_target − x(q)."""
        if self.target is None:
            raise TargetNotSet(self)
        return self.target - self.position(configuration)

    def compute_jacobian(self, configuration: Configuration) -> FloatArray:
        """R_refᵀ (J_frame,lin − J_ref,lin + [d]× J_ref,ang), (3, nv)."""
        f, r = self._frame_ids(configuration)
        Jf = configuration.jacobian(f)
        Jr = configuration.jacobian(r)
        d = configuration.position(f) - configuration.position(r)
        rotation = configuration.rotation(r)
        return rotation.T @ (Jf[:3] - Jr[:3] + _skew(d) @ Jr[3:])

    def __repr__(self) -> str:
        return (
            f"RelativePositionTask(frame={self.frame!r}, reference={self.reference!r}, "
            f"name={self.name!r}, gain={self.gain}, weight={self.weight})"
        )


__all__ = ["RelativePositionTask"]
