"""Bad goals against a running `taskctl serve`: rejected or normalised with a reason in status.

One serve + robot pair for the module. After each bad goal: the reason shows in status, the
loop keeps ticking, and the last valid goal stays in force. Then a flood of 10,000 goals: the
tick rate holds up (loosely), the excess is rate-limited and counted, and the serve process's
memory stays flat. Last, per-source rate limits with a serve of its own.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Proc, Procs, Watch, free_endpoint, wait_until

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

VALID = {"position": [0.05, 0.3, 0.2]}


@dataclass
class Stack:
    """The running serve, the plain client and its status watch."""

    serve: Proc
    client: PlainClient
    status: Watch


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    procs = Procs(tmp_path_factory.mktemp("bad_goals"))
    client: PlainClient | None = None
    try:
        endpoint = free_endpoint()
        serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint)
        procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
        client = PlainClient(endpoint)
        status = client.watch("taskctl/zrobot/status")
        assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
        client.put("taskctl/zrobot/goal", VALID)
        assert wait_until(lambda: status.get("accepted_goals") == 1, 5), status.snapshot()
        yield Stack(serve, client, status)
        assert serve.stop() == 0
    finally:
        if client is not None:
            client.close()
        procs.stop_all()


def put_and_wait_for_rejection(stack: Stack, payload: bytes) -> dict[str, Any]:
    """Put `payload` on goal; return the first status that counts it as rejected."""
    before = stack.status.get("rejected_goals")
    stack.client.put("taskctl/zrobot/goal", payload)
    assert wait_until(lambda: stack.status.get("rejected_goals", 0) > before, 5), (
        stack.status.snapshot()
    )
    snap = stack.status.snapshot()
    assert snap is not None
    return snap


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"this is not json", "not JSON"),
        (b'{"position": [1, 2]}', "field 'position': expected 3 numbers, got 2"),
        (b'{"position": [0.1, NaN, 0.2]}', "not JSON"),
        (b'{"position": [0.1, 0.2, 0.3], "quat_xyzw": [0, 0, 0, 3]}', "field 'quat_xyzw': norm 3"),
        (b'{"position": [0.1, 0.2, 0.3], "speed": 2}', "field 'speed': unknown field"),
        (np.random.default_rng(1).bytes(1 << 20), "larger than the 65536 allowed"),
    ],
    ids=["not-json", "wrong-length", "nan", "non-unit-quaternion", "unknown-field", "1MB-garbage"],
)
def test_bad_goal_is_rejected_with_its_reason_and_the_last_goal_stays(
    stack: Stack, payload: bytes, reason: str
) -> None:
    """The rejection reason names key and field; ticks go on; the valid goal stays in force."""
    tick_before = stack.status.get("tick")
    snap = put_and_wait_for_rejection(stack, payload)
    assert reason in snap["last_rejection"]
    assert "taskctl/zrobot/goal" in snap["last_rejection"]
    assert snap["error"] is not None
    assert snap["goal"]["position"] == pytest.approx(VALID["position"])
    assert snap["state"] in ("tracking", "converged")
    assert wait_until(lambda: stack.status.get("tick") > tick_before + 10, 2)


def test_nearly_unit_quaternion_is_normalised_and_noted(stack: Stack) -> None:
    """A quaternion of norm 1.05 is accepted, normalised, and the note is in status."""
    before = stack.status.get("normalised_goals")
    goal = {"position": VALID["position"], "quat_xyzw": [0.0, 0.0, 0.0, 1.05]}
    stack.client.put("taskctl/zrobot/goal", goal)
    assert wait_until(lambda: stack.status.get("normalised_goals", 0) > before, 5)
    snap = stack.status.snapshot()
    assert snap is not None
    assert "normalised" in snap["last_note"]
    assert snap["goal"]["quat_xyzw"] == pytest.approx([0.0, 0.0, 0.0, 1.0])
    stack.client.put("taskctl/zrobot/goal", VALID)  # back to position-only
    assert wait_until(lambda: stack.status.get("goal", {}).get("quat_xyzw") is None, 5)


def test_flood_of_10000_goals_keeps_rate_and_memory_flat(stack: Stack) -> None:
    """10,000 goals (half garbage) in a burst: ticks go on, RSS stays flat, the last stays.

    serve reads the latest goal of each source once a millisecond (taskctl.serve.goal_queue); the
    others are superseded, in Zenoh's ring or counted in `superseded_goals`.
    """
    status = stack.status
    rss_before = stack.serve.rss_kib()

    def seen() -> int:
        return int(
            status.get("accepted_goals")
            + status.get("rejected_goals")
            + status.get("rate_limited_goals")
            + status.get("superseded_goals")
        )

    seen_before = seen()
    tick_before = status.get("tick")
    good = json.dumps(VALID).encode()
    bad = b'{"position": [1, 2, "x"]}'
    for i in range(10_000):
        stack.client.put("taskctl/zrobot/goal", good if i % 2 else bad)

    def counted() -> int:
        return seen() - seen_before

    assert wait_until(lambda: counted() > 0, 30), counted()
    assert counted() <= 10_000
    # The loop kept running through the burst and after it (its rate is benchmarks' business).
    assert wait_until(lambda: status.get("tick") > tick_before + 100, 60), status.snapshot()
    rss_after = stack.serve.rss_kib()
    assert rss_after - rss_before < 30_000, (rss_before, rss_after)
    snap = status.snapshot()
    assert snap is not None
    assert snap["goal"]["position"] == pytest.approx(VALID["position"])
    assert snap["state"] in ("tracking", "converged")


def test_bad_messages_are_logged_once_per_key_and_field(stack: Stack) -> None:
    """The serve log holds one line per key+field however many bad goals came."""
    log = stack.serve.output()
    lines = [ln for ln in log.splitlines() if "goal rejected" in ln and "field 'position'" in ln]
    assert len(lines) == 1, lines  # wrong length first; the 5,000 flood rejections not again


def test_serve_exits_cleanly_after_the_abuse(stack: Stack, tmp_path: Path) -> None:
    """The daemon still answers its status and is alive after everything above."""
    tick = stack.status.get("tick")
    assert wait_until(lambda: stack.status.get("tick") > tick, 2)
    assert stack.serve.popen.poll() is None


def test_goal_rate_is_limited_per_source(tmp_path: Path) -> None:
    """A flood from source "a" is cut to its burst; source "b" still gets its goal through."""
    arm = DhArm(ROBOTS / "zrobot.dh")
    config = tmp_path / "serve.toml"
    config.write_text(
        f'robots = ["{ROBOTS / "zrobot.dh"}"]\n'
        "goal_rate_hz = 0.01\ngoal_burst = 3\ngoal_total_rate_hz = 100\n"
    )
    procs = Procs(tmp_path)
    client: PlainClient | None = None
    try:
        endpoint = free_endpoint()
        serve = procs.start("serve", "--config", str(config), "--listen", endpoint)
        procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
        client = PlainClient(endpoint)
        status = client.watch("taskctl/zrobot/status")
        assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
        here = arm.position(arm.q0)

        def handled() -> int:
            names = ("rate_limited_goals", "superseded_goals", "accepted_goals")
            return sum(int(status.get(n, 0)) for n in names)

        for i in range(50):  # one at a time, so that serve decodes each (see GoalQueue)
            goal = {"position": (here + np.array([0.001 * i, 0.0, 0.0])).tolist(), "source": "a"}
            client.put("taskctl/zrobot/goal", goal)
            assert wait_until(lambda: handled() >= i + 1, 5), status.snapshot()  # noqa: B023
        accepted = status.get("accepted_goals")
        assert accepted == 3, status.snapshot()  # the burst; 0.01 goals/s refills nothing here
        assert status.get("rate_limited_goals") == 47, status.snapshot()
        b_goal = {"position": (here + np.array([0.0, 0.02, 0.0])).tolist(), "source": "b"}
        client.put("taskctl/zrobot/goal", b_goal)
        assert wait_until(lambda: status.get("accepted_goals") == accepted + 1, 5)
        assert status.get("goal")["position"] == pytest.approx(b_goal["position"])
        superseded = status.get("superseded_goals")
        assert status.get("rate_limited_goals") + accepted + superseded == 50
        log = serve.output()
        assert log.count("over the rate limit") == 1, log  # logged once per source
        assert serve.stop() == 0
    finally:
        if client is not None:
            client.close()
        procs.stop_all()
