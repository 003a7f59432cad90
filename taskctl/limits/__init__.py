"""Limits: joint position, velocity, acceleration boxes on q̇; end-effector speed rows."""

from taskctl.limits.acceleration_limit import AccelerationLimit
from taskctl.limits.joint_limit import JointPositionLimit
from taskctl.limits.limit import Bounds, Constraint, Limit, Rows, inequality_rows, intersect_bounds
from taskctl.limits.speed_limit import EndEffectorSpeedLimit
from taskctl.limits.velocity_limit import VelocityLimit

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
]
