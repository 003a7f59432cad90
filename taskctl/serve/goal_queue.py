"""Goal intake off Zenoh's receiving thread, so that no goal traffic delays an e-stop.

All of a process's subscriber callbacks run on one Zenoh receive thread (taskctl.link.session)
and each takes the interpreter lock. A flood of goals (tens of kHz) handled by a Python callback
would keep that thread and the lock busy and queue the e-stop and state samples behind them.
So goals are not delivered by callback: Zenoh keeps the newest RING_CAPACITY goal samples in a
ring (Link.subscribe_latest, dropping older ones without the lock), and a worker thread takes
the newest one every POLL_S, decodes and checks it (GoalInbox.on_payload). The goals that a
newer one superseded in between are dropped undecoded and counted (`superseded`). A sender
that streams goals loses only intermediate ones; under a flood from others a single goal may be
superseded too (by the flooder's, not yet known to be invalid): see docs/security.md.
"""

from __future__ import annotations

import threading

from taskctl.link.ring import LatestSamples
from taskctl.serve.goal_inbox import GoalInbox

RING_CAPACITY = 16
"""Goal samples Zenoh keeps for the worker (newest first out of the ring)."""

POLL_S = 0.001
"""The worker looks at the ring this often [s]: at most 1/POLL_S goal decodes a second."""


class GoalQueue:
    """A worker thread that feeds the newest goal of a ring to a GoalInbox."""

    def __init__(self, inbox: GoalInbox, ring: LatestSamples, name: str) -> None:
        self.inbox = inbox
        self._ring = ring
        self._stop = threading.Event()
        self.received = 0
        self.superseded = 0
        self._thread = threading.Thread(target=self._run, name=f"goals-{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(POLL_S):
            payloads = self._ring.drain()
            if not payloads:
                continue
            self.received += len(payloads)
            self.superseded += len(payloads) - 1
            self.inbox.on_payload(payloads[-1])

    def close(self) -> None:
        """Stop the worker (a daemon thread: shutdown does not wait for it beyond 0.1 s)."""
        self._stop.set()
        self._thread.join(0.1)
