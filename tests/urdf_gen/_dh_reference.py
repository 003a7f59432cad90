"""Reference kinematics written independently of urdf_gen: explicit Rz, Tz, Tx, Rx matrices."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]


def Rz(t: float) -> FloatArray:
    """Rotation about z by t [rad]."""
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def Ry(t: float) -> FloatArray:
    """Rotation about y by t [rad]."""
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]], dtype=float)


def Rx(t: float) -> FloatArray:
    """Rotation about x by t [rad]."""
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)


def Tz(d: float) -> FloatArray:
    """Translation along z by d [m]."""
    T = np.eye(4)
    T[2, 3] = d
    return T


def Tx(a: float) -> FloatArray:
    """Translation along x by a [m]."""
    T = np.eye(4)
    T[0, 3] = a
    return T


def Txyz(x: float, y: float, z: float) -> FloatArray:
    """Translation by (x, y, z) [m]."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def origin(xyz: Sequence[float], rpy: Sequence[float]) -> FloatArray:
    """A URDF <origin>: Txyz · Rz(yaw) · Ry(pitch) · Rx(roll)."""
    return Txyz(*xyz) @ Rz(rpy[2]) @ Ry(rpy[1]) @ Rx(rpy[0])


def link_step(convention: str, theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """^{i-1}T_i: standard Rz(θ)Tz(d)Tx(a)Rx(α) or modified Rx(α)Tx(a)Rz(θ)Tz(d)."""
    if convention == "standard":
        return Rz(theta) @ Tz(d) @ Tx(a) @ Rx(alpha)
    return Rx(alpha) @ Tx(a) @ Rz(theta) @ Tz(d)


def dh_frames(rf: RobotFile, q: Sequence[float]) -> tuple[list[FloatArray], FloatArray]:
    """World poses of DH frames 1..n and of the end effector at q (q replaces θ or d)."""
    T = np.eye(4) if rf.base is None else np.array(rf.base, dtype=float)
    frames = []
    for joint, qi in zip(rf.joints, q, strict=True):
        row = joint.dh
        theta, d = (qi, row.d) if joint.type == "revolute" else (row.theta, qi)
        T = T @ link_step(rf.convention, theta, d, row.a, row.alpha)
        frames.append(T)
    ee = rf.end_effector
    T = T @ link_step(rf.convention, ee.theta, ee.d, ee.a, ee.alpha)
    if rf.tool is not None:
        T = T @ np.array(rf.tool, dtype=float)
    return frames, T
