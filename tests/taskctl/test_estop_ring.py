"""E-stop and health from Zenoh rings: read by the loop, every e-stop message in order."""

from __future__ import annotations

import json
from collections import deque
from types import SimpleNamespace

import zenoh

from taskctl.link.inboxes import ESTOP_RING_CAPACITY, EStopLatch, HealthInbox
from taskctl.link.ring import LatestSamples
from taskctl.link.robot_health import RobotHealth, encode_health
from taskctl.runtime.problems import ProblemLog


class _Ring:
    """What Link.subscribe_latest's subscriber does: try_recv the oldest sample, None if empty."""

    def __init__(self) -> None:
        self.samples: deque[SimpleNamespace] = deque()

    def put(self, payload: bytes) -> None:
        bytes_ = SimpleNamespace(to_bytes=lambda: payload)
        self.samples.append(SimpleNamespace(kind=zenoh.SampleKind.PUT, payload=bytes_))

    def try_recv(self) -> SimpleNamespace | None:
        return self.samples.popleft() if self.samples else None


def _estop(**fields: object) -> bytes:
    return json.dumps(fields).encode()


def test_a_read_applies_every_waiting_estop_message_in_arrival_order() -> None:
    """engage(a), release, engage(b) → engaged by b, one release; the ring is emptied."""
    ring = _Ring()
    latch = EStopLatch("taskctl/arm/estop", ProblemLog())
    latch.attach(LatestSamples(ring))
    assert latch.latest() == (False, None, 0)
    ring.put(_estop(engage=True, reason="a"))
    ring.put(_estop(release=True))
    ring.put(_estop(engage=True, reason="b"))
    engaged, reason, releases = latch.latest()
    assert engaged and reason is not None and reason.endswith(": b") and releases == 1
    assert not ring.samples
    ring.put(_estop(release=True))
    assert latch.latest() == (False, None, 2)


def test_a_malformed_message_in_the_ring_engages_and_a_later_release_clears() -> None:
    """b"STOP" engages (fail-safe); the release behind it in the same read releases."""
    ring = _Ring()
    latch = EStopLatch("taskctl/arm/estop", ProblemLog())
    latch.attach(LatestSamples(ring))
    ring.put(b"STOP")
    engaged, reason, _ = latch.latest()
    assert engaged and reason is not None and "malformed" in reason
    ring.put(b"STOP")
    ring.put(_estop(release=True))
    assert latch.latest() == (False, None, 1)


def test_a_read_takes_at_most_the_rings_capacity_in_order() -> None:
    """More than ESTOP_RING_CAPACITY waiting: this read applies the oldest ones, the next the rest.

    (Zenoh's ring itself never holds more than its capacity; this bounds one read's work.)
    """
    ring = _Ring()
    latch = EStopLatch("taskctl/arm/estop", ProblemLog())
    latch.attach(LatestSamples(ring))
    for _ in range(ESTOP_RING_CAPACITY):
        ring.put(_estop(release=True))
    ring.put(_estop(engage=True, reason="last"))
    assert latch.latest()[0] is False and len(ring.samples) == 1
    engaged, reason, _ = latch.latest()
    assert engaged and reason is not None and reason.endswith(": last")


def _health(seq: int, estop: bool) -> bytes:
    health = RobotHealth(robot="arm", seq=seq, stamp=1.0, driver="kinematic", interface="velocity")
    data = json.loads(encode_health(health))
    data["estop"] = estop
    return json.dumps(data).encode()


def test_health_from_a_ring_is_the_newest_report_that_parses() -> None:
    """[seq 1, seq 2, garbage] → seq 2; nothing new: seq 2 stays; None before the first."""
    ring = _Ring()
    inbox = HealthInbox("taskctl/arm/health", ProblemLog())
    inbox.attach(LatestSamples(ring))
    assert inbox.latest() is None
    ring.put(_health(1, False))
    ring.put(_health(2, True))
    ring.put(b"{not json")
    health = inbox.latest()
    assert health is not None and health["seq"] == 2 and health["estop"] is True
    assert not ring.samples
    assert inbox.latest() == health
