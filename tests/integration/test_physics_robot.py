"""End to end over Zenoh: `taskctl serve` drives the MuJoCo robot (`taskctl robot --sim mujoco`).

Real subprocesses on loopback; every wait polls a condition with a deadline. Reaching a goal is
checked with a hand-written DH product on the MEASURED q the robot publishes.
"""

from __future__ import annotations

import math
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
def test_serve_reaches_pose_goals_on_the_mujoco_robot(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Two UR5 pose goals in turn are reached on the physics robot; its state is measured.

    The state carries measured q̇ and motor effort, the robot's health reports the MuJoCo
    driver's saturation and tracking error, and the robot notes the estimated inertials.
    """
    arm = DhArm(ROBOTS / "ur5.dh")
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint)
    robot = procs.start("robot", str(ROBOTS / "ur5.dh"), "--sim", "mujoco", "--connect", endpoint)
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
