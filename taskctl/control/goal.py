"""The goal of the end-effector tasks: a frame in the base frame and its feed-forward twist."""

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
    source: the sender's self-declared name (1 to MAX_SOURCE_CHARS printable characters), the
    key of its goal rate limit; None: anonymous. Not authenticated (see docs/security.md).
    """

    position: FloatArray
    quat_xyzw: FloatArray | None = None
    linear_velocity: FloatArray = field(default_factory=_zeros3)
    angular_velocity: FloatArray = field(default_factory=_zeros3)
    source: str | None = None
