"""Limits: joint position, velocity, acceleration boxes on q̇; end-effector speed rows."""

from taskctl.control.limits.acceleration_limit import AccelerationLimit
from taskctl.control.limits.joint_limit import JointPositionLimit
from taskctl.control.limits.limit import (
    Bounds,
    Constraint,
    Limit,
    Rows,
    inequality_rows,
    intersect_bounds,
    join_rows,
)
from taskctl.control.limits.speed_limit import EndEffectorSpeedLimit
from taskctl.control.limits.velocity_limit import VelocityLimit

__all__ = [
    "AccelerationLimit",
    "Bounds",
    "Constraint",
    "EndEffectorSpeedLimit",
    "JointPositionLimit",
    "Limit",
    "Rows",
    "VelocityLimit",
    "inequality_rows",
    "intersect_bounds",
    "join_rows",
]
