"""Denavit-Hartenberg transforms and small rigid-transform helpers (numpy, 4×4 homogeneous).

Standard DH: ^{i-1}T_i = Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i).
Modified (Craig) DH: ^{i-1}T_i = Rx(α_{i-1})·Tx(a_{i-1})·Rz(θ_i)·Tz(d_i); a robot file row for
joint i then holds (θ_i, d_i, a_{i-1}, α_{i-1}) in its θ d a α columns.
Units: metres and radians. URDF rpy is fixed-axis XYZ: R = Rz(yaw)·Ry(pitch)·Rx(roll).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def rot_x(angle: float) -> FloatArray:
    """4×4 rotation by `angle` [rad] about x."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_y(angle: float) -> FloatArray:
    """4×4 rotation by `angle` [rad] about y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0, s, 0], [0, 1.0, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def rot_z(angle: float) -> FloatArray:
    """4×4 rotation by `angle` [rad] about z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def translation(x: float, y: float, z: float) -> FloatArray:
    """4×4 translation by (x, y, z) [m]."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_transform(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """Standard DH transform Rz(θ)·Tz(d)·Tx(a)·Rx(α) as a 4×4 array."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def modified_dh_transform(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """Modified (Craig) DH transform Rx(α)·Tx(a)·Rz(θ)·Tz(d) as a 4×4 array."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def xyz_rpy_transform(
    xyz: tuple[float, float, float], rpy: tuple[float, float, float]
) -> FloatArray:
    """4×4 transform of a URDF origin: translation xyz [m], R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    T = rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])
    T[:3, 3] = xyz
    return T


def rpy_from_rotation(R: FloatArray) -> tuple[float, float, float]:
    """Return (roll, pitch, yaw) with Rz(yaw)·Ry(pitch)·Rx(roll) = R, accurate to ~1e-15.

    Pitch and yaw come from the first column; roll is then taken from the residual
    Ry(pitch)ᵀ·Rz(yaw)ᵀ·R, which absorbs any error in yaw near gimbal lock (|pitch| ≈ π/2),
    so the recomposed rotation stays exact even where the angles themselves are ill-defined.
    """
    cp = math.hypot(float(R[0, 0]), float(R[1, 0]))
    pitch = math.atan2(-float(R[2, 0]), cp)
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    M = (rot_y(pitch)[:3, :3].T @ rot_z(yaw)[:3, :3].T) @ R[:3, :3]
    roll = math.atan2(float(M[2, 1] - M[1, 2]), float(M[1, 1] + M[2, 2]))
    return roll, pitch, yaw
