"""The envelope of a robot whose serve config gives none: a sphere of the arm's reach.

`taskctl serve` without a config (or with one that has neither `[envelope.<robot>]` nor
`[envelope."*"]`) rejects goals the arm cannot reach by construction and bounds feed-forward
velocities to that ball (taskctl.serve.workspace_bound): workspace_sphere centred on the base
frame's origin, of radius reach_bound(robot). An empty `[envelope."*"]` table turns every check
off explicitly. docs/security.md documents it.
"""

from __future__ import annotations

import math

import numpy as np

from taskctl.model.robot_model import RobotModel
from taskctl.serve.envelope import Envelope, Sphere


def reach_bound(robot: RobotModel) -> float:
    """An upper bound [m] of ‖p_ee(q)‖ over every q within the joint limits (base frame).

    The end effector's origin is the sum, along the chain from the base, of each joint's
    placement offset (rotated), each prismatic joint's travel along its axis, and the end-effector
    frame's offset in its joint: by the triangle inequality its distance from the base origin is
    at most the sum of their lengths (|q| at most max(|lower|, |upper|) for a prismatic joint).
    """
    model = robot.model
    frame = model.frames[robot.end_effector_id]
    total = float(np.linalg.norm(frame.placement.translation))
    joint = int(frame.parentJoint)
    while joint > 0:
        total += float(np.linalg.norm(model.jointPlacements[joint].translation))
        index = int(model.joints[joint].idx_q)
        if not robot.revolute[index]:
            total += max(abs(float(robot.lower[index])), abs(float(robot.upper[index])))
        joint = int(model.parents[joint])
    return total


def default_envelope(robot: RobotModel) -> Envelope:
    """Workspace sphere at the base origin, radius reach_bound rounded up to the millimetre."""
    radius = math.ceil(reach_bound(robot) * 1000.0) / 1000.0
    return Envelope(sphere=Sphere((0.0, 0.0, 0.0), radius))


def describe_default(robot: RobotModel, envelope: Envelope) -> str:
    """The one line `taskctl serve` prints when it applies the default envelope."""
    radius = envelope.sphere.radius if envelope.sphere is not None else math.nan
    return (
        f"taskctl serve: {robot.name}: no envelope configured; default: goals within "
        f"{radius:g} m of the base (the arm's reach), feed-forward bounded to it "
        '(docs/security.md; an empty [envelope."*"] table turns it off)'
    )
