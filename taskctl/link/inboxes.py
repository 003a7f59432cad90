"""What Zenoh delivers and a loop reads: the e-stop latch, the latest joint state and health.

Each can be fed by a callback (`on_payload`) or by a ring (`attach`: Link.subscribe_latest),
which the reading loop drains itself: serve's control loop reads all three from rings at every
tick, so Zenoh's receiving thread runs no Python (needs no interpreter lock, never waits for
the loop or the goal worker) to deliver an e-stop, and the e-stop takes effect at the next
tick.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import TYPE_CHECKING, Any

from taskctl.errors import MessageError
from taskctl.link.messages import JointState, decode_estop, decode_joint_state
from taskctl.link.robot_health import decode_health
from taskctl.runtime.clock import MONOTONIC, Clock
from taskctl.runtime.problems import ProblemLog

if TYPE_CHECKING:  # the ring's module imports zenoh; this one need not
    from taskctl.link.ring import LatestSamples

logger = logging.getLogger(__name__)


ESTOP_RING_CAPACITY = 64
"""E-stop samples Zenoh keeps for a ring-fed EStopLatch between two reads (beyond: the oldest
dropped). Every message sets the latch outright (engaged or released), so the newest decide
what it is, whatever was dropped before them."""


class EStopLatch:
    """The e-stop of one robot: engaged until a valid release.

    Payloads (messages.decode_estop): {"engage": true} engages, {"release": true} releases,
    both with optional "reason" and "source". Anything else (bad JSON, unknown fields,
    {"engage": false}) engages it too: a garbled stop request still stops. Fed by
    `on_payload` (a callback), or by a ring (`attach`) that `latest()` drains, every message in
    arrival order, on the caller's thread.
    """

    def __init__(self, key: str, problems: ProblemLog) -> None:
        self.key = key
        self._problems = problems
        self._lock = threading.Lock()
        self._ring: LatestSamples | None = None
        self._read_lock = threading.Lock()
        self.engaged = False
        self.reason: str | None = None
        self.releases = 0

    def attach(self, ring: LatestSamples) -> None:
        """Read e-stop messages from `ring` (of ESTOP_RING_CAPACITY samples) in `latest()`."""
        self._ring = ring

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
        """(engaged, reason, releases so far), after the messages waiting in the ring, if any."""
        ring = self._ring
        if ring is not None:
            with self._read_lock:
                for payload in ring.drain(ESTOP_RING_CAPACITY):
                    self.on_payload(payload)
        with self._lock:
            return self.engaged, self.reason, self.releases


STATE_RING_CAPACITY = 16
"""Joint-state samples Zenoh keeps for a ring-fed StateInbox between two reads (the newest)."""


class StateInbox:
    """The latest valid joint state and when it arrived (on `clock`, default perf_counter).

    Fed by `on_payload` (a callback), or by a ring (`attach`: Link.subscribe_latest, no Python
    on Zenoh's receive thread) that `latest()` reads on the caller's thread: the newest valid
    sample of those in the ring, decoded newest first, its arrival time the time of that read
    (at most a tick late in serve, which reads at the start of every tick). So a state stream
    faster than the loop, or a loop that holds the interpreter lock, never queues samples (and
    the goals and e-stops behind them) in Zenoh's receive thread; older samples in the ring are
    dropped unread (`rejected` counts the invalid ones read).
    """

    def __init__(self, key: str, nq: int, problems: ProblemLog, clock: Clock = MONOTONIC) -> None:
        self.key = key
        self._clock = clock
        self.nq = nq
        self._problems = problems
        self._lock = threading.Lock()
        self._ring: LatestSamples | None = None
        self._read_lock = threading.Lock()
        self.state: JointState | None = None
        self.received_at = -math.inf
        self.rejected = 0

    def attach(self, ring: LatestSamples) -> None:
        """Read states from `ring` (of at most STATE_RING_CAPACITY samples) in `latest()`."""
        self._ring = ring

    def on_payload(self, payload: bytes) -> None:
        """Decode one joint state; keep it if valid (q of length nq)."""
        self._take(payload)

    def _take(self, payload: bytes) -> bool:
        """Keep one payload if it is a valid state (True), else count and report it."""
        try:
            state = decode_joint_state(payload, self.key, self.nq)
        except MessageError as exc:
            with self._lock:
                self.rejected += 1
            self._problems.report(self.key, exc.field, f"state rejected: {exc}")
            return False
        now = self._clock.now()
        with self._lock:
            self.state = state
            self.received_at = now
        return True

    def _read_ring(self, ring: LatestSamples) -> None:
        """The newest valid state of those in the ring, if any (the older ones dropped)."""
        with self._read_lock:
            for payload in reversed(ring.drain(STATE_RING_CAPACITY)):
                if self._take(payload):
                    return

    def latest(self) -> tuple[JointState | None, float]:
        """(state, arrival time) of the latest valid state (read from the ring first, if any)."""
        ring = self._ring
        if ring is not None:
            self._read_ring(ring)
        with self._lock:
            return self.state, self.received_at


HEALTH_RING_CAPACITY = 4
"""Health reports Zenoh keeps for a ring-fed HealthInbox between two reads (the newest)."""


class HealthInbox:
    """The robot's latest health report (taskctl.link.robot_health), as a JSON object.

    Fed by `on_payload` (a callback) or by a ring (`attach`) that `latest()` reads: the newest
    report that parses, the older ones dropped.
    """

    def __init__(self, key: str, problems: ProblemLog) -> None:
        self.key = key
        self._problems = problems
        self._lock = threading.Lock()
        self._ring: LatestSamples | None = None
        self._read_lock = threading.Lock()
        self.health: dict[str, Any] | None = None

    def attach(self, ring: LatestSamples) -> None:
        """Read health reports from `ring` (of HEALTH_RING_CAPACITY samples) in `latest()`."""
        self._ring = ring

    def on_payload(self, payload: bytes) -> bool:
        """Keep one health report if it parses (True), else report it."""
        try:
            health = decode_health(payload, self.key)
        except MessageError as exc:
            self._problems.report(self.key, exc.field, f"robot health ignored: {exc}")
            return False
        with self._lock:
            self.health = health
        return True

    def latest(self) -> dict[str, Any] | None:
        """The latest health report (read from the ring first, if any), None before the first."""
        ring = self._ring
        if ring is not None:
            with self._read_lock:
                for payload in reversed(ring.drain(HEALTH_RING_CAPACITY)):
                    if self.on_payload(payload):
                        break
        with self._lock:
            return self.health
