"""JointPositionLimit: keep q + q̇·dt inside [lower, upper], approaching limits gradually."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.control.limits.limit import Bounds, Limit
from taskctl.errors import TaskDefinitionError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]


class JointPositionLimit(Limit):
    """Position limits as a box on q̇: gain·(lower − q)/dt <= q̇ <= gain·(upper − q)/dt.

    With 0 < gain <= 1 one step never crosses a limit and covers at most `gain` of the remaining
    distance (a velocity damper: the joint decelerates exponentially onto its limit). A joint
    outside its range gets a box that points back inside (both bounds on the same side of 0);
    together with the velocity limit it returns at up to its velocity limit, never an empty box.
    margin [rad or m]: activation distance; a joint closer than `margin` to a limit is reported
    active (see `active`). The box itself is always applied: it is slack far from the limits.
    """

    def __init__(self, robot: RobotModel, *, gain: float = 0.5, margin: float = 0.02) -> None:
        if not (math.isfinite(gain) and 0.0 < gain <= 1.0):
            raise TaskDefinitionError(f"joint position limit: gain must be in (0, 1], got {gain}")
        if not (math.isfinite(margin) and margin >= 0.0):
            raise TaskDefinitionError(
                f"joint position limit: margin must be >= 0 [rad or m], got {margin}"
            )
        self.lower = np.array(robot.lower, dtype=float)
        self.upper = np.array(robot.upper, dtype=float)
        self.gain = float(gain)
        self.margin = float(margin)

    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """Box on q̇ [rad/s or m/s] so that q + q̇·dt stays in [lower, upper]."""
        k = self.gain / dt
        q = configuration.q
        return Bounds(k * (self.lower - q), k * (self.upper - q))

    def active(self, q: FloatArray) -> NDArray[np.bool_]:
        """Per joint: True within `margin` of (or beyond) a limit."""
        near = (q - self.lower < self.margin) | (self.upper - q < self.margin)
        return np.asarray(near, dtype=bool)

    def __repr__(self) -> str:
        return f"JointPositionLimit(gain={self.gain}, margin={self.margin})"
