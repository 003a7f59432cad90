"""The safety envelope end to end: e-stop, goal workspace and step, recovery into the limits.

Real `taskctl serve` / `taskctl robot --sim` / `taskctl router` subprocesses on loopback, a
plain Zenoh client (_taskctl_net) putting goals and e-stops as docs/protocol.md says.
"""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _taskctl_net import (
    ROBOTS,
    DhArm,
    PlainClient,
    Procs,
    Watch,
    free_endpoint,
    holds_still,
    wait_until,
)

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

ARM = DhArm(ROBOTS / "zrobot.dh")
GOAL = "taskctl/zrobot/goal"
ESTOP = "taskctl/zrobot/estop"


def goal_at(dq: list[float]) -> dict[str, Any]:
    """A reachable goal: the end effector at q0 + dq."""
    return {"position": ARM.position(ARM.q0 + np.array(dq)).tolist()}


def q_now(state: Watch) -> np.ndarray[Any, Any]:
    snap = state.snapshot()
    return np.array([math.nan]) if snap is None else np.array(snap["q"], dtype=float)


def still_for(state: Watch, states: int) -> bool:
    """True when q stays exactly the same over the next `states` joint states (not seconds)."""
    return holds_still(state, states)


def moves(state: Watch, timeout_s: float) -> bool:
    """True when q changes by more than 1e-3 within `timeout_s`."""
    q0 = q_now(state)
    return wait_until(lambda: not np.allclose(q_now(state), q0, atol=1e-3), timeout_s)


def test_estop_latches_a_hold_until_released_and_release_does_not_restart(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Engage: status "estop", q̇ = 0, q still, goals do not move it; release: idle, still."""
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    state = client.watch("taskctl/zrobot/state")
    command = client.watch("taskctl/zrobot/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    client.put(GOAL, goal_at([1.2, 0.8, 0.0]))
    assert moves(state, 10), status.snapshot()

    client.put(ESTOP, {"engage": True, "source": "pendant-1", "reason": "door open"})
    assert wait_until(lambda: status.get("state") == "estop", 2), status.snapshot()
    snap = status.snapshot()
    assert snap is not None and snap["estop"] is True
    assert "pendant-1" in snap["estop_reason"] and "door open" in snap["estop_reason"]
    assert "e-stop" in snap["hold_reason"] and snap["error"]
    assert wait_until(lambda: command.get("qdot") == [0.0, 0.0, 0.0], 1)
    assert still_for(state, 50)
    # Goals and repeated engages while latched change nothing.
    client.put(GOAL, goal_at([-0.8, -0.5, 0.3]))
    client.put(ESTOP, {"engage": True})
    assert wait_until(lambda: status.get("accepted_goals") == 2, 2), status.snapshot()
    assert still_for(state, 50)
    assert status.get("state") == "estop" and "pendant-1" in status.get("estop_reason")

    client.put(ESTOP, {"release": True, "source": "pendant-1"})
    assert wait_until(lambda: status.get("state") == "idle", 2), status.snapshot()
    assert status.get("estop") is False and status.get("estop_reason") is None
    assert status.get("goal") is None
    assert still_for(state, 50)  # no motion restarts by itself
    client.put(GOAL, goal_at([0.3, 0.2, 0.0]))
    assert wait_until(lambda: status.get("state") in ("tracking", "converged"), 5)
    assert moves(state, 10)
    assert serve.stop() == 0


def test_a_malformed_estop_message_engages_the_estop(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Fail-safe: a garbled put on estop stops the robot; its status says it was malformed."""
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    client.put(ESTOP, b"STOP STOP STOP")
    assert wait_until(lambda: status.get("state") == "estop", 2), status.snapshot()
    assert "malformed" in status.get("estop_reason")
    client.put(ESTOP, {"release": True})
    assert wait_until(lambda: status.get("state") == "idle", 2), status.snapshot()
    assert serve.stop() == 0


def test_robot_process_obeys_the_estop_whatever_the_controller_sends(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """A fake lease holder keeps commanding: e-stop stops, release waits, a new epoch moves.

    The robot stops on the e-stop, stays still after the release, and moves again on the
    controller's next goal epoch.
    """
    endpoint = free_endpoint()
    router = procs.start("router", "--listen", endpoint)
    robot = procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    state = client.watch("taskctl/zrobot/state")
    assert wait_until(lambda: state.count > 0, 20), robot.output()
    token = client.session.liveliness().declare_token("taskctl/zrobot/lease/fake")
    stop = threading.Event()
    epoch = [1, time.time()]  # a goal given after the robot started

    def fake_controller() -> None:  # 200 Hz commands of a slow, steady motion
        seq = 0
        while not stop.is_set():
            seq += 1
            q = q_now(state).tolist()
            command = {
                "q": q,
                "qdot": [0.05, -0.05, 0.05],
                "stamp": time.time(),
                "seq": seq,
                "controller": "fake",
                "epoch": epoch[0],
                "epoch_stamp": epoch[1],
            }
            client.put("taskctl/zrobot/command", json.dumps(command).encode(), block=False)
            time.sleep(0.005)

    sender = threading.Thread(target=fake_controller, daemon=True)
    sender.start()
    try:
        assert moves(state, 5)
        client.put(ESTOP, {"engage": True, "reason": "test"})
        assert wait_until(lambda: still_for(state, 30), 60)
        assert still_for(state, 50)
        client.put(ESTOP, {"release": True})
        assert still_for(state, 50)  # supervised resume: the old epoch does not move it
        epoch[:] = [2, time.time()]
        assert moves(state, 5)
    finally:
        stop.set()
        sender.join(5)
        token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub
    assert robot.stop() == 0
    assert router.stop() == 0


def write_config(tmp_path: Path, robot_file: Path, body: str) -> Path:
    path = tmp_path / "serve.toml"
    path.write_text(f'robots = ["{robot_file}"]\n{body}')
    return path


def test_goals_outside_the_envelope_are_rejected_with_the_reason_in_status(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """Outside the box or a step too far: rejected, reason in status, the goal in force stays."""
    here = ARM.position(ARM.q0)
    lower, upper = (here - 0.3).tolist(), (here + 0.3).tolist()
    config = write_config(
        tmp_path,
        ROBOTS / "zrobot.dh",
        f"[envelope.zrobot]\nworkspace_box = {{ lower = {lower}, upper = {upper} }}\n"
        "max_goal_step_m = 0.2\n",
    )
    endpoint = free_endpoint()
    serve = procs.start("serve", "--config", str(config), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    inside = {"position": (here + np.array([0.05, 0.0, 0.0])).tolist()}
    client.put(GOAL, inside)
    assert wait_until(lambda: status.get("accepted_goals") == 1, 5), status.snapshot()
    cases = [
        ((here + np.array([0.0, 0.0, 0.5])).tolist(), "outside the workspace box"),
        ((here + np.array([0.05, 0.25, 0.0])).tolist(), "max_goal_step_m 0.2"),
    ]
    for n, (position, reason) in enumerate(cases, start=1):
        client.put(GOAL, {"position": position})

        def counted(n: int = n) -> bool:
            return bool(status.get("envelope_rejected_goals") == n)

        assert wait_until(counted, 5), status.snapshot()
        snap = status.snapshot()
        assert snap is not None
        assert snap["rejected_goals"] == n and reason in snap["last_rejection"]
        assert "outside the safety envelope" in snap["last_rejection"]
        assert snap["goal"]["position"] == pytest.approx(inside["position"])
        assert snap["state"] in ("tracking", "converged")
    assert serve.stop() == 0


def test_serve_drives_a_robot_that_starts_outside_its_limits_back_inside(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """The controller's limits exclude where the robot starts: it brings joint 1 inside."""
    text = (ROBOTS / "zrobot.dh").read_text()
    # serve's copy: joint 1 limited to [-3.14, 1.0]; the robot starts at 1.5708 (its file)
    tight = text.replace("1.5708 0.08 0 0", "0.5 0.08 0 0", 1).replace("3.14 3 3", "1.0 3 3", 1)
    assert tight != text and ARM.q0[0] > 1.0
    serve_file = tmp_path / "zrobot.dh"
    serve_file.write_text(tight)
    endpoint = free_endpoint()
    serve = procs.start("serve", str(serve_file), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    state = client.watch("taskctl/zrobot/state")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    assert wait_until(lambda: state.count > 0, 10)  # the token can come before the first state
    assert q_now(state)[0] > 1.0
    client.put(GOAL, {"position": ARM.position([0.5, 0.3, 0.2]).tolist()})
    assert wait_until(lambda: q_now(state)[0] <= 1.0, 20), (state.snapshot(), status.snapshot())
    count = state.count  # and it stays inside, over the next 100 states
    assert wait_until(lambda: state.count >= count + 100, 60)
    with state.lock:
        assert all(value["q"][0] <= 1.0 + 1e-9 for _, value in list(state.history)[-100:])
    assert serve.stop() == 0


def test_joint_acceleration_cap_from_the_config_shapes_every_command(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """With max_joint_acceleration = 2 rad/s², consecutive commands differ by <= 2·dt in q̇."""
    config = write_config(
        tmp_path, ROBOTS / "zrobot.dh", "[envelope.zrobot]\nmax_joint_acceleration = 2.0\n"
    )
    endpoint = free_endpoint()
    serve = procs.start("serve", "--config", str(config), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    command = client.watch("taskctl/zrobot/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    client.put(GOAL, goal_at([1.2, 0.8, 0.0]))
    assert wait_until(lambda: status.get("state") == "tracking", 5), status.snapshot()
    assert wait_until(lambda: max(map(abs, command.get("qdot"))) > 0.3, 10)
    seen = command.count
    assert wait_until(lambda: command.count > seen + 300, 5)
    with command.lock:
        history = [value for _, value in command.history]
    pairs = [(a, b) for a, b in itertools.pairwise(history) if b["seq"] == a["seq"] + 1]
    assert len(pairs) > 200
    jumps = [max(abs(x - y) for x, y in zip(a["qdot"], b["qdot"], strict=True)) for a, b in pairs]
    assert max(jumps) <= 2.0 / 500 + 1e-6, max(jumps)  # a_max · dt at 500 Hz
    assert serve.stop() == 0


def test_estop_command_line_engages_and_releases(procs: Procs, clients: list[PlainClient]) -> None:
    """`taskctl estop ROBOT` latches the hold with its reason; `--release` clears it."""
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    assert wait_until(lambda: status.get("state") is not None, 20), serve.output()
    engage = procs.start(
        "estop", "zrobot", "--reason", "cell door", "--source", "ops", "--connect", endpoint
    )
    assert engage.wait(20) == 0, engage.output()
    assert wait_until(lambda: status.get("state") == "estop", 5), status.snapshot()
    assert "cell door" in status.get("estop_reason")
    release = procs.start("estop", "zrobot", "--release", "--connect", endpoint)
    assert release.wait(20) == 0, release.output()
    assert wait_until(lambda: status.get("estop") is False, 5), status.snapshot()
    nobody = procs.start("estop", "nosuchrobot", "--wait", "0.5", "--connect", endpoint)
    assert nobody.wait(20) == 1
    assert "nobody subscribes to taskctl/nosuchrobot/estop" in nobody.output()
    assert serve.stop() == 0


def test_end_effector_speed_cap_from_the_config_bounds_every_command(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """max_ee_linear_speed = 0.05 m/s bounds each axis of the end effector's velocity.

    The velocity is a finite difference of the hand-written DH product at the command's q and
    q̇; it stays within the cap, and the cap binds.
    """
    cap = 0.05
    config = write_config(
        tmp_path, ROBOTS / "zrobot.dh", f"[envelope.zrobot]\nmax_ee_linear_speed = {cap}\n"
    )
    endpoint = free_endpoint()
    serve = procs.start("serve", "--config", str(config), "--listen", endpoint)
    procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    status = client.watch("taskctl/zrobot/status")
    command = client.watch("taskctl/zrobot/command")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    client.put(GOAL, goal_at([1.2, 0.8, 0.0]))
    assert wait_until(lambda: status.get("state") == "tracking", 5), status.snapshot()
    seen = command.count
    assert wait_until(lambda: command.count > seen + 300, 10)
    with command.lock:
        history = [value for _, value in command.history][-300:]
    h = 1e-6
    speeds = []
    for cmd in history:
        q, qdot = np.array(cmd["q"]), np.array(cmd["qdot"])
        # q is the integrated target q_prev + q̇·dt: differentiate around it, the cap holds
        # along the whole step to first order
        v = (ARM.position(q + h * qdot) - ARM.position(q)) / h
        speeds.append(float(np.max(np.abs(v))))
    assert max(speeds) <= cap * 1.02, max(speeds)
    assert max(speeds) > 0.9 * cap  # the cap binds: the arm moves as fast as allowed
    assert serve.stop() == 0
