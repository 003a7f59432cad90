"""End to end with a ROS 2 arm: serve + `taskctl robot --driver ros2` + an rmw_zenoh arm peer.

The peer (tests/ros2_peer.py) plays rmw_zenohd and a ros2_control arm, written from rmw_zenoh's
source with zenoh and rosbags directly; it drops samples without rmw_zenoh's attachment and
integrates the velocities it takes. Reaching a goal is checked with a hand-written DH product
on the q taskctl's robot process reports (which is the peer's JointState, mapped by name).
"""

from __future__ import annotations

import math
import signal
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from _taskctl_net import ROBOTS, DhArm, PlainClient, Procs, free_endpoint, wait_until
from ros2_peer import PeerProcess

REACHED_M = 2e-3
UR5 = ROBOTS / "ur5.dh"
UR5_JOINTS = [f"joint{i}" for i in range(1, 7)]


@pytest.fixture
def peers() -> Iterator[list[PeerProcess]]:
    """Peers started by a test; every one is stopped at teardown."""
    started: list[PeerProcess] = []
    try:
        yield started
    finally:
        for p in started:
            p.stop()


def _start_peer(peers: list[PeerProcess], endpoint: str, q0: Any, *args: str) -> PeerProcess:
    peer = PeerProcess(
        "--listen",
        endpoint,
        "--joints",
        ",".join(UR5_JOINTS),
        "--q0",
        ",".join(f"{v:.17g}" for v in q0),
        *args,
    )
    peers.append(peer)
    peer.wait_ready()
    return peer


def _distance(arm: DhArm, state: Any, target: Any) -> float:
    snapshot = state.snapshot()
    if snapshot is None:
        return math.inf
    return float(np.linalg.norm(arm.position(np.array(snapshot["q"])) - target))


@pytest.mark.slow
@pytest.mark.timeout(400)  # its waits add up to ~250 s on a loaded machine: above the default
@pytest.mark.parametrize(
    ("distro", "interface"),
    [("humble", "velocity"), ("jazzy", "velocity"), ("humble", "position"), ("jazzy", "position")],
)
def test_pose_goal_is_reached_through_a_ros2_arm(
    procs: Procs,
    clients: list[PlainClient],
    peers: list[PeerProcess],
    distro: str,
    interface: str,
) -> None:
    """A UR5 pose goal is reached by a ros2_control arm on rmw_zenoh (Humble and Jazzy keys).

    Velocity interface (the arm integrates q̇) and position interface (the arm applies each
    position it gets). /joint_states lists the joints in reverse order; every command the arm
    took carried the attachment; SIGTERM makes the robot process publish the stop (zero
    velocities, or the arm's measured position) before it exits.
    """
    arm = DhArm(UR5)
    ros, zenoh_ep = free_endpoint(), free_endpoint()
    topic = f"/forward_{interface}_controller/commands"
    peer = _start_peer(
        peers,
        ros,
        arm.q0,
        "--distro",
        distro,
        "--state-names",
        ",".join(UR5_JOINTS[::-1]),
        "--interface",
        interface,
        "--command-topic",
        topic,
    )
    serve = procs.start("serve", str(UR5), "--listen", zenoh_ep)
    robot = procs.start(
        "robot",
        str(UR5),
        "--driver",
        "ros2",
        "--ros-router",
        ros,
        "--distro",
        distro,
        "--interface",
        interface,
        "--command-topic",
        topic,
        "--driver-option",
        "stale_ms=5000",  # the peer's 100 Hz JointState stalls for seconds on a busy machine
        "--connect",
        zenoh_ep,
    )
    client = PlainClient(zenoh_ep, timeout_s=60)  # serve starts slowly on a busy machine
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    state = client.watch("taskctl/ur5/state")
    assert wait_until(lambda: status.get("robot_alive") is True, 30), robot.output()
    assert wait_until(lambda: status.get("state") == "idle", 10), status.snapshot()
    assert wait_until(lambda: state.snapshot() is not None, 10), robot.output()
    assert np.allclose(state.snapshot()["q"], arm.q0, atol=1e-9)  # type: ignore[index]

    pose = arm.pose(arm.q0 + np.array([0.15, -0.1, 0.1, 0.1, 0.15, -0.1]))
    client.put("taskctl/ur5/goal", {"position": pose[:3, 3].tolist()})
    assert wait_until(lambda: _distance(arm, state, pose[:3, 3]) < REACHED_M, 120), (
        status.snapshot(),
        robot.output(),
    )
    robot.signal(signal.SIGTERM)
    assert robot.wait(15) == 0, robot.output()
    if interface == "velocity":
        assert peer.wait_for(lambda s: s["last_command"] == [0.0] * 6)
    else:  # the last position sent is where taskctl last measured the arm (still settling)
        # (the client's last state may trail the robot's last measurement by a few ms)
        last_q = state.snapshot()["q"]  # type: ignore[index]
        assert peer.wait_for(lambda s: np.allclose(s["last_command"], last_q, atol=5e-3))
    stats = peer.stop()
    assert stats["no_attachment"] == 0 and stats["bad_attachment"] == 0
    assert stats["ignored"] == 0
    assert stats["commands"] > 10
    assert stats["seqs"] == list(range(1, stats["commands"] + 1))
    assert np.linalg.norm(arm.position(np.array(stats["q"])) - pose[:3, 3]) < REACHED_M
    assert serve.stop() == 0


def _stops(health: Any) -> int:
    """How many stops (zero velocity, or the measured position) the ros2 driver sent."""
    return int((health.get("driver_health") or {}).get("stops_sent", 0))


def _comes_to_rest(peer: PeerProcess, timeout_s: float = 20.0) -> bool:
    """The arm's q is the same, within 1e-9, across 20 commands it takes (bounded wait)."""

    def still() -> bool:
        before = peer.latest()
        if not peer.wait_for(lambda s: s["commands"] > before["commands"] + 20, timeout_s):
            return False
        return bool(np.allclose(peer.latest()["q"], before["q"], rtol=0.0, atol=1e-9))

    return wait_until(still, timeout_s)


@pytest.mark.slow
def test_position_arm_holds_its_measured_position_when_commands_stop(
    procs: Procs, clients: list[PlainClient], peers: list[PeerProcess]
) -> None:
    """A position arm whose commands stop (serve killed) is stopped and held where it is.

    The guard's watchdog decelerates the arm to rest, then the robot process sends the
    measured position: the arm's last command is where it is, and it stays there.
    """
    arm = DhArm(UR5)
    ros, zenoh_ep = free_endpoint(), free_endpoint()
    topic = "/forward_position_controller/commands"
    peer = _start_peer(peers, ros, arm.q0, "--interface", "position", "--command-topic", topic)
    robot = procs.start(
        "robot",
        str(UR5),
        "--driver",
        "ros2",
        "--ros-router",
        ros,
        "--interface",
        "position",
        "--command-topic",
        topic,
        "--driver-option",
        "stale_ms=5000",  # the peer's 100 Hz JointState stalls for seconds on a busy machine
        "--listen",  # the robot listens: killing serve leaves the client connected
        zenoh_ep,
    )
    serve = procs.start("serve", str(UR5), "--connect", zenoh_ep)
    client = PlainClient(zenoh_ep, timeout_s=60)  # serve starts slowly on a busy machine
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    health = client.watch("taskctl/ur5/health")
    assert wait_until(lambda: status.get("robot_alive") is True, 30), robot.output()
    assert wait_until(lambda: status.get("state") == "idle", 10), status.snapshot()
    far = arm.pose(arm.q0 + np.array([0.6, -0.4, 0.4, 0.3, 0.3, 0.3]))
    client.put("taskctl/ur5/goal", {"position": far[:3, 3].tolist()})
    q0 = np.asarray(arm.q0)
    moved = peer.wait_for(lambda s: float(np.max(np.abs(np.array(s["q"]) - q0))) > 0.05, 30)
    assert moved, (status.snapshot(), robot.output())
    serve.kill()  # commands stop mid-motion
    assert wait_until(lambda: health.get("armed") is False, 20), health.snapshot()
    assert wait_until(lambda: _stops(health) > 0, 20), health.snapshot()  # stop(): measured q
    assert _comes_to_rest(peer), peer.latest()
    held = np.array(peer.latest()["q"])
    stops = _stops(health)
    assert wait_until(lambda: _stops(health) > stops + 20, 20)  # it goes on holding ...
    assert _comes_to_rest(peer)
    assert np.allclose(peer.latest()["q"], held, rtol=0.0, atol=1e-9)  # ... right there
    # the arm stopped short of the goal: it was held, not driven on
    assert np.linalg.norm(arm.position(np.array(held)) - far[:3, 3]) > 1e-2
    assert robot.stop() == 0
    stats = peer.stop()
    assert stats["no_attachment"] == 0 and stats["bad_attachment"] == 0


@pytest.mark.slow
def test_sigterm_while_waiting_for_the_first_joint_state_exits_at_once(
    procs: Procs, peers: list[PeerProcess]
) -> None:
    """SIGTERM while the ros2 driver waits for /joint_states exits 0 at once, sending nothing.

    At once: long before the start timeout. Nothing: there is no measured state to hold.
    """
    arm = DhArm(UR5)
    ros = free_endpoint()
    peer = _start_peer(peers, ros, arm.q0, "--silent")
    robot = procs.start(
        "robot",
        str(UR5),
        "--driver",
        "ros2",
        "--ros-router",
        ros,
        "--driver-option",
        "start_timeout_s=600",
        "--connect",
        free_endpoint(),
    )

    def waiting(stats: dict[str, Any]) -> bool:  # taskctl's subscription is in the graph
        return any(e["kind"] == "MS" and e["topic"] == "/joint_states" for e in stats["graph"])

    assert peer.wait_for(waiting, 60), robot.output()
    robot.signal(signal.SIGTERM)
    assert robot.wait(60) == 0, robot.output()  # 60 s: a tenth of the start timeout
    assert "Traceback" not in robot.output()
    stats = peer.stop()
    assert stats["commands"] == 0 and stats["no_attachment"] == 0 and stats["ignored"] == 0


@pytest.mark.slow
def test_silent_joint_states_stop_the_state_and_hold_serve(
    procs: Procs, clients: list[PlainClient], peers: list[PeerProcess]
) -> None:
    """A silent /joint_states stops taskctl's state (serve holds); the arm's last command stops.

    The peer stops publishing JointState (SIGUSR1) while a goal is being tracked.
    """
    arm = DhArm(UR5)
    ros, zenoh_ep = free_endpoint(), free_endpoint()
    peer = _start_peer(peers, ros, arm.q0)
    serve = procs.start("serve", str(UR5), "--listen", zenoh_ep)
    robot = procs.start(
        "robot", str(UR5), "--driver", "ros2", "--ros-router", ros, "--connect", zenoh_ep
    )
    client = PlainClient(zenoh_ep, timeout_s=60)  # serve starts slowly on a busy machine
    clients.append(client)
    status = client.watch("taskctl/ur5/status")
    state = client.watch("taskctl/ur5/state")
    health = client.watch("taskctl/ur5/health")
    assert wait_until(lambda: status.get("robot_alive") is True, 30), robot.output()
    assert wait_until(lambda: status.get("state") == "idle", 10), status.snapshot()
    pose = arm.pose(arm.q0 + np.array([0.3, -0.2, 0.2, 0.1, 0.1, 0.1]))
    client.put("taskctl/ur5/goal", {"position": pose[:3, 3].tolist()})
    moving = peer.wait_for(lambda s: any(v != 0.0 for v in s["last_command"] or [0.0]), 20)
    assert moving, (status.snapshot(), health.snapshot(), robot.output())
    peer.go_silent()
    assert wait_until(lambda: status.get("state") == "holding", 20), status.snapshot()
    assert wait_until(lambda: (health.get("driver_health") or {}).get("stale") is True, 10)
    states, healths = state.count, health.count
    assert wait_until(lambda: health.count >= healths + 3, 10)  # the robot process lives on
    assert state.count == states  # but publishes no state
    assert peer.wait_for(lambda s: s["last_command"] == [0.0] * 6, 10)  # the arm is stopped
    assert robot.stop() == 0
    stats = peer.stop()
    assert stats["no_attachment"] == 0
    assert serve.stop() == 0


def test_wrong_joint_names_exit_2_with_both_sets(procs: Procs, peers: list[PeerProcess]) -> None:
    """JointState names that are not the robot's: exit 2, one line listing both sets."""
    arm = DhArm(UR5)
    ros = free_endpoint()
    names = ",".join(
        f"{j}_joint"
        for j in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
    )
    _start_peer(peers, ros, arm.q0, "--state-names", names)
    robot = procs.start(
        "robot", str(UR5), "--driver", "ros2", "--ros-router", ros, "--connect", free_endpoint()
    )
    assert robot.wait(30) == 2, robot.output()
    errors = [line for line in robot.output().splitlines() if "error" in line]
    assert len(errors) == 1, robot.output()
    assert "'elbow_joint'" in errors[0] and "'joint1'" in errors[0]
    assert "Traceback" not in robot.output()


def test_wrong_type_on_the_state_topic_exits_2(procs: Procs, peers: list[PeerProcess]) -> None:
    """A Float64MultiArray on /joint_states: exit 2, one line naming the topic and the type."""
    arm = DhArm(UR5)
    ros = free_endpoint()
    _start_peer(peers, ros, arm.q0, "--state-type", "std_msgs/msg/Float64MultiArray")
    robot = procs.start(
        "robot", str(UR5), "--driver", "ros2", "--ros-router", ros, "--connect", free_endpoint()
    )
    assert robot.wait(60) == 2, robot.output()
    assert "/joint_states is published as std_msgs/msg/Float64MultiArray" in robot.output()
    assert "Traceback" not in robot.output()


def test_ros2_flags_need_the_ros2_driver(procs: Procs) -> None:
    """--distro with the kinematic driver: exit 2 naming the flag."""
    robot = procs.start("robot", str(UR5), "--distro", "humble", "--connect", free_endpoint())
    assert robot.wait(30) == 2
    assert "--distro is a setting of --driver ros2" in robot.output()
