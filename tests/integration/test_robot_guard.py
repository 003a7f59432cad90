"""The arm protects itself (#14), end to end: real `taskctl robot`, `serve`, `router` processes.

A plain Zenoh client (_taskctl_net) plays the attacker or the faulty controller: forged and
oversized commands, stale stamps, a second controller, restarts. The robot's state stream and
its health (`taskctl/<robot>/health`) show what happened.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, Watch, free_endpoint, wait_until

ARM = DhArm(ROBOTS / "zrobot.dh")
KEY = "taskctl/zrobot"
V_MAX = 2.0  # zrobot.dh: the default velocity limit [rad/s]

pytestmark = pytest.mark.slow


def q_now(state: Watch) -> np.ndarray[Any, Any]:
    snap = state.snapshot()
    return np.array([math.nan]) if snap is None else np.array(snap["q"], dtype=float)


def moved_since(state: Watch, q0: np.ndarray[Any, Any], timeout_s: float) -> bool:
    return wait_until(lambda: not np.allclose(q_now(state), q0, atol=1e-3), timeout_s)


def command(q: list[float], qdot: list[float], seq: int, **extra: Any) -> bytes:
    return json.dumps({"q": q, "qdot": qdot, "stamp": time.time(), "seq": seq, **extra}).encode()


def start_robot(procs: Procs, endpoint: str) -> tuple[PlainClient, Watch, Watch]:
    """Router + robot; a client watching state and health once both flow."""
    procs.start("router", "--listen", endpoint)
    robot = procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    state, health = client.watch(f"{KEY}/state"), client.watch(f"{KEY}/health")
    assert wait_until(lambda: state.count > 0 and health.count > 0, 30), robot.output()
    return client, state, health


def mean_speed_bound_holds(state: Watch, since: float, v_max: float, period: float) -> bool:
    """|q_last - q_first| <= v_max·(Δstamp + 5 periods) per joint, for states after `since`.

    A state's stamp jitters; the robot integrates at most 5 periods a tick.
    """
    with state.lock:
        snaps = [v for t, v in state.history if t >= since]
    q = np.array([s["q"] for s in snaps])
    elapsed = snaps[-1]["stamp"] - snaps[0]["stamp"]
    return bool(np.all(np.abs(q[-1] - q[0]) <= v_max * (elapsed + 5 * period) + 1e-9))


def test_forged_stale_and_oversized_commands_move_nothing(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Forged, stale and 50 rad/s commands are dropped; 3 rad/s is clamped to the 2 rad/s limit.

    No lease, a false sender, an hour-old stamp, 50 rad/s: all dropped, the arm still; a lease
    holder's 3 rad/s is clamped, and the arm never exceeds its 2 rad/s.
    """
    client, state, health = start_robot(procs, free_endpoint())
    clients.append(client)
    q0 = q_now(state)
    seq = 0
    for extra in ({}, {"controller": "nobody"}):
        for _ in range(50):
            seq += 1
            client.put(f"{KEY}/command", command(q0.tolist(), [50.0, 0.0, 0.0], seq, **extra))
    assert wait_until(lambda: health.get("dropped", 0) >= 100, 5), health.snapshot()
    assert "no controller holds the lease" in health.get("last_reason")
    token = client.session.liveliness().declare_token(f"{KEY}/lease/tester")
    try:
        assert wait_until(lambda: health.get("holder") == "tester", 5), health.snapshot()
        fresh = {"controller": "tester", "epoch": 1, "epoch_stamp": time.time()}
        old = dict(json.loads(command(q0.tolist(), [1.0, 0, 0], seq + 1, **fresh)))
        old["stamp"] -= 3600.0
        client.put(f"{KEY}/command", json.dumps(old).encode())
        assert wait_until(lambda: "stale: stamp 3600" in (health.get("last_reason") or ""), 5)
        client.put(f"{KEY}/command", command(q0.tolist(), [50.0, 0, 0], seq + 2, **fresh))
        assert wait_until(lambda: "more than 2x" in (health.get("last_reason") or ""), 5)
        assert np.array_equal(q_now(state), q0)
        since = time.monotonic()
        for i in range(100):  # 3 rad/s for ~0.5 s, at 200 Hz
            client.put(
                f"{KEY}/command", command(q0.tolist(), [3.0, -3.0, 3.0], seq + 3 + i, **fresh)
            )
            time.sleep(0.005)
        assert moved_since(state, q0, 5)
        assert health.get("clamped", 0) > 0 and health.get("armed") in (True, False)
        assert mean_speed_bound_holds(state, since, V_MAX, 1 / 500)
    finally:
        token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub


def test_states_echo_the_holders_latest_command_seq(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """No command_seq before any command; then the seq of the holder's latest, not a forger's."""
    client, state, health = start_robot(procs, free_endpoint())
    clients.append(client)
    assert "command_seq" not in (state.snapshot() or {"command_seq": 0})
    q0 = q_now(state)
    token = client.session.liveliness().declare_token(f"{KEY}/lease/tester")
    try:
        assert wait_until(lambda: health.get("holder") == "tester", 5), health.snapshot()
        fresh = {"controller": "tester", "epoch": 1, "epoch_stamp": time.time()}
        for seq in range(1, 8):
            client.put(f"{KEY}/command", command(q0.tolist(), [0.0, 0.0, 0.0], seq, **fresh))
        assert wait_until(lambda: state.get("command_seq") == 7, 5), state.snapshot()
        forged = {**fresh, "controller": "nobody"}
        client.put(f"{KEY}/command", command(q0.tolist(), [0.0, 0.0, 0.0], 99, **forged))
        assert wait_until(lambda: health.get("dropped", 0) >= 1, 5), health.snapshot()
        count = state.count
        assert wait_until(lambda: state.count > count + 5, 5)  # states after the drop
        assert state.get("command_seq") == 7
    finally:
        token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub


def test_a_second_controller_exits_3_naming_the_holder(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Two serves on one router: the second exits 3 with one line naming the first's lease."""
    endpoint = free_endpoint()
    procs.start("router", "--listen", endpoint)
    first = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    assert wait_until(lambda: client.alive(f"{KEY}/lease/*"), 30), first.output()
    second = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--connect", endpoint)
    assert second.wait(60) == 3, second.output()
    lines = [ln for ln in second.output().splitlines() if "error" in ln]
    assert len(lines) == 1 and "already controlled by 'serve-" in lines[0], second.output()
    assert first.popen.poll() is None
    assert first.stop() == 0


def test_the_estop_latch_survives_a_robot_restart(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Engaged, the robot restarted: still engaged; only a release clears it (and its file)."""
    endpoint = free_endpoint()
    client, _, health = start_robot(procs, endpoint)
    clients.append(client)
    client.put(f"{KEY}/estop", {"engage": True, "reason": "door open"})
    assert wait_until(lambda: health.get("estop") is True, 5)
    latch = procs.state_dir / "zrobot.estop"
    assert latch.exists()
    robot = procs.running[1]
    assert robot.stop() == 0
    again = procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    seq = health.get("seq")
    assert wait_until(lambda: health.get("seq") != seq and health.get("seq") < 5, 30)
    assert health.get("estop") is True and "door open" in health.get("estop_reason")
    client.put(f"{KEY}/estop", {"release": True})
    assert wait_until(lambda: health.get("estop") is False, 5)
    assert not latch.exists()
    assert "e-stop released" in health.get("awaiting")
    assert again.stop() == 0


def test_after_a_robot_restart_nothing_moves_until_resume(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """Serve keeps its goal while the robot restarts at q0: the arm waits; `resume` moves it."""
    endpoint = free_endpoint()
    procs.start("router", "--listen", endpoint)
    serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--connect", endpoint)
    robot = procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    state, health = client.watch(f"{KEY}/state"), client.watch(f"{KEY}/health")
    status = client.watch(f"{KEY}/status")
    assert wait_until(lambda: health.get("epoch") is not None, 30), serve.output()
    goal = ARM.position(ARM.q0 + np.array([0.6, 0.4, 0.0])).tolist()
    client.put(f"{KEY}/goal", {"position": goal})
    assert wait_until(lambda: status.get("state") == "converged", 30), status.snapshot()
    assert robot.stop() == 0
    restarted = procs.start("robot", str(ROBOTS / "zrobot.dh"), "--sim", "--connect", endpoint)
    seq = health.get("seq")
    assert wait_until(lambda: health.get("seq") != seq and health.get("held", 0) > 50, 30)
    q_restart = q_now(state)
    np.testing.assert_allclose(q_restart, ARM.q0, atol=1e-9)
    assert health.get("armed") is False and "waiting for a new goal" in health.get("awaiting")
    assert status.get("state") == "tracking"  # serve still wants its goal …
    assert np.array_equal(q_now(state), q_restart)  # … the arm does not go
    out = procs.start("resume", "zrobot", "--connect", endpoint, "--wait", "10")
    assert out.wait(30) == 0, out.output()
    assert wait_until(lambda: status.get("state") == "converged", 30), status.snapshot()
    assert restarted.stop() == 0
    assert serve.stop() == 0


def test_run_mode_real_refuses_a_robot_another_controller_holds(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """`run --mode real` against a served robot exits 3, one line naming the lease holder."""
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "zrobot.dh"), "--listen", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    assert wait_until(lambda: client.alive(f"{KEY}/lease/*"), 30), serve.output()
    target = ARM.position(ARM.q0 + np.array([0.2, 0.1, 0.0]))
    run = procs.start(
        "run", str(ROBOTS / "zrobot.dh"), "--mode", "real", "--connect", endpoint,
        "--goal", *map(str, target),
    )  # fmt: skip
    assert run.wait(60) == 3, run.output()
    lines = [ln for ln in run.output().splitlines() if "error" in ln]
    assert len(lines) == 1 and "lease holder 'serve-" in lines[0], run.output()
    assert serve.stop() == 0
