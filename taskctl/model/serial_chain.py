"""SerialChain: a Pinocchio model read as a chain of 1-DOF joints, for kinematics in C.

Pinocchio composes each joint's world placement as oMi = oMparent · placement_i · motion_i(q_i);
for a serial chain of revolute and prismatic joints motion_i is a rotation about, or a
translation along, a unit axis of the joint frame. `serial_chain` reads those constants
(placements, axes, kinds and a frame's placement in its parent joint) so that a kernel can
evaluate the chain without Pinocchio (taskctl/control/_tick.c); models it cannot read that
way (branches, multi-DOF or continuous joints, a frame on the universe) give None.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]

REVOLUTE, PRISMATIC = 0, 1
"""Joint kinds."""


class SerialChain(NamedTuple):
    """The constants of a chain of n 1-DOF joints ending in one frame (Pinocchio's values).

    kinds (n,): REVOLUTE or PRISMATIC; axes (n, 3): unit axis in the joint frame;
    rotations (n, 3, 3) and translations (n, 3) [m]: each joint's placement in its parent
    joint's frame (the first in the world); frame_joint: how many joints move the frame (its
    parent joint's index, 1-based); frame_rotation (3, 3), frame_translation (3,) [m]: the
    frame's placement in that joint's frame.
    """

    kinds: NDArray[np.int_]
    axes: FloatArray
    rotations: FloatArray
    translations: FloatArray
    frame_joint: int
    frame_rotation: FloatArray
    frame_translation: FloatArray


def _axis(motion: FloatArray) -> tuple[int, FloatArray] | None:
    """(kind, unit axis) of a joint's 6×1 motion subspace [linear; angular], else None."""
    linear, angular = motion[:3], motion[3:]
    for kind, along, other in ((REVOLUTE, angular, linear), (PRISMATIC, linear, angular)):
        size = float(np.linalg.norm(along))
        if abs(size - 1.0) < 1e-12 and not other.any():
            return kind, along / size
    return None


def serial_chain(robot: RobotModel, frame_id: int) -> SerialChain | None:
    """The chain that moves frame `frame_id`, or None when the model is not such a chain."""
    model = robot.model
    n = model.nv
    if model.nq != n or model.njoints != n + 1 or n < 1:
        return None
    data = model.createData()
    pin.forwardKinematics(model, data, np.zeros(model.nq))
    kinds = np.zeros(n, dtype=int)
    axes = np.zeros((n, 3))
    rotations = np.zeros((n, 3, 3))
    translations = np.zeros((n, 3))
    for i in range(1, n + 1):
        joint = model.joints[i]
        if model.parents[i] != i - 1 or joint.nq != 1 or joint.nv != 1 or joint.idx_q != i - 1:
            return None
        read = _axis(np.asarray(data.joints[i].S, dtype=float).reshape(6))
        if read is None:
            return None
        kinds[i - 1], axes[i - 1] = read
        placement = model.jointPlacements[i]
        rotations[i - 1] = placement.rotation
        translations[i - 1] = placement.translation
    if not 0 <= frame_id < len(model.frames):
        return None
    frame = model.frames[frame_id]
    if frame.parentJoint < 1:
        return None
    return SerialChain(
        kinds,
        axes,
        rotations,
        translations,
        int(frame.parentJoint),
        np.array(frame.placement.rotation),
        np.array(frame.placement.translation),
    )
