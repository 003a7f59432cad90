"""Rotation conversions shared by the controller, the CLI, the clients and the recorder.

rpy → quaternion stays a closed form so that `taskctl goal` need not import Pinocchio (about
0.5 s); the quaternion → matrix conversion of the controller uses Pinocchio (Eigen).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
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
    """Rotation matrix of a quaternion (x, y, z, w), normalised first (Pinocchio's Eigen)."""
    x, y, z, w = (float(v) for v in np.asarray(quat_xyzw, dtype=float).reshape(4))
    return np.array(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix())
