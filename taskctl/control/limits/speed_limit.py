"""EndEffectorSpeedLimit: caps on the end effector's linear and angular speed, as solver rows."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.control.limits.limit import Bounds, Limit, Rows
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


def _cap(value: float | None, what: str) -> float | None:
    if value is None:
        return None
    if not (math.isfinite(value) and value > 0.0):
        raise TaskDefinitionError(
            f"end-effector speed limit: {what} must be a positive number or None, got {value}"
        )
    return float(value)


class EndEffectorSpeedLimit(Limit):
    """|(J_lin q̇)_i| <= max_linear [m/s] and |(J_ang q̇)_i| <= max_angular [rad/s], i = x, y, z.

    J: the end-effector frame's LOCAL_WORLD_ALIGNED Jacobian, so the caps are on each world
    axis of the frame origin's linear velocity and of the angular velocity: a per-axis box,
    not a ball. The speed itself is therefore at most sqrt(3)·cap (along a diagonal) and at
    least cap when it saturates along an axis. Either cap may be None (no rows for it).
    These are rows c_lower <= C q̇ <= c_upper of the solver problem (control.solvers), not a box:
    hqp and weighted keep them at every priority level (the priorities hold under the cap),
    pinv scales q̇ down uniformly to meet them.
    """

    has_box = False

    def __init__(
        self,
        robot: RobotModel,
        *,
        max_linear: float | None = None,
        max_angular: float | None = None,
    ) -> None:
        self.max_linear = _cap(max_linear, "max_linear [m/s]")
        self.max_angular = _cap(max_angular, "max_angular [rad/s]")
        if self.max_linear is None and self.max_angular is None:
            raise TaskDefinitionError(
                "end-effector speed limit: give max_linear [m/s], max_angular [rad/s] or both"
            )
        self.frame_id = robot.end_effector_id
        caps = [c for c in (self.max_linear, self.max_angular) if c is not None]
        self._rows = slice(
            0 if self.max_linear is not None else 3, 6 if self.max_angular is not None else 3
        )
        self._upper = np.repeat(np.array(caps, dtype=float), 3)
        self._lower = -self._upper
        self._upper.setflags(write=False)
        self._lower.setflags(write=False)
        n = robot.nq
        self._box = Bounds(np.full(n, -np.inf), np.full(n, np.inf))

    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """No box: the limit is rows only (see compute_rows)."""
        return self._box

    def compute_rows(self, configuration: Configuration, dt: float) -> Rows:
        """Rows of the end-effector Jacobian with ±cap bounds (3 or 6 rows)."""
        J = configuration.jacobian(self.frame_id)
        return Rows(J[self._rows], self._lower, self._upper)

    def __repr__(self) -> str:
        return (
            f"EndEffectorSpeedLimit(max_linear={self.max_linear}, max_angular={self.max_angular})"
        )
