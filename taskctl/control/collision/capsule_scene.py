"""CapsuleScene: a collision model as segments and radii, for the fused C tick's pair distances.

A capsule is the set of points within its radius of a segment, a sphere a segment of length
0, so for those shapes the signed distance of a pair is the segments' distance minus both
radii, which _tick.c (collision/_capsules.h) computes exactly in a few nanoseconds a pair.
A scene is built when every robot part is a `coal.Capsule` (as DH and .toml robot files get
them, geometry.py) and every obstacle a sphere or a capsule. Boxes, URDF meshes and any other
shape give no scene: such a collision model keeps the coal path (CollisionLimit.compute_rows)
at every tick. The float64 layout is _capsules.h's.
"""

from __future__ import annotations

from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.control.collision.geometry import CollisionModel

FloatArray = NDArray[np.float64]

HEADER = 8
"""Doubles before the geometries: G, P, d_i, the highest body, then unused."""
GEOMETRY_SIZE = 8
"""Doubles per geometry: body, a (3), b (3), radius."""
MAX_GEOMETRIES = 256
"""Most geometries _tick.c takes (its SCENE_MAX_GEOMS)."""


class CapsuleScene(NamedTuple):
    """A collision model in _tick.c's form, and where the tick writes its closest pair.

    array: the scene (float64, read-only); nearest (2,): the closest pair's index into
    `model.pairs` and its signed distance [m], as written by the last `_tick.step` with it.
    """

    model: CollisionModel
    array: FloatArray
    nearest: FloatArray


def _segment(shape: coal.CollisionGeometry, placement: pin.SE3) -> FloatArray | None:
    """a, b [m] (in the placement's parent frame) and radius of a capsule or sphere, else None."""
    if type(shape) is coal.Capsule:
        half = float(shape.halfLength)
    elif type(shape) is coal.Sphere:
        half = 0.0
    else:
        return None
    rotation = np.asarray(placement.rotation, dtype=float)
    centre = np.asarray(placement.translation, dtype=float)
    axis = rotation[:, 2] * half
    return np.concatenate((centre - axis, centre + axis, [float(shape.radius)]))


def capsule_scene(model: CollisionModel, detection_distance: float) -> CapsuleScene | None:
    """The scene of `model` with d_i = detection_distance [m], or None (see the module doc).

    Geometries in the model's order (robot parts, then obstacles on body 0, the base frame),
    each on its Pinocchio joint; pairs exactly `model.pairs` (index k of `model.results`).
    """
    objects = model.geometry.geometryObjects
    count = len(objects)
    if count > MAX_GEOMETRIES:
        return None
    pairs = np.asarray(model.pairs, dtype=float).reshape(-1)
    array = np.zeros(HEADER + GEOMETRY_SIZE * count + pairs.size)
    highest = 0
    for g, obj in enumerate(objects):
        shape = obj.geometry
        if g < model.robot_count and type(shape) is not coal.Capsule:
            return None
        segment = _segment(shape, obj.placement)
        if segment is None:
            return None
        body = int(obj.parentJoint)
        highest = max(highest, body)
        at = HEADER + GEOMETRY_SIZE * g
        array[at] = body
        array[at + 1 : at + GEOMETRY_SIZE] = segment
    array[0], array[1], array[2], array[3] = count, len(model.pairs), detection_distance, highest
    array[HEADER + GEOMETRY_SIZE * count :] = pairs
    array.setflags(write=False)
    return CapsuleScene(model, array, np.array([-1.0, np.inf]))


__all__ = ["CapsuleScene", "capsule_scene"]
