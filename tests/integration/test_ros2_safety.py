"""Safety with a ROS 2 arm, end to end: the guard, the watchdog and SIGTERM reach the arm.

Real processes: `taskctl robot --driver ros2` between serve (or a plain Zenoh client playing a
controller) and the rmw_zenoh arm peer (tests/ros2_peer.py). What the arm took, as its
forward_command_controller would, is the evidence: the peer's last and largest command.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, free_endpoint, wait_until
from ros2_peer import PeerProcess

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each

UR5 = ROBOTS / "ur5.dh"
UR5_JOINTS = [f"joint{i}" for i in range(1, 7)]
RATE = "100"  # the robot loop [Hz]: each tick is one command to the arm; 100 Hz spares the CPU
ZEROS = [0.0] * 6


@pytest.fixture
def peers() -> Iterator[list[PeerProcess]]:
    """Peers started by a test; every one is stopped at teardown."""
    started: list[PeerProcess] = []
    try:
        yield started
    finally:
        for p in started:
            p.stop()


def _start_peer(
    peers: list[PeerProcess], endpoint: str, joints: list[str], q0: Any
) -> PeerProcess:
    peer = PeerProcess(
        "--listen",
        endpoint,
        "--joints",
        ",".join(joints),
        "--q0",
        ",".join(f"{v:.17g}" for v in q0),
    )
    peers.append(peer)
    peer.wait_ready()
    return peer


def _moving(stats: dict[str, Any]) -> bool:
    """The arm's last command is a non-zero velocity."""
    return any(abs(v) > 1e-3 for v in stats["last_command"] or [0.0])


def _comes_to_rest(peer: PeerProcess, timeout_s: float = 20.0) -> bool:
    """The arm's q is the same, within 1e-9, across 20 commands it takes (bounded wait)."""

    def still() -> bool:
        before = peer.latest()
        if not peer.wait_for(lambda s: s["commands"] > before["commands"] + 20, timeout_s):
            return False
        return bool(np.allclose(peer.latest()["q"], before["q"], rtol=0.0, atol=1e-9))

    return wait_until(still, timeout_s)


def test_velocity_arm_gets_zero_velocities_when_commands_stop(
    procs: Procs, clients: list[PlainClient], peers: list[PeerProcess]
) -> None:
    """Serve frozen mid-motion: the watchdog disarms, the arm gets zero velocities and rests.

    SIGSTOP: serve's commands stop but its lease stays (a hung controller, not a vanished
    one, which the lease catches at once). The zeros go on: the arm is not left with its
    last velocity, which a forward_command_controller would keep applying.
    """
    arm = DhArm(UR5)
    ros, zenoh_ep = free_endpoint(), free_endpoint()
    peer = _start_peer(peers, ros, UR5_JOINTS, arm.q0)
    robot = procs.start(
        "robot", str(UR5), "--driver", "ros2", "--ros-router", ros, "--rate", RATE,
        "--driver-option", "stale_ms=5000", "--listen", zenoh_ep,
    )  # fmt: skip
    serve = procs.start("serve", str(UR5), "--connect", zenoh_ep)
    client = PlainClient(zenoh_ep, timeout_s=60)
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    health = client.watch("taskctl/ur5/health")
    assert wait_until(lambda: status.get("state") == "idle", 40), robot.output()
    far = arm.pose(np.asarray(arm.q0) + np.array([0.6, -0.4, 0.4, 0.3, 0.3, 0.3]))
    client.put("taskctl/ur5/goal", {"position": far[:3, 3].tolist()})
    assert peer.wait_for(_moving, 30), (status.snapshot(), robot.output())
    assert wait_until(lambda: health.get("armed") is True, 20), health.snapshot()
    serve.signal(signal.SIGSTOP)  # commands stop mid-motion

    def watchdog_fired() -> bool:
        return health.get("armed") is False and "watchdog" in (health.get("last_reason") or "")

    try:
        assert wait_until(watchdog_fired, 20), health.snapshot()
        assert peer.wait_for(lambda s: s["last_command"] == ZEROS, 20), peer.latest()
        assert _comes_to_rest(peer), peer.latest()
        taken = peer.latest()["commands"]
        assert peer.wait_for(lambda s: s["commands"] > taken + 20, 20)  # zeros go on ...
        assert peer.latest()["last_command"] == ZEROS  # ... and stay zeros
    finally:
        serve.signal(signal.SIGCONT)
    assert robot.stop() == 0
    serve.kill()
    stats = peer.stop()
    assert stats["no_attachment"] == 0 and stats["bad_attachment"] == 0


def test_sigterm_mid_motion_publishes_the_stop_before_exit(
    procs: Procs, clients: list[PlainClient], peers: list[PeerProcess]
) -> None:
    """SIGTERM while the arm moves: exit 0, and the arm's last command is zero velocities.

    Nothing can reach the arm after the process has exited, so the stop went out before.
    """
    arm = DhArm(UR5)
    ros, zenoh_ep = free_endpoint(), free_endpoint()
    peer = _start_peer(peers, ros, UR5_JOINTS, arm.q0)
    serve = procs.start("serve", str(UR5), "--listen", zenoh_ep)
    robot = procs.start(
        "robot", str(UR5), "--driver", "ros2", "--ros-router", ros, "--rate", RATE,
        "--driver-option", "stale_ms=5000", "--connect", zenoh_ep,
    )  # fmt: skip
    client = PlainClient(zenoh_ep, timeout_s=60)
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    assert wait_until(lambda: status.get("state") == "idle", 40), robot.output()
    far = arm.pose(np.asarray(arm.q0) + np.array([0.6, -0.4, 0.4, 0.3, 0.3, 0.3]))
    client.put("taskctl/ur5/goal", {"position": far[:3, 3].tolist()})
    assert peer.wait_for(_moving, 30), (status.snapshot(), robot.output())
    assert _moving(peer.latest())
    robot.signal(signal.SIGTERM)
    assert robot.wait(15) == 0, robot.output()
    stats = peer.stop()
    assert stats["last_command"] == ZEROS, stats["last_command"]
    assert stats["seqs"] == list(range(1, stats["commands"] + 1))  # none lost on the way out
    assert serve.stop() == 0


ZROBOT = ROBOTS / "zrobot.dh"
V_MAX = 2.0  # zrobot.dh: the default velocity limit [rad/s]


def _command(q: list[float], qdot: list[float], seq: int, **extra: Any) -> bytes:
    return json.dumps({"q": q, "qdot": qdot, "stamp": time.time(), "seq": seq, **extra}).encode()


def test_the_guard_stands_between_taskctl_and_a_ros2_arm(
    procs: Procs, clients: list[PlainClient], peers: list[PeerProcess]
) -> None:
    """Lease, freshness and limits apply to the ros2 driver as to any: the arm sees the result.

    Commands without the lease, from a false sender, an hour old or at 25x the limit reach
    the arm as nothing but zeros; the lease holder's 3 rad/s reaches it clamped to 2 rad/s.
    """
    ros, endpoint = free_endpoint(), free_endpoint()
    peer = _start_peer(peers, ros, ["joint1", "joint2", "joint3"], [0.1, -0.2, 0.3])
    procs.start("router", "--listen", endpoint)
    robot = procs.start(
        "robot", str(ZROBOT), "--driver", "ros2", "--ros-router", ros, "--rate", RATE,
        "--driver-option", "stale_ms=5000", "--connect", endpoint,
    )  # fmt: skip
    client = PlainClient(endpoint)
    clients.append(client)
    key = "taskctl/zrobot"
    state, health = client.watch(f"{key}/state"), client.watch(f"{key}/health")
    assert wait_until(lambda: state.count > 0 and health.count > 0, 30), robot.output()
    q0: list[float] = state.snapshot()["q"]  # type: ignore[index]
    assert np.allclose(q0, [0.1, -0.2, 0.3])
    seq = 0
    for extra in ({}, {"controller": "nobody"}):
        for _ in range(50):
            seq += 1
            client.put(f"{key}/command", _command(q0, [50.0, 0.0, 0.0], seq, **extra))
    assert wait_until(lambda: health.get("dropped", 0) >= 100, 10), health.snapshot()
    assert "no controller holds the lease" in health.get("last_reason")
    token = client.session.liveliness().declare_token(f"{key}/lease/tester")
    try:
        assert wait_until(lambda: health.get("holder") == "tester", 10), health.snapshot()
        fresh = {"controller": "tester", "epoch": 1, "epoch_stamp": time.time()}
        old = json.loads(_command(q0, [1.0, 0, 0], seq + 1, **fresh))
        old["stamp"] -= 3600.0
        client.put(f"{key}/command", json.dumps(old).encode())
        assert wait_until(lambda: "stale: stamp 3600" in (health.get("last_reason") or ""), 10)
        client.put(f"{key}/command", _command(q0, [50.0, 0, 0], seq + 2, **fresh))
        assert wait_until(lambda: "more than 2x" in (health.get("last_reason") or ""), 10)
        taken = peer.latest()["commands"]
        assert peer.wait_for(lambda s: s["commands"] > taken + 10, 10)
        assert peer.latest()["max_abs"] == 0.0  # so far the arm got zeros only
        for i in range(100):  # 3 rad/s for ~0.5 s
            client.put(f"{key}/command", _command(q0, [3.0, -3.0, 3.0], seq + 3 + i, **fresh))
            time.sleep(0.005)
        assert peer.wait_for(lambda s: s["max_abs"] > 0.5, 10), peer.latest()
        assert wait_until(lambda: health.get("clamped", 0) > 0, 10), health.snapshot()
    finally:
        token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub
    assert robot.stop() == 0
    stats = peer.stop()
    assert 0.5 < stats["max_abs"] <= V_MAX + 1e-9, stats["max_abs"]
    assert stats["last_command"] == [0.0, 0.0, 0.0]
    assert stats["no_attachment"] == 0 and stats["bad_attachment"] == 0
