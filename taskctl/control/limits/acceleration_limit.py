"""AccelerationLimit: |q̇ − q̇_previous| <= a_max·dt, a box on q̇ around the previous tick's."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from taskctl.control.limits.limit import Bounds, Limit
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


class AccelerationLimit(Limit):
    """Box q̇_prev − a_max·dt <= q̇ <= q̇_prev + a_max·dt [rad/s or m/s].

    a_max [rad/s² or m/s²]: one number for every joint or one per joint. The limit remembers
    the previous q̇ (`previous`, zero at first): the controller calls `remember(qdot)` after
    each tick and `reset()` when the robot was stopped by other means (a hold). This limit goes
    *before* the position limit in `intersect_bounds`, so that where the two boxes do not meet
    (a joint too fast to stop at its limit under a_max, or one starting outside its range) the
    position limit wins and the joint is kept inside its range, or driven back, at the cost of
    a harder deceleration.
    """

    def __init__(self, robot: RobotModel, max_acceleration: ArrayLike) -> None:
        amax = np.array(max_acceleration, dtype=float)
        if amax.ndim == 0:
            amax = np.full(robot.nq, float(amax))
        if amax.shape != (robot.nq,) or not np.all(np.isfinite(amax) & (amax > 0.0)):
            raise TaskDefinitionError(
                f"acceleration limit: expected one positive finite number or {robot.nq} of "
                f"them [rad/s² or m/s²], got {np.asarray(max_acceleration).tolist()}"
            )
        self.max_acceleration = amax
        self.max_acceleration.setflags(write=False)
        self.previous = np.zeros(robot.nq)

    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """The box of velocities reachable from `previous` within one step of dt [s]."""
        reach = self.max_acceleration * dt
        return Bounds(self.previous - reach, self.previous + reach)

    def remember(self, qdot: FloatArray) -> None:
        """Store the q̇ commanded this tick, the centre of the next tick's box."""
        qdot = np.asarray(qdot, dtype=float)
        if qdot.shape == self.previous.shape and np.all(np.isfinite(qdot)):
            self.previous[:] = qdot
        else:
            self.previous[:] = 0.0

    def reset(self) -> None:
        """Forget the previous q̇ (the robot is at rest): the next box is centred on zero."""
        self.previous[:] = 0.0

    def __repr__(self) -> str:
        return f"AccelerationLimit(max_acceleration={self.max_acceleration.tolist()})"
