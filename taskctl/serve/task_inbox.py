"""The task-stack intake of one robot: decode, build against the robot, hand it to the loop."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from taskctl.control.controller import Controller
from taskctl.control.task_stack import BuiltStack, build_stack
from taskctl.errors import MessageError
from taskctl.link.session import Link
from taskctl.link.task_messages import decode_tasks
from taskctl.runtime.problems import ProblemLog


class TaskInbox:
    """The latest valid task stack on `taskctl/<robot>/tasks`; applied by the loop between ticks.

    A message is decoded and its stack built (tasks checked against the robot: frames, joints,
    lengths, limits) on the receiving Zenoh thread, so the control loop never builds one; the
    newest valid stack is kept as pending and handed to the controller by `apply()` between
    ticks (where it ramps in, taskctl.control.stack_ramp). A bad message is rejected with one
    reason (status `task_stack.last_rejection` and `error`, the log once per field); the stack
    in force stays.
    """

    def __init__(
        self, link: Link | None, key: str, problems: ProblemLog, controller: Controller
    ) -> None:
        self.key = key
        self._problems = problems
        self._controller = controller
        self._robot = controller.robot
        self._caps = (controller.max_linear_velocity, controller.max_angular_velocity)
        self._lock = threading.Lock()
        self._pending: BuiltStack | None = None
        self.accepted = 0
        self.rejected = 0
        self.last_rejection: str | None = None
        self.last_rejection_at = -math.inf
        if link is not None:
            link.subscribe(key, self.on_payload)

    def on_payload(self, payload: bytes) -> None:
        """Decode and build one stack; keep it if valid, else count and report the reason."""
        try:
            spec = decode_tasks(payload, self.key)
            linear, angular = self._caps
            stack = build_stack(
                self._robot, spec, max_linear_velocity=linear, max_angular_velocity=angular
            )
        except MessageError as exc:
            error = exc if exc.key else MessageError(exc.field, exc.detail, key=self.key)
            text = f"task stack rejected: {error}"
            with self._lock:
                self.rejected += 1
                self.last_rejection = text
                self.last_rejection_at = time.perf_counter()
            self._problems.report(self.key, error.field, text)
            return
        with self._lock:
            self._pending = stack
            self.accepted += 1

    def apply(self) -> bool:
        """Hand a pending stack to the controller (call between ticks); True if one was."""
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return False
        self._controller.set_stack(pending)
        return True

    def last_rejection_and_time(self) -> tuple[str | None, float]:
        """The last rejected stack's reason and when (perf_counter s)."""
        with self._lock:
            return self.last_rejection, self.last_rejection_at

    def status(self) -> dict[str, Any]:
        """The status entry: the stack in force (see StackRamp.status) and the message counts."""
        with self._lock:
            accepted, rejected, last = self.accepted, self.rejected, self.last_rejection
        out = self._controller.ramp.status()
        out.update(accepted_stacks=accepted, rejected_stacks=rejected, last_rejection=last)
        return out


__all__ = ["TaskInbox"]
