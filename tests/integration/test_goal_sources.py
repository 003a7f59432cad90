"""The goal intake keeps the latest goal per source (taskctl.serve.goal_queue), over Zenoh.

A real Zenoh session plays serve's side (Link.subscribe_latest + GoalQueue + GoalInbox with an
envelope); other sessions flood it with invalid goals and send one valid goal.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest
from _taskctl_net import free_endpoint, wait_until

from taskctl.link.session import Link, LinkSettings
from taskctl.runtime.problems import ProblemLog
from taskctl.serve.envelope import Box, Envelope, GoalRateLimiter
from taskctl.serve.goal_inbox import GoalInbox
from taskctl.serve.goal_queue import (
    ANONYMOUS,
    RING_CAPACITY,
    UNREADABLE,
    GoalQueue,
    latest_per_source,
    source_slot,
)

KEY = "taskctl/r1/goal"
ENVELOPE = Envelope(box=Box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0)))
OUTSIDE = json.dumps({"position": [2.0, 0.0, 0.5], "source": "flooder"}).encode()
GARBAGE = b'{"position": [0.1, 0.1, "x"], "source": "flooder"}'
UNREADABLE_GOAL = b"\xff not json"
VALID_POSITION = [0.1, 0.2, 0.3]
VALID = {"position": VALID_POSITION, "source": "operator"}


def test_source_slots_name_the_source_or_say_anonymous_or_unreadable() -> None:
    """A source is read without validating the rest; no source or no JSON get their slots."""
    assert source_slot(GARBAGE) == "flooder"
    assert source_slot(b'{"position": [0, 0, 0]}') == ANONYMOUS
    assert source_slot(UNREADABLE_GOAL) == UNREADABLE
    assert source_slot(b"[1, 2, 3]") == UNREADABLE
    assert source_slot(b'{"source": 7}') == UNREADABLE
    assert source_slot(b" " * (64 * 1024 + 1)) == UNREADABLE


def test_latest_per_source_keeps_each_sources_last_in_arrival_order() -> None:
    """a1 b1 a2 x c1 b2 → x, a2, c1, b2: one per slot, ordered by when that last one came."""
    a1, a2 = b'{"source": "a", "n": 1}', b'{"source": "a", "n": 2}'
    b1, b2 = b'{"source": "b", "n": 1}', b'{"source": "b", "n": 2}'
    c1 = b'{"n": 1}'
    assert latest_per_source([a1, b1, UNREADABLE_GOAL, a2, c1, b2]) == [
        UNREADABLE_GOAL,
        a2,
        c1,
        b2,
    ]
    assert latest_per_source([]) == []
    cache: dict[bytes, str] = {}
    for _ in range(2):  # the second time every slot comes from the cache: the same answer
        assert latest_per_source([a1, b1, UNREADABLE_GOAL, a2, c1, b2], cache) == [
            UNREADABLE_GOAL,
            a2,
            c1,
            b2,
        ]
    assert cache[a1] == "a" and cache[c1] == ANONYMOUS and cache[UNREADABLE_GOAL] == UNREADABLE


FLOODER = """
import json, sys, time, zenoh
endpoint, key, outside, garbage = sys.argv[1:]
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([endpoint]))
c.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(c) as s:
    pub = s.declare_publisher(key)
    n, period, next_put = 0, 1e-4, time.perf_counter()
    while True:  # 10 kHz, the issue's flood per sender
        pub.put(outside if n % 10 else garbage)
        n += 1
        next_put += period
        if (delay := next_put - time.perf_counter()) > 0.0:
            time.sleep(delay)
        elif delay < -0.01:
            next_put = time.perf_counter()
"""


class _Flood:
    """Another process putting invalid goals (outside the envelope, garbage) at 10 kHz."""

    def __init__(self, endpoint: str) -> None:
        args = [endpoint, KEY, OUTSIDE.decode(), GARBAGE.decode()]
        self.proc = subprocess.Popen([sys.executable, "-c", FLOODER, *args])

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(30.0)


@pytest.fixture
def intake() -> Iterator[tuple[GoalInbox, GoalQueue, str]]:
    endpoint = free_endpoint()
    with Link.open(LinkSettings(listen=(endpoint,)), "listen") as link:
        limiter = GoalRateLimiter(500.0, 100.0, 2000.0, 0.0)
        inbox = GoalInbox(KEY, ProblemLog(), ENVELOPE, limiter)
        queue = GoalQueue(inbox, link.subscribe_latest(KEY, RING_CAPACITY), "r1")
        try:
            yield inbox, queue, endpoint
        finally:
            queue.close()


def test_a_flood_of_invalid_goals_does_not_shut_out_another_sources_valid_goal(
    intake: tuple[GoalInbox, GoalQueue, str],
) -> None:
    """While one session floods invalid goals, another's single valid goal is applied and stays.

    The flood is under way (hundreds rejected) before the goal is sent and goes on after it;
    the invalid goals cost no rate (the envelope runs first) and never replace the goal.
    """
    inbox, queue, endpoint = intake
    flood = _Flood(endpoint)
    sender = Link.open(LinkSettings(connect=(endpoint,)), "connect", wait_s=15.0)
    try:
        assert wait_until(lambda: inbox.envelope_rejected > 200, 30), inbox.envelope_rejected
        received = queue.received
        sender.put(KEY, json.dumps(VALID).encode(), reliable=True)
        assert wait_until(lambda: inbox.latest() is not None, 30), (
            queue.received,
            queue.superseded,
        )
        goal = inbox.latest()
        assert goal is not None and goal.source == "operator"
        assert np.allclose(goal.position, VALID_POSITION)
        assert inbox.accepted == 1 and inbox.rate_limited == 0
        rejected = inbox.rejected
        assert wait_until(lambda: inbox.rejected > rejected + 20, 60)  # the flood went on
        assert inbox.latest() is goal and inbox.accepted == 1
        assert queue.received > received and queue.superseded > 0
    finally:
        sender.close()
        flood.close()
