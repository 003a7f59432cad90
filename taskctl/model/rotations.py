"""Rotation conversions shared by the controller, the CLI, the clients and the recorder."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def rpy_to_quat_xyzw(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Quaternion (x, y, z, w) of R = Rz(yaw)·Ry(pitch)·Rx(roll) (fixed-axis XYZ, URDF) [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def quat_xyzw_to_matrix(quat_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix of a unit quaternion (x, y, z, w); normalises it first."""
    x, y, z, w = (float(v) for v in np.asarray(quat_xyzw, dtype=float).reshape(4))
    norm = math.sqrt(x * x + y * y + z * z + w * w)  # Python floats: a goal change is a tick
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
