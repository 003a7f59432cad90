"""One robot's collision side of `taskctl serve`: the obstacles key and the status entry."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from taskctl.control.collision import ClosestPair, CollisionLimit, CollisionModel
from taskctl.control.collision.scene import capsule_scene, closest_scene, obstacle_scene
from taskctl.link.session import Link
from taskctl.model.configuration import Configuration
from taskctl.runtime.problems import ProblemLog
from taskctl.serve.obstacle_inbox import ObstacleInbox


class CollisionIntake:
    """Subscribes `taskctl/<robot>/obstacles`; applies new sets between ticks; reports.

    configuration: gives the controller's configuration at the latest tick's q (its
    `configuration` property: a fused tick leaves the FK to it), where status measures the
    closest pair.

    limit None (collision avoidance off for this robot): every obstacle set is rejected with
    that reason, so a sender learns why its obstacles have no effect.
    """

    def __init__(
        self,
        link: Link,
        key: str,
        problems: ProblemLog,
        limit: CollisionLimit | None,
        configuration: Callable[[], Configuration],
    ) -> None:
        self.key = key
        self.limit = limit
        self._configuration = configuration
        self._problems = problems
        self._off_lock = threading.Lock()
        self._off_rejected = 0
        self.inbox = None if limit is None else ObstacleInbox(key, problems, limit)
        self._closest: ClosestPair | None = None
        self._recorded_capsules = False
        self._recorded_model: CollisionModel | None = None
        link.subscribe(key, self.on_payload)

    def on_payload(self, payload: bytes) -> None:
        """Hand a set to the inbox, or reject it when collision avoidance is off."""
        if self.inbox is not None:
            self.inbox.on_payload(payload)
            return
        with self._off_lock:
            self._off_rejected += 1
        self._problems.report(
            self.key,
            "<off>",
            f"obstacles rejected: on {self.key!r}: collision avoidance is off for this robot "
            "(serve config: [collision.<robot>] enabled = true)",
        )

    def apply(self) -> None:
        """Swap in a newly received obstacle set (call between ticks)."""
        if self.inbox is not None:
            self.inbox.apply()

    @property
    def last_rejection(self) -> tuple[str | None, float]:
        """The last rejected set's reason and when (perf_counter s)."""
        if self.inbox is None:
            return None, -float("inf")
        with self.inbox._lock:
            return self.inbox.last_rejection, self.inbox.last_rejection_at

    def record(self, recorder: Any, time_s: float) -> None:
        """Hand the recorder what changed: capsules once, a new obstacle set, the closest pair."""
        if self.limit is None:
            return
        scene: dict[str, Any] = {"closest": closest_scene(self._closest)}
        if not self._recorded_capsules:
            scene["capsules"] = capsule_scene(self.limit)
            self._recorded_capsules = True
        model = self.limit.collision_model
        if model is not self._recorded_model:
            scene["obstacles"] = obstacle_scene(model.obstacles)
            self._recorded_model = model
        recorder.log_collision(time_s, scene)

    def status(self) -> dict[str, Any]:
        """The status entry: on/off, closest pair, rows, obstacles in force, set counts."""
        if self.limit is None or self.inbox is None:
            with self._off_lock:
                rejected = self._off_rejected
            return {"enabled": False, "rejected_obstacle_sets": rejected}
        closest = self.limit.closest(self._configuration())  # at the latest tick's q
        self._closest = closest
        inbox = self.inbox
        with inbox._lock:
            accepted, rejected, last = inbox.accepted, inbox.rejected, inbox.last_rejection
        return {
            "enabled": True,
            "closest": None if closest is None else closest.to_dict(),
            "rows": self.limit.rows_last,
            "safety_distance": self.limit.safety_distance,
            "obstacles": [o.name for o in self.limit.obstacles],
            "accepted_obstacle_sets": accepted,
            "rejected_obstacle_sets": rejected,
            "last_rejection": last,
        }


__all__ = ["CollisionIntake"]
