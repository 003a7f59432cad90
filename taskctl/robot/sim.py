"""SimulatedRobot: the seed's R,DCL block — integrate q̇, saturate at limits, wrap angles."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from taskctl.errors import TaskDefinitionError
from taskctl.model.robot_model import RobotModel

FloatArray = NDArray[np.float64]

TWO_PI = 2.0 * math.pi


class SimulatedRobot:
    """A kinematic robot: q ← q + q̇·dt, saturated at [lower, upper], revolute angles wrapped.

    Angle wrapping: a revolute joint whose limits span more than one turn (upper − lower > 2π,
    a continuous-like joint such as the UR5's ±2π) is kept in a 2π-wide window, [−π, π] when
    that fits inside its limits (otherwise the window is shifted to the nearest position that
    fits). Every position is reachable inside that window, so the controller never meets the
    far-away ±2π limits and the joint takes the short way round. A joint whose limits span at
    most 2π is never wrapped: wrapping would jump it across a limit; it is only saturated.
    Prismatic joints are only saturated.
    """

    def __init__(self, robot: RobotModel, q0: FloatArray | None = None) -> None:
        self.robot = robot
        self.lower = np.array(robot.lower, dtype=float)
        self.upper = np.array(robot.upper, dtype=float)
        span = self.upper - self.lower
        self.wrapped: NDArray[np.bool_] = np.asarray(robot.revolute, dtype=bool) & (
            span > TWO_PI + 1e-9
        )
        # window [center − π, center + π] inside the limits, as close to [−π, π] as possible
        self._center = np.clip(0.0, self.lower + math.pi, self.upper - math.pi)
        self._q = np.empty(robot.nq)
        self.reset(robot.initial_q if q0 is None else q0)

    def reset(self, q: FloatArray) -> None:
        """Set q [rad or m] (saturated and wrapped like a step)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.nq,) or not np.all(np.isfinite(q)):
            raise TaskDefinitionError(
                f"q must be {self.robot.nq} finite numbers, got {np.asarray(q).tolist()}"
            )
        self._q[:] = self._normalize(q)

    def _normalize(self, q: FloatArray) -> FloatArray:
        out = np.clip(q, self.lower, self.upper)
        if np.any(self.wrapped):
            w = self.wrapped
            c = self._center[w]
            out[w] = c + np.mod(out[w] - c + math.pi, TWO_PI) - math.pi
        return out

    def step(self, qdot: FloatArray, dt: float) -> FloatArray:
        """Integrate q̇ [rad/s or m/s] over dt [s]; return the new q (a copy).

        A q̇ with a non-finite entry is ignored: the robot holds its position.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
        qdot = np.asarray(qdot, dtype=float)
        if qdot.shape != (self.robot.nq,):
            raise TaskDefinitionError(f"qdot has shape {qdot.shape}, expected ({self.robot.nq},)")
        if np.all(np.isfinite(qdot)):
            self._q[:] = self._normalize(self._q + qdot * dt)
        return self._q.copy()

    @property
    def q(self) -> FloatArray:
        """Current joint positions (a copy)."""
        return self._q.copy()

    def within_limits(self, q: FloatArray | None = None) -> bool:
        """True when q (default: the current q) is inside [lower, upper]."""
        x = self._q if q is None else np.asarray(q, dtype=float)
        return bool(np.all(x >= self.lower) and np.all(x <= self.upper))

    def __repr__(self) -> str:
        return f"SimulatedRobot(robot={self.robot.name!r}, q={self._q.tolist()})"
