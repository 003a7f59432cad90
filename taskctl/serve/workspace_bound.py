"""A goal's feed-forward velocity, bounded so that it never carries the end effector outside.

The envelope checks a goal's position when the goal arrives (taskctl.serve.envelope); its
feed-forward linear velocity v is not a position. The controller's task velocity is
ẋ* = gain·(p_goal − p) + v: the feedback term points from the end effector p toward a goal
inside the workspace, which is convex, so it never points out of it; v can. So every tick
serve bounds v at the measured p: each face of the box, and the sphere, may be approached at
most at the speed that reaches it in HORIZON_TICKS ticks, and not at all once p is on or
beyond it (the outward component is cut, the tangential part kept: the end effector slides
along the wall); a last uniform scaling makes p + v·horizon lie inside. With
2·gain·dt <= 1, p + dt·ẋ* = ½(p + 2dt·gain·e) + ½(p + 2dt·v) is then a mean of two points of
the workspace. The solver realises J·q̇ = ẋ* to first order only (curvature, priorities,
limits): the test measures how far outside the end effector gets (tests/taskctl/
test_workspace_bound.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.serve.envelope import Envelope

FloatArray = NDArray[np.float64]

HORIZON_TICKS = 2.0
"""v may bring the end effector to the workspace's boundary in this many ticks, not sooner."""


def inside(envelope: Envelope, p: FloatArray) -> bool:
    """True when p [m, base frame] is in the envelope's box and sphere (those given)."""
    box, sphere = envelope.box, envelope.sphere
    if box is not None and not box.contains(p):
        return False
    return sphere is None or sphere.distance(p) <= sphere.radius


def bound_velocity(envelope: Envelope, p: FloatArray, v: FloatArray, horizon: float) -> FloatArray:
    """The velocity v [m/s] without what would carry p [m] outside within `horizon` [s].

    Per box face and for the sphere: the outward component is at most (distance to the
    boundary) / horizon, zero on or beyond it; then, if p is inside but p + v·horizon is not
    (the cuts interact at corners), v is scaled down until it is.
    """
    v = np.array(v, dtype=float)
    box, sphere = envelope.box, envelope.sphere
    for _ in range(2):  # the box's and the sphere's cuts can each undo a little of the other's
        if box is not None:
            lower, upper = np.asarray(box.lower), np.asarray(box.upper)
            v = np.minimum(v, np.maximum(upper - p, 0.0) / horizon)
            v = np.maximum(v, np.minimum(lower - p, 0.0) / horizon)
        if sphere is not None:
            r = p - np.asarray(sphere.center)
            d = float(np.linalg.norm(r))
            if d > 0.0:
                n = r / d
                allowed = max(sphere.radius - d, 0.0) / horizon
                outward = float(v @ n)
                if outward > allowed:
                    v = v - (outward - allowed) * n
    if inside(envelope, p) and not inside(envelope, p + v * horizon):
        low, high = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if inside(envelope, p + mid * v * horizon) else (low, mid)
        v = low * v
    return v


class FeedForwardBound:
    """Bounds each goal's feed-forward velocity at the end effector's measured position.

    `apply(goal, q)` returns the goal unchanged when it has no linear feed-forward or the
    envelope has no workspace, else a copy whose linear_velocity is bound_velocity's (counted
    in `bounded` when that cut anything). Forward kinematics on a Data of its own (a few µs).
    """

    def __init__(self, robot: RobotModel, envelope: Envelope, dt: float) -> None:
        self._model = robot.model
        self._data = robot.model.createData()
        self._frame = robot.end_effector_id
        self.envelope = envelope
        self.horizon = HORIZON_TICKS * dt
        self.active = envelope.box is not None or envelope.sphere is not None
        self.bounded = 0

    def end_effector_position(self, q: FloatArray) -> FloatArray:
        """The end-effector frame's origin at q [m, base frame]."""
        pin.forwardKinematics(self._model, self._data, np.asarray(q, dtype=float))
        return np.array(pin.updateFramePlacement(self._model, self._data, self._frame).translation)

    def apply(self, goal: Goal | None, q: FloatArray) -> Goal | None:
        """The goal to hand to the controller this tick (see the class)."""
        if goal is None or not self.active or not goal.linear_velocity.any():
            return goal
        p = self.end_effector_position(q)
        v = bound_velocity(self.envelope, p, goal.linear_velocity, self.horizon)
        if np.array_equal(v, goal.linear_velocity):
            return goal
        self.bounded += 1
        return replace(goal, linear_velocity=v)

    def __repr__(self) -> str:
        return f"FeedForwardBound(envelope={self.envelope!r}, horizon={self.horizon})"
