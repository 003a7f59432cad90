"""A second SIGINT forces taskctl serve out at once; the zero command still goes out."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, free_endpoint, wait_until

from taskctl.exit_codes import EXIT_FORCED

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step


def _signal_pending(pid: int, sig: int) -> bool:
    """True while `sig` is pending (not yet delivered) for process `pid` (/proc status masks)."""
    masks = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("SigPnd", "ShdPnd"):
            masks[key] = int(value.strip(), 16)
    bit = 1 << (sig - 1)
    return any(mask & bit for mask in masks.values())


def test_a_second_sigint_still_sends_the_zero_command(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Two SIGINTs to a moving serve: it exits 130 and the last command is q̇ = 0 at q.

    At 1 Hz the loop sleeps up to a second before it sees the first SIGINT, so the second one
    arrives first and takes the forced path (which before issue 12 skipped the command).
    """
    endpoint = free_endpoint()
    serve = procs.start(
        "serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint, "--rate", "1", "--fixed-rate"
    )
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    command = client.watch("taskctl/zrobot/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 60), serve.output()
    arm = DhArm(ROBOTS / "zrobot.dh")
    far = arm.pose(np.asarray(arm.q0) + np.array([2.0, -1.5, 1.0]))
    client.put("taskctl/zrobot/goal", {"position": far[:3, 3].tolist()})
    assert wait_until(lambda: any(abs(v) > 1e-3 for v in command.get("qdot", [0])), 60)
    moving_seq = command.get("seq")

    serve.signal(signal.SIGINT)
    deadline = time.monotonic() + 30.0
    while _signal_pending(serve.popen.pid, signal.SIGINT):  # delivered before the second
        assert time.monotonic() < deadline, "the first SIGINT was never delivered"
        time.sleep(0.001)
    serve.signal(signal.SIGINT)

    assert serve.wait(60.0) == EXIT_FORCED, serve.output()
    assert wait_until(lambda: command.get("qdot") == [0.0, 0.0, 0.0], 30), command.snapshot()
    assert command.get("seq") > moving_seq
    assert "Traceback" not in serve.output()
