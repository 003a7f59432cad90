"""End to end over Zenoh: `taskctl serve` drives the MuJoCo robot (`taskctl robot --sim mujoco`).

Real subprocesses on loopback; every wait polls a condition with a deadline. Reaching a goal is
checked with a hand-written DH product on the MEASURED q the robot publishes.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, free_endpoint, quat_xyzw, wait_until

pytest.importorskip("mujoco")

REACHED_M = 2e-3
"""A goal counts as reached when FK(measured q) is this close [m]."""


def _distance(arm: DhArm, state: Any, target: np.ndarray[Any, Any]) -> float:
    snapshot = state.snapshot()
    if snapshot is None:
        return math.inf
    return float(np.linalg.norm(arm.position(np.array(snapshot["q"])) - target))


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["velocity", "position"])
def test_serve_reaches_pose_goals_on_the_mujoco_robot(
    procs: Procs, clients: list[PlainClient], interface: str
) -> None:
    """Two UR5 pose goals in turn are reached on the physics robot; its state is measured.

    Through the velocity servo and through the position servo (which follows the robot
    process's integrated position target). The state carries measured q̇ and motor effort,
    the robot's health reports the MuJoCo driver's saturation and tracking error, and the
    robot notes the estimated inertials.
    """
    arm = DhArm(ROBOTS / "ur5.dh")
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint)
    robot = procs.start(
        "robot", str(ROBOTS / "ur5.dh"), "--sim", "mujoco", "--connect", endpoint,
        "--driver-option", f"interface={interface}",
    )  # fmt: skip
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    state = client.watch("taskctl/ur5/state")
    health = client.watch("taskctl/ur5/health")
    assert wait_until(lambda: status.get("robot_alive") is True, 30), robot.output()
    for dq in ([0.2, -0.15, 0.1, 0.1, 0.2, -0.1], [-0.1, 0.1, -0.2, 0.15, -0.1, 0.2]):
        pose = arm.pose(arm.q0 + np.array(dq))
        goal = {"position": pose[:3, 3].tolist(), "quat_xyzw": quat_xyzw(pose[:3, :3])}
        client.put("taskctl/ur5/goal", goal)
        target = pose[:3, 3]

        def reached(target: np.ndarray[Any, Any] = target) -> bool:
            return _distance(arm, state, target) < REACHED_M

        assert wait_until(reached, 60), (
            status.snapshot(),
            robot.output()[-2000:],
        )
    snapshot = state.snapshot()
    assert snapshot is not None
    assert len(snapshot["qdot"]) == 6 and len(snapshot["effort"]) == 6
    assert any(abs(e) > 0.1 for e in snapshot["effort"])  # the motors hold the arm up
    assert wait_until(lambda: (health.snapshot() or {}).get("driver") == "mujoco", 10)
    report = health.snapshot()
    assert report is not None
    assert {"saturation", "tracking_error_q", "tracking_error_qdot"} <= set(
        report["driver_health"]
    )
    assert "no inertial given for any joint: estimated" in robot.output()
    assert serve.stop() == 0
    assert robot.stop() == 0


WATCHDOG_S = 0.1
"""The robot's --watchdog (the default)."""
SETTLE_S = 1.5
"""Stated settling bound [s, robot's clock]: after the watchdog fires, the guard ramps q̇ down
at the acceleration limit (20 rad/s²: under 0.2 s from the UR5's top speed) and the MuJoCo
servo brakes and holds (about 0.1 s at its 50 rad/s bandwidth); 1.5 s leaves several times
that for a robot process starved on a busy machine."""
AT_REST = 1e-2
"""|q̇| [rad/s] under which a joint counts as at rest (the servo's stop threshold is 5e-3)."""


def _max_speed(state: dict[str, Any]) -> float:
    return float(np.max(np.abs(state["qdot"])))


@pytest.mark.slow
def test_watchdog_stops_the_mujoco_arm_when_commands_stop(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Serve paused (SIGSTOP) mid-motion: the measured q̇ is ~0 within watchdog + SETTLE_S.

    Times are the robot's and serve's own stamps on their messages: the last command's stamp
    against the stamp of the first state from which every later state is at rest. The arm
    was moving when the commands stopped, the guard reports the watchdog, the arm stays put.
    """
    arm = DhArm(ROBOTS / "ur5.dh")
    endpoint = free_endpoint()
    robot = procs.start(
        "robot", str(ROBOTS / "ur5.dh"), "--sim", "mujoco", "--listen", endpoint,
        "--watchdog", str(WATCHDOG_S),
    )  # fmt: skip
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--connect", endpoint)
    client = PlainClient(endpoint, timeout_s=60)
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    state = client.watch("taskctl/ur5/state")
    health = client.watch("taskctl/ur5/health")
    command = client.watch("taskctl/ur5/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 30), robot.output()
    assert wait_until(lambda: status.get("state") == "idle", 10), status.snapshot()
    pose = arm.pose(arm.q0 + np.array([0.8, -0.5, 0.6, 0.4, 0.5, -0.5]))
    client.put("taskctl/ur5/goal", {"position": pose[:3, 3].tolist()})
    assert wait_until(lambda: _max_speed(state.snapshot() or {"qdot": [0.0]}) > 0.2, 30)
    serve.signal(signal.SIGSTOP)  # the controller stops sending, its session stays up
    try:
        assert wait_until(lambda: health.get("armed") is False, 20), health.snapshot()
        last_command = command.snapshot()
        assert last_command is not None
        t_last = float(last_command["stamp"])
        settled = _robot_time_to_rest(state, t_last)
        assert wait_until(lambda: settled() is not None, 20), _speeds_after(state, t_last)
        rest = settled()
        assert rest is not None
        t_rest, speed_at_stop = rest
        assert speed_at_stop > 0.05  # it was moving when the commands stopped
        assert t_rest - t_last <= WATCHDOG_S + SETTLE_S, _speeds_after(state, t_last)
        report = health.snapshot()
        assert report is not None and report["stops"].get("watchdog", 0) >= 1, report
        q_rest = np.array(state.snapshot()["q"])  # type: ignore[index]
        count = state.count
        assert wait_until(lambda: state.count > count + 250, 20)  # half a second more
        assert np.max(np.abs(np.array(state.snapshot()["q"]) - q_rest)) < 1e-3  # type: ignore[index]
    finally:
        serve.signal(signal.SIGCONT)
    assert serve.stop() == 0
    assert robot.stop() == 0


def _robot_time_to_rest(state: Any, t_last: float) -> Callable[[], tuple[float, float] | None]:
    """A poll: (stamp of the first state at rest for good, max |q̇| just after t_last), or None.

    None while the arm moves or fewer than 200 states at rest have come.
    """

    def settled() -> tuple[float, float] | None:
        with state.lock:
            after = [v for _, v in state.history if float(v["stamp"]) > t_last]
        if len(after) < 2:
            return None
        moving = [i for i, v in enumerate(after) if _max_speed(v) >= AT_REST]
        first_rest = 0 if not moving else moving[-1] + 1
        if len(after) - first_rest < 200:
            return None
        return float(after[first_rest]["stamp"]), _max_speed(after[0])

    return settled


def _speeds_after(state: Any, t_last: float) -> list[tuple[float, float]]:
    """(stamp − t_last, max |q̇|) of every 25th state after t_last, for a failure message."""
    with state.lock:
        after = [v for _, v in state.history if float(v["stamp"]) > t_last]
    return [(float(v["stamp"]) - t_last, _max_speed(v)) for v in after[::25]]
