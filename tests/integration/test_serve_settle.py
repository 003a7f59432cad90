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

import json
import threading
import time
from collections import deque

import numpy as np
import pytest
import zenoh
from _taskctl_net import ROBOTS, PlainClient, Procs, free_endpoint, quat_xyzw, wait_until
from numpy.typing import NDArray

from taskctl.model.robot_model import load_robot

FloatArray = NDArray[np.float64]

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


class LateBridge:
    """A robot bridge that applies each command `late` commands after it arrives.

    On every command it integrates the one received `late` commands earlier (q += q̇·dt,
    clipped to the limits) and publishes the state, echoing that command's seq in
    `command_seq` (docs/protocol.md, state) when `echo`. Event-driven, so the state is late by
    `late` commands however loaded the machine is.
    """

    def __init__(
        self, client: PlainClient, robot: str, q0: FloatArray, lower: FloatArray,
        upper: FloatArray, dt: float, late: int, echo: bool = True,
    ) -> None:  # fmt: skip
        self.client, self.key = client, f"taskctl/{robot}"
        self.q, self.lower, self.upper, self.dt = q0.copy(), lower, upper, dt
        self.late, self.echo = late, echo
        self.pending: deque[tuple[int, FloatArray]] = deque()
        self.lock = threading.Lock()
        self.applied: int | None = None
        self.subscriber = client.session.declare_subscriber(f"{self.key}/command", self._on)

    def publish(self) -> bool:
        """Put the current state (with the echo of the latest applied command); True."""
        state: dict[str, object] = {"q": self.q.tolist(), "stamp": time.time()}
        if self.echo and self.applied is not None:
            state["command_seq"] = self.applied
        self.client.put(f"{self.key}/state", state)
        return True

    def _on(self, sample: zenoh.Sample) -> None:
        command = json.loads(bytes(sample.payload.to_bytes()))
        with self.lock:
            self.pending.append((int(command["seq"]), np.array(command["qdot"], dtype=float)))
            if len(self.pending) > self.late:
                seq, qdot = self.pending.popleft()
                self.q = np.clip(self.q + qdot * self.dt, self.lower, self.upper)
                self.applied = seq
            self.publish()

    def close(self) -> None:
        """Stop listening to commands."""
        self.subscriber.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub


LATE = 20
"""Commands a late bridge lags (40 ms at serve's 500 Hz)."""


@pytest.mark.timeout(300)
def test_goal_through_a_late_bridge_comes_to_rest_and_the_delay_is_measured(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """The same goal through a bridge 20 commands late: at rest; status shows the delay.

    Before serve planned over its commands in flight (taskctl/serve/in_flight.py) this goal
    alternated with the state 10 or more ticks late (in process at up to v_max; through serve
    and this bridge, with a damping that followed the delay, 40-99 sign changes a second);
    the bridge's `command_seq` echo tells serve which commands its state lacks.
    """
    robot, _ = load_robot(ROBOTS / "ur5.dh")
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint)
    client = PlainClient(endpoint, timeout_s=60.0)
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    command = client.watch("taskctl/ur5/command")
    bridge = LateBridge(client, "ur5", robot.initial_q, robot.lower, robot.upper, 0.002, LATE)
    try:
        idle = lambda: bridge.publish() and status.get("state") == "idle"  # noqa: E731
        assert wait_until(idle, 30), serve.output()
        client.put("taskctl/ur5/goal", tool_back_at_the_base(0.97))
        with command.lock:
            start = command.count
        assert wait_until(lambda: command.count - start >= WINDOW, 60), command.count
        with command.lock:
            early = [v["qdot"] for _, v in list(command.history)[-(command.count - start) :]]
        first = float(np.max(np.abs(np.array(early))))
        delay = status.get("loop_delay_s")
        assert delay is not None and (LATE + 1) * 0.002 - 1e-9 <= delay <= 1.0, delay
        assert wait_until(lambda: command.count - start >= SETTLE, 120), command.count
        with command.lock:
            qdots = np.array([v["qdot"] for _, v in list(command.history)])
    finally:
        bridge.close()
    last = qdots[-WINDOW:]
    still = np.abs(last) <= 1e-6
    flips = ((np.sign(last[1:]) != np.sign(last[:-1])) & ~still[1:] & ~still[:-1]).sum(axis=0)
    assert np.all(flips <= 1), f"joints {np.nonzero(flips > 1)[0]} alternate: {flips}"
    assert float(np.max(np.abs(last))) <= 0.1 * first + 1e-6, (first, np.abs(last).max(0))
    assert serve.stop() == 0
