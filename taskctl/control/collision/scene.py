"""What a viewer needs to draw the collision geometry: plain, picklable data (no rerun here).

Capsules are given in the frame of a URDF link (the link whose frame is the Pinocchio joint
frame of the capsule's body; the root link for fixed parts) as one end point, an axis
quaternion (the capsule runs along +z of it), a length and a radius [m] — Rerun's Capsules3D
convention.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from taskctl.control.collision.collision_limit import ClosestPair, CollisionLimit
from taskctl.control.collision.obstacles import Obstacle


def _body_frames(model: pin.Model) -> dict[int, str]:
    """For each joint, the URDF link whose frame is that joint's frame (0: the root link)."""
    out: dict[int, str] = {}
    frames = model.frames
    for frame in frames:
        if frame.type != pin.FrameType.BODY:
            continue
        parent = frames[frame.parentFrame]
        joint = int(frame.parentJoint)
        if joint == 0:
            out.setdefault(0, frame.name)
        elif parent.type == pin.FrameType.JOINT and frame.placement.isIdentity():
            out.setdefault(joint, frame.name)
    return out


def capsule_scene(limit: CollisionLimit) -> list[dict[str, Any]]:
    """Every capsule of the robot: frame, end point, quaternion (x, y, z, w), length, radius."""
    frames = _body_frames(limit.robot.model)
    out: list[dict[str, Any]] = []
    for part in limit.parts:
        shape = part.shape
        if not hasattr(shape, "halfLength") or part.body not in frames:
            continue  # not a capsule (URDF collision meshes are not drawn)
        placement = part.placement
        axis = placement.rotation[:, 2]
        length = 2.0 * float(shape.halfLength)
        end = placement.translation - axis * (length / 2.0)
        out.append(
            {
                "link": part.link,
                "frame": frames[part.body],
                "end": end.tolist(),
                "quat_xyzw": pin.Quaternion(placement.rotation).coeffs().tolist(),
                "length": length,
                "radius": float(shape.radius),
            }
        )
    return out


def obstacle_scene(obstacles: tuple[Obstacle, ...]) -> list[dict[str, Any]]:
    """The obstacles with their centre, rotation quaternion and sizes, base frame [m]."""
    out: list[dict[str, Any]] = []
    for o in obstacles:
        item = o.to_dict()
        item["centre"] = o.position.tolist()
        item["rotation_xyzw"] = pin.Quaternion(o.rotation).coeffs().tolist()
        item["length"] = o.length
        item["half_size"] = (np.asarray(o.size) / 2.0).tolist()
        out.append(item)
    return out


def closest_scene(closest: ClosestPair | None) -> dict[str, Any] | None:
    """The closest pair as a plain dict (None: no pairs)."""
    return None if closest is None else closest.to_dict()


__all__ = ["capsule_scene", "closest_scene", "obstacle_scene"]
