"""Test arms as URDF text built from standard DH tables (independent of urdf_gen)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]
PI = math.pi

# (d, a, alpha) per joint, standard DH: Rz(q)·Tz(d)·Tx(a)·Rx(alpha)
UR5_DH: list[tuple[float, float, float]] = [
    (0.089159, 0.0, PI / 2),
    (0.0, -0.425, 0.0),
    (0.0, -0.39225, 0.0),
    (0.10915, 0.0, PI / 2),
    (0.09465, 0.0, -PI / 2),
    (0.0823, 0.0, 0.0),
]
UR5_Q0 = [0.0, -1.2, 1.5, -1.8, -1.57, 0.3]
UR5_LIMITS = [(-PI, PI)] * 6

IIWA_DH: list[tuple[float, float, float]] = [
    (0.36, 0.0, -PI / 2),
    (0.0, 0.0, PI / 2),
    (0.42, 0.0, PI / 2),
    (0.0, 0.0, -PI / 2),
    (0.4, 0.0, -PI / 2),
    (0.0, 0.0, PI / 2),
    (0.126, 0.0, 0.0),
]
IIWA_Q0 = [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0]
_DEG = PI / 180
IIWA_LIMITS = [(-a * _DEG, a * _DEG) for a in (170, 120, 170, 120, 170, 120, 175)]

ZROBOT_DH: list[tuple[float, float, float]] = [
    (0.3, 0.0, PI / 2),
    (0.0, 0.4, 0.0),
    (0.0, 0.3, 0.0),
]
ZROBOT_Q0 = [0.0, 0.6, -1.2]
ZROBOT_LIMITS = [(-PI, PI), (-PI / 2, PI), (-2.6, 2.6)]


def dh_urdf(
    name: str,
    dh: list[tuple[float, float, float]],
    limits: list[tuple[float, float]],
    velocity: float = 2.0,
) -> str:
    """URDF of a revolute chain: joint i rotates about z after the fixed part of row i−1."""
    parts = [f'<robot name="{name}">', '  <link name="base_link"/>']
    fixed = (0.0, 0.0, 0.0)  # (d, a, alpha) of the previous row; identity before joint 1
    for i, ((d, a, alpha), (lo, up)) in enumerate(zip(dh, limits, strict=True), start=1):
        pd, pa, palpha = fixed
        parent = "base_link" if i == 1 else f"link{i - 1}"
        parts += [
            f'  <link name="link{i}"/>',
            f'  <joint name="joint{i}" type="revolute">',
            f'    <parent link="{parent}"/><child link="link{i}"/>',
            f'    <origin xyz="{pa} 0 {pd}" rpy="{palpha} 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{lo}" upper="{up}" effort="100" velocity="{velocity}"/>',
            "  </joint>",
        ]
        fixed = (d, a, alpha)
    pd, pa, palpha = fixed
    parts += [
        '  <link name="ee_link"/>',
        '  <joint name="ee_fixed" type="fixed">',
        f'    <parent link="link{len(dh)}"/><child link="ee_link"/>',
        f'    <origin xyz="{pa} 0 {pd}" rpy="{palpha} 0 0"/>',
        "  </joint>",
        "</robot>",
    ]
    return "\n".join(parts)


def dh_forward(dh: list[tuple[float, float, float]], q: FloatArray) -> FloatArray:
    """4×4 end-effector pose by the hand-written standard DH product."""
    T = np.eye(4)
    for (d, a, alpha), theta in zip(dh, q, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        T = T @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return T


def make_arm(
    name: str,
    dh: list[tuple[float, float, float]],
    limits: list[tuple[float, float]],
    q0: list[float],
) -> RobotModel:
    """RobotModel of a DH test arm with end effector `ee_link` and initial q0."""
    return RobotModel.from_urdf(
        dh_urdf(name, dh, limits),
        end_effector_frame="ee_link",
        name=name,
        initial_q=np.array(q0, dtype=float),
    )


def ur5() -> RobotModel:
    """A 6-DOF UR5-like arm (limits ±π)."""
    return make_arm("ur5", UR5_DH, UR5_LIMITS, UR5_Q0)


def iiwa() -> RobotModel:
    """A 7-DOF KUKA iiwa-like arm with its real joint limits."""
    return make_arm("iiwa", IIWA_DH, IIWA_LIMITS, IIWA_Q0)


def zrobot() -> RobotModel:
    """A 3-DOF arm (position only)."""
    return make_arm("zrobot", ZROBOT_DH, ZROBOT_LIMITS, ZROBOT_Q0)
