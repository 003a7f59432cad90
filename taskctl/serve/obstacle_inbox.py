"""The obstacle intake of one robot: decode, build the geometry, hand it to the loop."""

from __future__ import annotations

import math
import threading
import time

from taskctl.control.collision import CollisionLimit, CollisionModel
from taskctl.errors import MessageError
from taskctl.link.obstacle_messages import decode_obstacles
from taskctl.runtime.problems import ProblemLog


class ObstacleInbox:
    """The latest valid obstacle set on one key; written on Zenoh threads, applied by the loop.

    A valid set is turned into a new geometry model on the receiving thread (so the control
    loop never builds one), kept as pending, and swapped into the limit by `apply()` between
    ticks. A bad set is rejected with one reason (status, log); the set in force stays.
    """

    def __init__(self, key: str, problems: ProblemLog, limit: CollisionLimit) -> None:
        self.key = key
        self._problems = problems
        self._limit = limit
        self._lock = threading.Lock()
        self._pending: CollisionModel | None = None
        self.accepted = 0
        self.rejected = 0
        self.last_rejection: str | None = None
        self.last_rejection_at = -math.inf

    def on_payload(self, payload: bytes) -> None:
        """Decode one obstacle set; keep its geometry if valid, else count and report."""
        try:
            obstacles = decode_obstacles(payload, self.key)
        except MessageError as exc:
            text = f"obstacles rejected: {exc}"
            with self._lock:
                self.rejected += 1
                self.last_rejection = text
                self.last_rejection_at = time.perf_counter()
            self._problems.report(self.key, exc.field, text)
            return
        model = self._limit.build(obstacles)
        with self._lock:
            self._pending = model
            self.accepted += 1

    def apply(self) -> bool:
        """Swap a pending set into the limit (call between ticks); True if one was applied."""
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return False
        self._limit.use(pending)
        return True


__all__ = ["ObstacleInbox"]
