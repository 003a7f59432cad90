"""Limits: joint position and velocity limits as boxes on q̇."""

from taskctl.limits.joint_limit import JointPositionLimit
from taskctl.limits.limit import Bounds, Constraint, Limit, intersect_bounds
from taskctl.limits.velocity_limit import VelocityLimit

__all__ = [
    "Bounds",
    "Constraint",
    "JointPositionLimit",
    "Limit",
    "VelocityLimit",
    "intersect_bounds",
]
