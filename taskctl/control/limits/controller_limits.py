"""The Controller's limits: which ones, in which order (the first wins a conflict)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.control.limits.acceleration_limit import AccelerationLimit
from taskctl.control.limits.joint_limit import JointPositionLimit
from taskctl.control.limits.limit import Limit
from taskctl.control.limits.speed_limit import EndEffectorSpeedLimit
from taskctl.control.limits.velocity_limit import VelocityLimit
from taskctl.model.robot_model import RobotModel


class ControllerLimits(NamedTuple):
    """The limits in force, in order, and the two the Controller also reads on their own."""

    limits: tuple[Limit, ...]
    position: JointPositionLimit
    acceleration: AccelerationLimit | None


def controller_limits(
    robot: RobotModel,
    *,
    limit_gain: float,
    limit_margin: float,
    max_joint_acceleration: float | Sequence[float] | NDArray[np.float64] | None,
    max_ee_linear_speed: float | None,
    max_ee_angular_speed: float | None,
) -> ControllerLimits:
    """[acceleration (if capped)], joint position, velocity, [end-effector speed (if capped)].

    The acceleration box comes first so that the position limit wins a conflict (see
    `intersect_bounds`); units as in the Controller's options.
    """
    position = JointPositionLimit(robot, gain=limit_gain, margin=limit_margin)
    limits: list[Limit] = [position, VelocityLimit(robot)]
    if max_ee_linear_speed is not None or max_ee_angular_speed is not None:
        limits.append(
            EndEffectorSpeedLimit(
                robot, max_linear=max_ee_linear_speed, max_angular=max_ee_angular_speed
            )
        )
    acceleration = None
    if max_joint_acceleration is not None:
        acceleration = AccelerationLimit(robot, max_joint_acceleration)
        limits.insert(0, acceleration)
    return ControllerLimits(tuple(limits), position, acceleration)
