"""Goal intake off Zenoh's receiving thread: the latest goal per source, no e-stop delayed.

All of a process's subscriber callbacks run on one Zenoh receive thread (taskctl.link.session)
and each takes the interpreter lock. A flood of goals (tens of kHz) handled by a Python callback
would keep that thread and the lock busy and queue the e-stop and state samples behind them.
So goals are not delivered by callback: Zenoh keeps the newest RING_CAPACITY goal samples in a
ring (Link.subscribe_latest, dropping the oldest without the lock), and a worker thread drains
it every POLL_S (at most RING_CAPACITY samples at a time, about 3.5 µs each: a flood costs the
worker CPU in proportion to its rate, bounded).

Of the goals drained, the worker keeps the latest of each source (the goal's `source` field,
read without decoding the rest: messages.peek_goal_source; goals without one share the
anonymous slot, unreadable payloads one of their own) and hands those to the GoalInbox in
arrival order: the envelope, then the rate limit, then the goal in force (the last accepted).
So a sender's goals are superseded only by its own newer goals (counted in `superseded`), and
a flood of invalid goals from one source costs one decode per poll and cannot shut out another
source's valid goal. What a flood can still do: push more than RING_CAPACITY goals into the
ring between two polls (then Zenoh drops the oldest, whatever their source), and, if its goals
are valid, replace the goal in force after the other sender's (the latest accepted goal wins);
see docs/security.md.
"""

from __future__ import annotations

import threading

from taskctl.errors import MessageError
from taskctl.link.messages import peek_goal_source
from taskctl.link.ring import LatestSamples
from taskctl.runtime.realtime import name_this_thread
from taskctl.serve.goal_inbox import GoalInbox

RING_CAPACITY = 1024
"""Goal samples Zenoh keeps between two polls (of all sources; beyond: the oldest dropped)."""

POLL_S = 0.001
"""The worker drains the ring this often [s]."""

ANONYMOUS = ""
"""The slot of goals without a `source` (a source name has at least one character)."""

UNREADABLE = "\x00unreadable"
"""The slot of payloads whose source cannot be read (not printable: no valid source)."""


def source_slot(payload: bytes) -> str:
    """The intake slot of one goal payload: its source, ANONYMOUS or UNREADABLE."""
    try:
        source = peek_goal_source(payload)
    except MessageError:
        return UNREADABLE
    return ANONYMOUS if source is None else source


SLOT_CACHE_SIZE = 256
"""Payloads whose slot latest_per_source remembers (a flood repeats its bytes: one dict lookup,
about 0.1 µs, instead of a 0.7 µs peek)."""


def latest_per_source(payloads: list[bytes], cache: dict[bytes, str] | None = None) -> list[bytes]:
    """The last payload of each slot (source_slot), in the order those last ones arrived.

    `cache` (payload → slot, up to SLOT_CACHE_SIZE entries, then emptied) skips the peek for
    payloads seen before.
    """
    last: dict[str, tuple[int, bytes]] = {}
    for index, payload in enumerate(payloads):
        slot = None if cache is None else cache.get(payload)
        if slot is None:
            slot = source_slot(payload)
            if cache is not None:
                if len(cache) >= SLOT_CACHE_SIZE:
                    cache.clear()
                cache[payload] = slot
        last[slot] = (index, payload)
    return [payload for _, payload in sorted(last.values(), key=lambda item: item[0])]


class GoalQueue:
    """A worker thread that feeds the latest goal of each source from a ring to a GoalInbox."""

    def __init__(self, inbox: GoalInbox, ring: LatestSamples, name: str) -> None:
        self.inbox = inbox
        self._ring = ring
        self._stop = threading.Event()
        self._slots: dict[bytes, str] = {}
        self.received = 0
        self.superseded = 0
        self._thread = threading.Thread(target=self._run, name=f"goals-{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        name_this_thread(self._thread.name)  # goals-<robot>: found by name, e.g. in benchmarks
        while not self._stop.wait(POLL_S):
            payloads = self._ring.drain(RING_CAPACITY)
            if not payloads:
                continue
            latest = latest_per_source(payloads, self._slots)
            self.received += len(payloads)
            self.superseded += len(payloads) - len(latest)
            for payload in latest:
                self.inbox.on_payload(payload)

    @property
    def thread_id(self) -> int | None:
        """The worker thread's native id (for its scheduling policy)."""
        return self._thread.native_id

    def close(self) -> None:
        """Stop the worker (a daemon thread: shutdown does not wait for it beyond 0.1 s)."""
        self._stop.set()
        self._thread.join(0.1)
