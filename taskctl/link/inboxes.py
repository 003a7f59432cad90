"""What Zenoh callbacks write and a loop reads: the e-stop latch, the latest joint state."""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

from taskctl.errors import MessageError
from taskctl.link.messages import JointState, decode_estop, decode_joint_state
from taskctl.link.robot_health import decode_health
from taskctl.runtime.clock import MONOTONIC, Clock
from taskctl.runtime.problems import ProblemLog

logger = logging.getLogger(__name__)


class EStopLatch:
    """The e-stop of one robot, written on Zenoh threads: engaged until a valid release.

    Payloads (messages.decode_estop): {"engage": true} engages, {"release": true} releases,
    both with optional "reason" and "source". Anything else (bad JSON, unknown fields,
    {"engage": false}) engages it too: a garbled stop request still stops.
    """

    def __init__(self, key: str, problems: ProblemLog) -> None:
        self.key = key
        self._problems = problems
        self._lock = threading.Lock()
        self.engaged = False
        self.reason: str | None = None
        self.releases = 0

    def on_payload(self, payload: bytes) -> None:
        """Engage or release on one message."""
        try:
            message = decode_estop(payload, self.key)
        except MessageError as exc:
            self._problems.report(self.key, exc.field, f"bad e-stop message engages it: {exc}")
            self._engage(f"engaged by a malformed message ({exc.detail})")
            return
        who = f" by {message.source!r}" if message.source else ""
        why = f": {message.reason}" if message.reason else ""
        if message.engage:
            self._engage(f"engaged{who}{why}")
        else:
            with self._lock:
                was, self.engaged, self.reason = self.engaged, False, None
                self.releases += was
            if was:
                logger.warning("e-stop on %s released%s%s", self.key, who, why)

    def _engage(self, reason: str) -> None:
        with self._lock:
            was, self.engaged = self.engaged, True
            if not was:
                self.reason = reason
        if not was:
            logger.warning("e-stop on %s %s", self.key, reason)

    def latest(self) -> tuple[bool, str | None, int]:
        """(engaged, reason, releases so far)."""
        with self._lock:
            return self.engaged, self.reason, self.releases


class StateInbox:
    """The latest valid joint state and when it arrived (on `clock`, default perf_counter)."""

    def __init__(self, key: str, nq: int, problems: ProblemLog, clock: Clock = MONOTONIC) -> None:
        self.key = key
        self._clock = clock
        self.nq = nq
        self._problems = problems
        self._lock = threading.Lock()
        self.state: JointState | None = None
        self.received_at = -math.inf
        self.rejected = 0

    def on_payload(self, payload: bytes) -> None:
        """Decode one joint state; keep it if valid (q of length nq)."""
        try:
            state = decode_joint_state(payload, self.key, self.nq)
        except MessageError as exc:
            with self._lock:
                self.rejected += 1
            self._problems.report(self.key, exc.field, f"state rejected: {exc}")
            return
        now = self._clock.now()
        with self._lock:
            self.state = state
            self.received_at = now

    def latest(self) -> tuple[JointState | None, float]:
        """(state, arrival time) of the latest valid state."""
        with self._lock:
            return self.state, self.received_at


class HealthInbox:
    """The robot's latest health report (taskctl.link.robot_health), as a JSON object."""

    def __init__(self, key: str, problems: ProblemLog) -> None:
        self.key = key
        self._problems = problems
        self._lock = threading.Lock()
        self.health: dict[str, Any] | None = None

    def on_payload(self, payload: bytes) -> None:
        """Keep one health report if it parses."""
        try:
            health = decode_health(payload, self.key)
        except MessageError as exc:
            self._problems.report(self.key, exc.field, f"robot health ignored: {exc}")
            return
        with self._lock:
            self.health = health

    def latest(self) -> dict[str, Any] | None:
        """The latest health report, None before the first."""
        with self._lock:
            return self.health
