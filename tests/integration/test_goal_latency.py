"""A goal reaches serve's loop within a few ticks, even behind a stream of joint states.

`taskctl serve` (a real subprocess, at 200 Hz) is fed joint states as fast as one Python
process can put them, and the goal is put on the same Zenoh connection right behind them, as
a router forwarding both would deliver it. Latency is counted in ticks (command seq), never
timed: the first command whose goal epoch counts the new goal must come within GOAL_TICKS
ticks of the last command seen before the put.
"""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import pytest
from _taskctl_net import ROBOTS, PlainClient, Procs, Watch, free_endpoint, wait_until

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

GOAL_TICKS = 5
"""Ticks within which an accepted goal must be in a command (at 200 Hz: 25 ms; its path, Zenoh
→ goal ring → goal worker (polls every 1 ms) → wake → tick, takes about one)."""

STATES_THEN_GOAL = """
import json, sys, threading, time, zenoh
endpoint, robot, nq = sys.argv[1], sys.argv[2], int(sys.argv[3])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([endpoint]))
c.insert_json5("scouting/multicast/enabled", "false")
state = json.dumps({"q": [0.0] * nq, "stamp": time.time()}).encode()
goal = json.dumps({"position": [0.3, 0.2, 0.4], "source": "latency-test"}).encode()
asked = threading.Event()
def read():
    for _ in sys.stdin:
        asked.set()
threading.Thread(target=read, daemon=True).start()
with zenoh.open(c) as s:
    states = s.declare_publisher(f"taskctl/{robot}/state")
    n = 0
    while True:  # as fast as this process can put; the goal behind them on one connection
        states.put(state)
        n += 1
        if asked.is_set():
            asked.clear()
            s.put(f"taskctl/{robot}/goal", goal, congestion_control=zenoh.CongestionControl.BLOCK)
            print("put", n, flush=True)
"""


def _commands(watch: Watch) -> list[dict[str, Any]]:
    with watch.lock:
        return [value for _, value in watch.history]


def test_a_goal_is_in_a_command_within_a_few_ticks_behind_a_stream_of_states(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Goal put right behind a state stream (one connection) → in a command within 5 ticks."""
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint, "--rate", "200")
    client = PlainClient(endpoint)
    clients.append(client)
    command = client.watch("taskctl/ur5/command")
    sender = subprocess.Popen(
        [sys.executable, "-c", STATES_THEN_GOAL, endpoint, "ur5", "6"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert wait_until(lambda: command.count > 50, 20), serve.output()
        started = command.count
        assert wait_until(lambda: command.count > started + 200, 30)  # a second of states
        before = _commands(command)
        assert all(c.get("epoch", 0) == 0 for c in before), before[-1]
        last_seq = int(before[-1]["seq"])
        assert sender.stdin is not None and sender.stdout is not None
        sender.stdin.write("goal\n")
        sender.stdin.flush()
        assert sender.stdout.readline().startswith("put")

        def applied() -> list[int]:
            return [int(c["seq"]) for c in _commands(command) if c.get("epoch", 0) >= 1]

        assert wait_until(lambda: bool(applied()), 60), serve.output()[-2000:]
        ticks = min(applied()) - last_seq
        assert 1 <= ticks <= GOAL_TICKS, f"the goal reached a command {ticks} ticks after the put"
    finally:
        sender.kill()
        sender.wait(30.0)
        for pipe in (sender.stdin, sender.stdout):
            if pipe is not None:
                pipe.close()
    assert serve.stop() == 0
