"""A StateInbox fed by a Zenoh ring: each read takes the newest valid state, stamped then."""

from __future__ import annotations

from collections import deque
from types import SimpleNamespace

import numpy as np
import zenoh
from _clock import ManualClock

from taskctl.link.inboxes import STATE_RING_CAPACITY, StateInbox
from taskctl.link.messages import JointState, encode_joint_state
from taskctl.link.ring import LatestSamples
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


def _state(value: float) -> bytes:
    return encode_joint_state(JointState(q=np.full(3, value), stamp=1.0))


def test_each_read_takes_the_newest_valid_state_and_drops_the_older_ones() -> None:
    """[q=1, q=2, bad] → q=2 at the read's time, 1 rejected, the ring empty; q=1 never kept."""
    clock = ManualClock(start=20.0)
    ring = _Ring()
    inbox = StateInbox("taskctl/arm/state", 3, ProblemLog(), clock)
    inbox.attach(LatestSamples(ring))
    assert inbox.latest() == (None, -np.inf)
    for payload in (_state(1.0), _state(2.0), b'{"q": [0, 0]}'):
        ring.put(payload)
    clock.advance(0.5)
    state, received_at = inbox.latest()
    assert state is not None and state.q.tolist() == [2.0, 2.0, 2.0]
    assert received_at == 20.5 and inbox.rejected == 1 and not ring.samples
    clock.advance(0.25)  # nothing new: the same state, its age grows (serve's watchdog)
    assert inbox.latest() == (state, 20.5)
    ring.put(_state(3.0))
    state, received_at = inbox.latest()
    assert state is not None and state.q[0] == 3.0 and received_at == 20.75


def test_a_read_takes_at_most_the_rings_capacity() -> None:
    """A read drains STATE_RING_CAPACITY samples; the rest wait for the next read."""
    ring = _Ring()
    inbox = StateInbox("taskctl/arm/state", 3, ProblemLog(), ManualClock())
    inbox.attach(LatestSamples(ring))
    for k in range(STATE_RING_CAPACITY + 2):
        ring.put(_state(float(k)))
    state, _ = inbox.latest()
    assert state is not None and state.q[0] == STATE_RING_CAPACITY - 1
    assert len(ring.samples) == 2
    state, _ = inbox.latest()
    assert state is not None and state.q[0] == STATE_RING_CAPACITY + 1
