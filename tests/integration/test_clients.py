"""One-shot clients against real processes: goal answers, resume, status with nobody serving."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, free_endpoint, wait_until

ARM = DhArm(ROBOTS / "zrobot.dh")

pytestmark = pytest.mark.slow


def test_goal_reports_accepted_then_reached_or_rejected_with_the_reason(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """`goal --wait`: accepted and reached, exit 0; outside the envelope: rejected, exit 1."""
    here = ARM.position(ARM.q0)
    config = tmp_path / "serve.toml"
    config.write_text(
        f'robots = ["{ROBOTS / "zrobot.dh"}"]\n[envelope.zrobot]\n'
        f"workspace_sphere = {{ center = {here.tolist()}, radius = 0.3 }}\n"
    )
    endpoint = free_endpoint()
    serve = procs.start("serve", "--config", str(config), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    health = client.watch("taskctl/zrobot/health")
    assert wait_until(lambda: health.get("epoch") is not None, 30), serve.output()
    target = ARM.position(ARM.q0 + np.array([0.3, 0.2, 0.0]))
    args = ["goal", "zrobot", *map(str, target), "--connect", endpoint, "--timeout", "10"]
    ok = procs.start(*args, "--wait", "30")
    assert ok.wait(60) == 0, ok.output()
    assert "taskctl goal: accepted" in ok.output() and "reached" in ok.output()
    far = (here + np.array([2.0, 0.0, 0.0])).tolist()
    bad = procs.start("goal", "zrobot", *map(str, far), "--connect", endpoint, "--timeout", "10")
    assert bad.wait(60) == 1, bad.output()
    assert "rejected: goal rejected" in bad.output() and "workspace sphere" in bad.output()
    assert serve.stop() == 0


def test_a_non_finite_goal_exits_2_with_one_line(procs: Procs) -> None:
    """NaN or inf in a goal: exit 2, one error line, nothing sent (no endpoint needed)."""
    for args in (["nan", "0", "0"], ["0", "0", "0", "--velocity", "inf", "0", "0"]):
        out = procs.start("goal", "zrobot", *args, "--connect", "tcp/127.0.0.1:9")
        assert out.wait(60) == 2, out.output()
        lines = out.output().strip().splitlines()
        assert len(lines) == 1 and "must be finite numbers" in lines[0], lines


def test_status_of_a_robot_nobody_serves_says_so(procs: Procs, clients: list[PlainClient]) -> None:
    """A router but no serve: `taskctl status` gives up after its 5 s with one line, exit 1."""
    endpoint = free_endpoint()
    procs.start("router", "--listen", endpoint)
    clients.append(PlainClient(endpoint))  # waits until the router listens
    out = procs.start("status", "zrobot", "--connect", endpoint)
    assert out.wait(60) == 1, out.output()
    assert "nobody serves 'zrobot'" in out.output()
