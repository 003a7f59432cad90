"""End to end over Zenoh on loopback: `taskctl robot --sim`, `taskctl serve`, `taskctl router`.

Every process is a real subprocess stopped by its test; every session is closed; every wait
polls a condition with a deadline. Goals are put by a plain Zenoh client (_taskctl_net), and
reaching them is checked with a hand-written DH product on the robot's reported q.
"""

from __future__ import annotations

import math
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _taskctl_net import (
    DEPLOY,
    ROBOTS,
    DhArm,
    PlainClient,
    Proc,
    Procs,
    free_endpoint,
    holds_still,
    quat_xyzw,
    rotation_angle,
    wait_until,
)

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

REACHED_M = 2e-3
"""A goal counts as reached when FK(q) is this close [m] (the controller converges to 1e-4)."""


def connect(clients: list[PlainClient], endpoint: str) -> PlainClient:
    client = PlainClient(endpoint)
    clients.append(client)
    return client


def reachable_goal(arm: DhArm, dq: list[float], orientation: bool) -> tuple[dict[str, Any], Any]:
    """A goal at FK(q0 + dq): reachable by construction."""
    pose = arm.pose(arm.q0 + np.array(dq))
    goal: dict[str, Any] = {"position": pose[:3, 3].tolist()}
    if orientation:
        goal["quat_xyzw"] = quat_xyzw(pose[:3, :3])
    return goal, pose


def q_of(state: dict[str, Any] | None) -> np.ndarray[Any, Any]:
    """The state's q, or [nan] before the first state (equal to nothing)."""
    return np.array([math.nan]) if state is None else np.array(state["q"], dtype=float)


def distance_to(arm: DhArm, state: Any, target: np.ndarray[Any, Any]) -> float:
    snapshot = state.snapshot()
    if snapshot is None:
        return math.inf
    return float(np.linalg.norm(arm.position(q_of(snapshot)) - target))


def start_pair(
    procs: Procs, robot_file: Path, endpoint: str, *serve_args: str
) -> tuple[Proc, Proc]:
    serve = procs.start("serve", str(robot_file), "--listen", endpoint, *serve_args)
    robot = procs.start("robot", str(robot_file), "--sim", "--connect", endpoint)
    return serve, robot


# --- end to end ------------------------------------------------------------------------------


def test_goal_from_a_plain_client_is_reached(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """A UR5 goal (position + orientation) put by a plain client is reached: FK(q) matches."""
    arm = DhArm(ROBOTS / "ur5.dh")
    endpoint = free_endpoint()
    serve, robot = start_pair(procs, ROBOTS / "ur5.dh", endpoint)
    client = connect(clients, endpoint)
    status = client.watch("taskctl/ur5/status")
    state = client.watch("taskctl/ur5/state")
    command = client.watch("taskctl/ur5/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    assert wait_until(lambda: status.get("state") == "idle", 5), status.snapshot()
    assert client.alive("taskctl/ur5/alive/controller")
    assert client.alive("taskctl/ur5/alive/robot")

    goal, pose = reachable_goal(arm, [0.15, -0.1, 0.1, 0.1, 0.15, -0.1], orientation=True)
    client.put("taskctl/ur5/goal", goal)
    assert wait_until(lambda: distance_to(arm, state, pose[:3, 3]) < REACHED_M, 30), (
        status.snapshot()
    )
    q = q_of(state.snapshot())
    assert q is not None
    assert rotation_angle(arm.pose(q)[:3, :3], pose[:3, :3]) < 2e-2
    assert wait_until(lambda: status.get("state") == "converged", 10), status.snapshot()
    final = status.snapshot()
    assert final is not None and final["position_error"] < 1e-3
    assert final["goal"]["position"] == pytest.approx(goal["position"])
    assert status.encodings == state.encodings == command.encodings == {"application/json"}
    # no config: the default envelope (the arm's reach, taskctl.serve.default_envelope), said once
    lines = [ln for ln in serve.output().splitlines() if "no envelope configured" in ln]
    assert len(lines) == 1 and "goals within 1.193 m of the base" in lines[0], lines
    assert serve.stop() == 0
    assert robot.stop() == 0


def test_two_robots_through_a_router_each_reach_their_goal(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """Via deploy/router.json5 and deploy/serve.toml, zrobot and ur5 each reach their goal.

    The router config runs in `taskctl router`, the serve config in `taskctl serve` (with the
    endpoint and the recording overridden by flags); recordings are written, and serve says where.
    """
    endpoint = free_endpoint()
    router = procs.start("router", "--config", str(DEPLOY / "router.json5"), "--listen", endpoint)
    record = tmp_path / "two.rrd"
    serve = procs.start(
        "serve", "--config", str(DEPLOY / "serve.toml"), "--connect", endpoint,
        "--record", str(record),
    )  # fmt: skip
    robots = {name: DhArm(ROBOTS / f"{name}.dh") for name in ("zrobot", "ur5")}
    for name in robots:
        procs.start("robot", str(ROBOTS / f"{name}.dh"), "--sim", "--connect", endpoint)
    client = connect(clients, endpoint)
    states = {name: client.watch(f"taskctl/{name}/state") for name in robots}
    statuses = {name: client.watch(f"taskctl/{name}/status") for name in robots}
    for name in robots:

        def alive(n: str = name) -> bool:
            return statuses[n].get("robot_alive") is True

        assert wait_until(alive, 20), serve.output()
    moves = {"zrobot": [0.3, 0.2, 0.0], "ur5": [-0.1, 0.1, -0.1, 0.1, -0.1, 0.1]}
    targets = {}
    for name, arm in robots.items():
        goal, pose = reachable_goal(arm, moves[name], orientation=False)
        client.put(f"taskctl/{name}/goal", goal)
        targets[name] = pose[:3, 3]
    for name, arm in robots.items():

        def at_target(n: str = name, a: DhArm = arm) -> bool:
            return distance_to(a, states[n], targets[n]) < REACHED_M

        reached = wait_until(at_target, 30)
        assert reached, (name, statuses[name].snapshot())
    # Each robot went to its own goal, not the other's.
    assert statuses["zrobot"].get("goal")["position"] == pytest.approx(targets["zrobot"].tolist())
    assert statuses["ur5"].get("goal")["position"] == pytest.approx(targets["ur5"].tolist())
    assert serve.stop() == 0
    for name in robots:
        path = tmp_path / f"two-{name}.rrd"
        assert path.is_file() and path.stat().st_size > 0
        assert f"taskctl serve: recording of {name} written to {path}" in serve.output()
    assert router.stop() == 0


# --- faults ----------------------------------------------------------------------------------


def test_robot_killed_and_restarted_serve_holds_then_resumes(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Killing the robot makes serve hold (status says why); a new robot process resumes."""
    endpoint = free_endpoint()
    serve, robot = start_pair(procs, ROBOTS / "zrobot.dh", endpoint)
    client = connect(clients, endpoint)
    status = client.watch("taskctl/zrobot/status")
    client_goal, _ = reachable_goal(DhArm(ROBOTS / "zrobot.dh"), [0.3, 0.2, 0.0], False)
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    client.put("taskctl/zrobot/goal", client_goal)
    assert wait_until(lambda: status.get("state") in ("tracking", "converged"), 10)
    robot.kill()
    assert wait_until(lambda: status.get("state") == "holding", 5), status.snapshot()
    held = status.snapshot()
    assert held is not None and "old" in held["hold_reason"] and held["error"]
    assert wait_until(lambda: status.get("robot_alive") is False, 5)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    assert wait_until(lambda: status.get("state") in ("tracking", "converged"), 20), (
        status.snapshot()
    )
    assert status.get("robot_alive") is True
    assert serve.stop() == 0


def test_serve_killed_robot_stops_within_the_watchdog(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """After serve is SIGKILLed mid-motion, the robot's watchdog brings q to rest, and it stays."""
    endpoint = free_endpoint()
    procs.start("router", "--listen", endpoint)
    serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--connect", endpoint)
    args = ("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    procs.start(*args, "--watchdog", "0.1")
    client = connect(clients, endpoint)
    status = client.watch("taskctl/zrobot/status")
    state = client.watch("taskctl/zrobot/state")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    goal, _ = reachable_goal(DhArm(ROBOTS / "zrobot.dh"), [1.2, 0.8, 0.0], False)
    client.put("taskctl/zrobot/goal", goal)
    first = q_of(state.snapshot())
    assert wait_until(lambda: not np.allclose(q_of(state.snapshot()), first, atol=1e-3), 10)
    serve.kill()
    # The robot's own watchdog stops it: q comes to rest and stays (counted in states, so a
    # loaded machine only makes this slower; the watchdog's timing is the robot's unit test).
    assert wait_until(lambda: holds_still(state, 50), 60), state.snapshot()


def test_sigterm_publishes_zero_velocity_then_exits_0(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """SIGTERM while moving: the last command has qdot all zero; exit 0."""
    endpoint = free_endpoint()
    serve, robot = start_pair(procs, ROBOTS / "zrobot.dh", endpoint)
    client = connect(clients, endpoint)
    status = client.watch("taskctl/zrobot/status")
    command = client.watch("taskctl/zrobot/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    goal, _ = reachable_goal(DhArm(ROBOTS / "zrobot.dh"), [1.0, 0.8, 0.0], False)
    client.put("taskctl/zrobot/goal", goal)
    assert wait_until(lambda: any(abs(v) > 1e-3 for v in command.get("qdot", [0])), 10)
    serve.signal(signal.SIGTERM)
    rc = serve.wait(60.0)
    assert rc == 0, serve.output()
    assert wait_until(lambda: command.get("qdot") == [0.0, 0.0, 0.0], 1), command.snapshot()
    assert status.get("state") == "stopped"
    assert robot.stop() == 0


def test_startup_failures_exit_2_for_bad_input_and_3_for_a_port_in_use(
    procs: Procs, tmp_path: Path
) -> None:
    """A bad robot file exits 2; a second serve on the same port exits 3 with one line."""
    bad = tmp_path / "bad.dh"
    bad.write_text("3\nnot a dh file\n")
    assert procs.start("serve", str(bad), "--listen", free_endpoint()).wait(20) == 2
    endpoint = free_endpoint()
    first = procs.start("router", "--listen", endpoint)
    client = PlainClient(endpoint)  # waits until the router listens
    client.close()
    second = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint)
    assert second.wait(20) == 3
    lines = [ln for ln in second.output().splitlines() if "error" in ln]
    assert len(lines) == 1 and "cannot open Zenoh session" in lines[0], second.output()
    assert "in use" in lines[0]
    assert first.stop() == 0
