"""The messages taskctl exchanges, as frozen dataclasses; JSON codecs are added below.

Poses are in the robot's base (URDF root) frame, lengths in metres, angles in radians,
times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _zeros3() -> FloatArray:
    return np.zeros(3)


@dataclass(frozen=True)
class Goal:
    """A goal frame for the end effector, with an optional feed-forward twist.

    position: [m], base frame. quat_xyzw: unit quaternion (x, y, z, w) of the goal frame's
    orientation in the base frame; None means orientation is free (alignment is skipped).
    linear_velocity [m/s] and angular_velocity [rad/s]: the goal frame's twist, base frame.
    """

    position: FloatArray
    quat_xyzw: FloatArray | None = None
    linear_velocity: FloatArray = field(default_factory=_zeros3)
    angular_velocity: FloatArray = field(default_factory=_zeros3)
