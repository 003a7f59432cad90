"""Link inertials: the ones a robot file gives (checked) and the estimate for the rest.

An inertial is a mass [kg], a centre of mass [m] and an inertia tensor [kg·m²] about the
centre of mass, both in one link's frame. A robot file may give one per DH link (frame i,
the URDF link ``link<i>``). For a link without one, the estimate is the mass of what the
generated URDF draws on that link, taken as solid at ESTIMATE_DENSITY: the joint housing (a
cylinder of radius 1.6 r and length 4 r along a revolute axis, a 2.4 r × 2.4 r × 5 r box
along a prismatic one) and a cylinder of radius r along each segment between successive frame
origins, r being the visual radius (total reach / 40, kept within 5 mm to 4 cm).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

ESTIMATE_DENSITY = 2000.0
"""Density [kg/m³] of the estimate: between aluminium (2700) and an arm's hollow shells."""

Vector3 = tuple[float, float, float]
Inertia6 = tuple[float, float, float, float, float, float]
"""ixx, iyy, izz, ixy, ixz, iyz [kg·m²]."""


@dataclass(frozen=True)
class Inertial:
    """Mass [kg], centre of mass [m] and inertia about it [kg·m²], in the link's frame."""

    mass: float
    com: Vector3
    inertia: Inertia6

    def matrix(self) -> FloatArray:
        """The 3×3 inertia tensor about the centre of mass [kg·m²]."""
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def inertial_problem(mass: float, inertia: Sequence[float]) -> str | None:
    """Why (mass, inertia) is not a rigid body, or None if it is one.

    A rigid body has mass > 0 and an inertia tensor that is positive definite and whose
    principal moments satisfy the triangle inequality (each at most the sum of the others).
    """
    if not (math.isfinite(mass) and mass > 0.0):
        return f"mass must be > 0 kg, got {mass!r}"
    ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in inertia)
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    moments = np.linalg.eigvalsh(tensor)
    if not moments[0] > 0.0:
        return (
            "inertia is not positive definite (principal moments "
            f"{', '.join(f'{m:.6g}' for m in moments)} kg·m²)"
        )
    a, b, c = moments  # ascending: only c <= a + b can fail
    if c > (a + b) * (1.0 + 1e-9):
        return (
            f"inertia violates the triangle inequality: principal moment {c:.6g} exceeds "
            f"{a:.6g} + {b:.6g} kg·m²"
        )
    return None


def cylinder(radius: float, length: float, density: float, pose: FloatArray) -> Inertial:
    """A solid cylinder along z of `pose` (4×4, its centre and axes in the link frame)."""
    mass = density * math.pi * radius * radius * length
    side = mass * (3.0 * radius * radius + length * length) / 12.0
    return _placed(mass, np.diag([side, side, 0.5 * mass * radius * radius]), pose)


def box(size: Vector3, density: float, pose: FloatArray) -> Inertial:
    """A solid box of `size` [m] (x, y, z of `pose`), centred at the origin of `pose`."""
    x, y, z = size
    mass = density * x * y * z
    tensor = np.diag([y * y + z * z, x * x + z * z, x * x + y * y]) * mass / 12.0
    return _placed(mass, tensor, pose)


def _placed(mass: float, tensor: FloatArray, pose: FloatArray) -> Inertial:
    R = pose[:3, :3]
    return _from_matrix(mass, pose[:3, 3], R @ tensor @ R.T)


def _from_matrix(mass: float, com: FloatArray, tensor: FloatArray) -> Inertial:
    t = (tensor + tensor.T) / 2.0
    return Inertial(
        float(mass),
        (float(com[0]), float(com[1]), float(com[2])),
        (
            float(t[0, 0]),
            float(t[1, 1]),
            float(t[2, 2]),
            float(t[0, 1]),
            float(t[0, 2]),
            float(t[1, 2]),
        ),
    )


def combine(parts: Sequence[Inertial]) -> Inertial:
    """One rigid body made of `parts` (all in the same frame): parallel-axis theorem."""
    if not parts:
        raise ValueError("combine needs at least one part")
    mass = sum(p.mass for p in parts)
    com = sum((p.mass * np.array(p.com) for p in parts), np.zeros(3)) / mass
    tensor = np.zeros((3, 3))
    for p in parts:
        d = np.array(p.com) - com
        tensor += p.matrix() + p.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return _from_matrix(mass, com, tensor)


def transformed(inertial: Inertial, pose: FloatArray) -> Inertial:
    """`inertial` given in frame B, expressed in frame A, where pose = ^A T_B (4×4)."""
    R = pose[:3, :3]
    com = R @ np.array(inertial.com) + pose[:3, 3]
    return _from_matrix(inertial.mass, com, R @ inertial.matrix() @ R.T)


__all__ = [
    "ESTIMATE_DENSITY",
    "Inertial",
    "box",
    "combine",
    "cylinder",
    "inertial_problem",
    "transformed",
]
