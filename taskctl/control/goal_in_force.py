"""GoalInForce: the goal the task stacks track, handed to their tasks when it changes."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
from numpy.typing import NDArray

from taskctl.control.goal import Goal
from taskctl.control.task_stack import BuiltStack
from taskctl.model.rotations import quat_xyzw_to_matrix

FloatArray = NDArray[np.float64]


class GoalInForce:
    """The latest goal: compared by identity first (Goal is frozen), then by value.

    key: the goal's value as bytes (a new tuple object whenever the goal changes by value;
    None: none yet); position [m], base frame; moving: it has a feed-forward velocity.
    """

    def __init__(self) -> None:
        self.key: tuple[bytes | None, ...] | None = None
        self.goal: Goal | None = None
        self.position: FloatArray = np.zeros(3)
        self.moving = False

    def forget(self) -> None:
        """The next `set` hands its goal to the tasks whatever it is (a new stack came in)."""
        self.goal = self.key = None

    def set(self, goal: Goal, stacks: Callable[[], Iterable[BuiltStack]]) -> bool:
        """Take `goal`; True when it changed by value (then every stack's tasks have it)."""
        if goal is self.goal:
            return False
        self.goal = goal
        pos = np.asarray(goal.position, dtype=float)
        quat = None if goal.quat_xyzw is None else np.asarray(goal.quat_xyzw, dtype=float)
        lin = np.asarray(goal.linear_velocity, dtype=float)
        ang = np.asarray(goal.angular_velocity, dtype=float)
        key = (
            pos.tobytes(),
            None if quat is None else quat.tobytes(),
            lin.tobytes(),
            ang.tobytes(),
        )
        if key == self.key:
            return False
        rotation = None if quat is None else quat_xyzw_to_matrix(quat)
        for stack in stacks():
            if stack.distance is not None:
                stack.distance.set_target(pos, goal.linear_velocity)
            if stack.alignment is not None and rotation is not None:
                stack.alignment.set_target(rotation, goal.angular_velocity)
        self.key = key
        self.position = pos.copy()
        self.moving = bool(lin.any() or ang.any())
        return True
