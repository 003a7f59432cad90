"""Over Zenoh: serve drives the simulated robot toward a pose it cannot reach; the arm rests.

The goal is inside serve's default envelope (within the arm's reach of the base) but, with its
orientation, out of reach: the tool pointing back at the base from 97% of the reach. Judged on
the commands serve publishes (the robot's own input), by count, not by time.

Before `Damping.nested` and `Damping.time` (taskctl/control/solvers/assemble.py) this goal
alternated at up to v_max on ur5 (joints 2-4, the elbow flipping through straight), with and
without a 20 rad/s² acceleration limit: serve reads a state one or two ticks old, and the
damping then allowed per-tick gains up to 1 (tests/taskctl/test_settle.py, the same goal with
the state late in process).
"""

from __future__ import annotations

import numpy as np
import pytest
from _taskctl_net import ROBOTS, PlainClient, Procs, free_endpoint, quat_xyzw, wait_until

pytestmark = pytest.mark.slow  # real processes over Zenoh: CI's second step

WINDOW = 500
"""Commands judged at the end (1 s at serve's 500 Hz)."""
SETTLE = 6000
"""Commands after the goal before judging (12 s at 500 Hz; the history keeps 5000)."""


def tool_back_at_the_base(fraction: float) -> dict[str, list[float]]:
    """A goal at `fraction` of the reach straight out along x, the tool's z toward the base."""
    reach = 1.193 * fraction  # serve's default envelope for ur5 (test_serve checks the figure)
    position = np.array([reach, 0.0, 0.0])
    z = -position / np.linalg.norm(position)
    x = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    return {"position": position.tolist(), "quat_xyzw": quat_xyzw(R)}


@pytest.mark.timeout(300)
def test_out_of_reach_pose_goal_comes_to_rest_over_zenoh(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """After 12 s of commands no joint's commanded q̇ alternates, and it has decayed."""
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint)
    robot = procs.start("robot", str(ROBOTS / "ur5.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint, timeout_s=60.0)  # serve imports slowly on a busy machine
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    command = client.watch("taskctl/ur5/command")
    assert wait_until(lambda: status.get("state") == "idle", 30), serve.output()
    client.put("taskctl/ur5/goal", tool_back_at_the_base(0.97))
    with command.lock:
        start = command.count
    assert wait_until(lambda: command.count - start >= WINDOW, 60), command.count
    with command.lock:  # the first second after the goal (the history keeps only 5000)
        early = [v["qdot"] for _, v in list(command.history)[-(command.count - start) :]]
    first = float(np.max(np.abs(np.array(early))))
    assert wait_until(lambda: command.count - start >= SETTLE, 120), command.count
    with command.lock:
        qdots = np.array([v["qdot"] for _, v in list(command.history)])
    last = qdots[-WINDOW:]
    still = np.abs(last) <= 1e-6
    flips = ((np.sign(last[1:]) != np.sign(last[:-1])) & ~still[1:] & ~still[:-1]).sum(axis=0)
    assert np.all(flips <= 1), f"joints {np.nonzero(flips > 1)[0]} alternate: {flips}"
    assert float(np.max(np.abs(last))) <= 0.1 * first + 1e-6, (first, np.abs(last).max(0))
    assert serve.stop() == 0
    assert robot.stop() == 0
