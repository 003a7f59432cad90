"""The ros2 driver against a faithful rmw_zenoh arm (tests/ros2_peer.py), in-process.

The peer is written from rmw_zenoh's source with zenoh and rosbags directly; it drops any
sample without rmw_zenoh's attachment and reports what it took, so these tests check what a
real ros2_control arm on rmw_zenoh would receive.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh
from _taskctl_net import free_endpoint, wait_until
from ros2_peer import PeerProcess

from taskctl.errors import ConfigError, LinkError
from taskctl.link.ros2.cdr import Codec
from taskctl.link.ros2.names import FLOAT64_MULTI_ARRAY, distro, topic_key
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.drivers import DriverContext, load_driver
from taskctl.robot.drivers.ros2 import Ros2Driver
from urdf_gen.robot_file import RobotFile

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

JOINTS = "joint1,joint2,joint3"
Q0 = [0.1, -0.2, 0.3]


@pytest.fixture
def zrobot(zrobot_path: Path) -> tuple[RobotModel, RobotFile]:
    """The seed robot: joints joint1..joint3."""
    return load_robot(zrobot_path)


@pytest.fixture
def peers() -> Iterator[list[PeerProcess]]:
    """Peers started by a test; every one is stopped at teardown."""
    started: list[PeerProcess] = []
    try:
        yield started
    finally:
        for p in started:
            p.stop()


def _peer(peers: list[PeerProcess], endpoint: str, *args: str) -> PeerProcess:
    peer = PeerProcess("--listen", endpoint, "--joints", JOINTS, "--q0", "0.1,-0.2,0.3", *args)
    peers.append(peer)
    peer.wait_ready()
    return peer


def _driver(robot: tuple[RobotModel, RobotFile], endpoint: str, **options: str) -> Ros2Driver:
    model, robot_file = robot
    opts = {"router": endpoint, "start_timeout_s": "10", **options}
    driver = load_driver("ros2")(DriverContext(model, robot_file, rate_hz=100.0, options=opts))
    assert isinstance(driver, Ros2Driver)
    return driver


def _client_config(endpoint: str) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def _taskctl_tokens(session: zenoh.Session) -> list[str]:
    """The liveliness tokens of the node /taskctl in domain 0 (node, publisher, subscription)."""
    replies = session.liveliness().get("@ros2_lv/0/**", timeout=1.0)
    keys = {str(r.ok.key_expr) for r in replies if r.ok is not None}
    return sorted(k for k in keys if k.split("/")[6:9] == ["%", "%", "taskctl"])


def test_ros2_is_a_builtin_driver() -> None:
    """load_driver('ros2') is the Ros2Driver class."""
    assert load_driver("ros2") is Ros2Driver


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_state_in_robot_order_and_commands_in_joint_order(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess], distro: str
) -> None:
    """States map by name; the arm takes every command, in joint order, with an attachment.

    /joint_states lists the joints in another order than the robot file; the arm's
    controller (the peer) checks each command's attachment and its seqs are 1, 2, 3, ...
    """
    endpoint = free_endpoint()
    peer = _peer(peers, endpoint, "--distro", distro, "--state-names", "joint3,joint1,joint2")
    observer = zenoh.open(_client_config(endpoint))
    with _driver(zrobot, endpoint, distro=distro) as driver:
        assert wait_until(lambda: len(_taskctl_tokens(observer)) == 3, 10)
        state = driver.read()
        assert np.allclose(state.q, Q0)
        qdot = np.array([0.5, -0.25, 0.125])
        for _ in range(20):
            driver.command_velocity(qdot)
        assert wait_until(lambda: driver.read().q[0] > Q0[0] + 0.01, 10.0)
        moved = driver.read().q - np.array(Q0)
        assert np.allclose(moved / moved[0], qdot / qdot[0], atol=1e-6)
        health = driver.health()
        assert health["stale"] is False and health["states_rejected"] == 0
    assert wait_until(lambda: _taskctl_tokens(observer) == [], 10)  # close() withdraws them
    observer.close()  # type: ignore[no-untyped-call]
    assert peer.wait_for(lambda s: s["commands"] == 21)
    stats = peer.stop()
    assert stats["no_attachment"] == 0 and stats["bad_attachment"] == 0
    assert stats["ignored"] == 0
    assert stats["commands"] == 21  # 20 commands and the stop close() publishes
    assert stats["seqs"] == list(range(1, 22))
    assert stats["last_command"] == [0.0, 0.0, 0.0]
    assert stats["invalid_tokens"] == []
    graph = {(e["kind"], e["node"], e.get("topic"), e.get("type")): e for e in stats["graph"]}
    node = graph[("NN", "/taskctl", None, None)]
    sub = graph[("MS", "/taskctl", "/joint_states", "sensor_msgs::msg::dds_::JointState_")]
    pub = graph[
        (
            "MP",
            "/taskctl",
            "/forward_velocity_controller/commands",
            "std_msgs::msg::dds_::Float64MultiArray_",
        )
    ]
    hash_part = "TypeHashNotSupported" if distro == "humble" else "RIHS01_"
    assert sub["hash"].startswith(hash_part) and pub["hash"].startswith(hash_part)
    assert stats["gids"] == [pub["gid"]]  # the attachment's GID is the publisher token's
    assert node["gone"] and sub["gone"] and pub["gone"]  # the arm saw them withdrawn


def test_peer_drops_samples_without_attachment(peers: list[PeerProcess]) -> None:
    """The peer is faithful: a command without rmw_zenoh's attachment is dropped, not taken."""
    endpoint = free_endpoint()
    peer = _peer(peers, endpoint)
    config = _client_config(endpoint)
    codec = Codec(distro("jazzy"))
    key = topic_key(
        0, "/forward_velocity_controller/commands", FLOAT64_MULTI_ARRAY, distro("jazzy")
    )
    with zenoh.open(config) as session:
        publisher = session.declare_publisher(key)
        # the stub says bool; zenoh 1.10 returns a MatchingStatus with `.matching`
        assert wait_until(lambda: bool(getattr(publisher.matching_status, "matching", False)), 10)
        publisher.put(codec.encode_multi_array(np.array([1.0, 2.0, 3.0])))
        publisher.put(codec.encode_multi_array(np.ones(3)), attachment=b"\x01\x02")
        assert peer.wait_for(lambda s: s["no_attachment"] + s["bad_attachment"] == 2)
    stats = peer.stop()
    assert stats["no_attachment"] == 1 and stats["bad_attachment"] == 1
    assert stats["commands"] == 0


def test_position_interface_holds_the_measured_position_on_stop(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """interface=position: commands are positions; stop() sends the last measured q."""
    endpoint = free_endpoint()
    peer = _peer(peers, endpoint, "--interface", "position")
    with _driver(zrobot, endpoint, interface="position") as driver:
        driver.command_position(np.array([0.2, -0.1, 0.4]))
        assert wait_until(lambda: np.allclose(driver.read().q, [0.2, -0.1, 0.4]), 10.0)
        driver.stop()
    assert peer.wait_for(lambda s: s["commands"] == 3)  # the target, stop(), close()'s stop
    stats = peer.stop()
    assert np.allclose(stats["last_command"], [0.2, -0.1, 0.4])
    assert stats["no_attachment"] == 0


def test_wrong_joint_names_list_both_sets(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """/joint_states naming other joints: ConfigError (exit 2) listing both sets in one line."""
    endpoint = free_endpoint()
    _peer(peers, endpoint, "--state-names", "shoulder,elbow,wrist")
    with pytest.raises(ConfigError) as info:
        _driver(zrobot, endpoint)
    text = str(info.value)
    assert "\n" not in text
    assert "['elbow', 'shoulder', 'wrist']" in text
    assert "['joint1', 'joint2', 'joint3']" in text


def test_joint_names_option_maps_ros_names(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """joint_names gives the ROS names of the robot file's joints, in the robot's order."""
    endpoint = free_endpoint()
    peers.append(
        PeerProcess(
            "--listen", endpoint, "--joints", "a,b,c", "--state-names", "c,a,b", "--q0", "1,2,3"
        )
    )
    peers[-1].wait_ready()
    with _driver(zrobot, endpoint, joint_names="a,b,c") as driver:
        assert np.allclose(driver.read().q, [1.0, 2.0, 3.0])


def test_wrong_type_on_the_state_topic_is_refused(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """A Float64MultiArray publisher on /joint_states: ConfigError naming type and node."""
    endpoint = free_endpoint()
    _peer(peers, endpoint, "--state-type", "std_msgs/msg/Float64MultiArray")
    with pytest.raises(ConfigError, match=r"/joint_states is published as std_msgs/msg/Float64"):
        _driver(zrobot, endpoint)


def test_other_distro_is_named(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """A Humble arm seen with distro jazzy: the type hash mismatch says to set the distro."""
    endpoint = free_endpoint()
    _peer(peers, endpoint, "--distro", "humble")
    with pytest.raises(ConfigError, match=r"TypeHashNotSupported, distro jazzy expects RIHS01_"):
        _driver(zrobot, endpoint, distro="jazzy")


def test_silent_joint_states_go_stale_and_commands_become_the_stop(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """No JointState for stale_ms: stale health, the old stamp, commands become the stop.

    The stop of a velocity arm is zero velocities.
    """
    endpoint = free_endpoint()
    peer = _peer(peers, endpoint)
    with _driver(zrobot, endpoint, stale_ms="100") as driver:
        peer.go_silent()
        assert wait_until(lambda: driver.health()["stale"], 10.0)
        stamp = driver.read().stamp
        driver.command_velocity(np.array([1.0, 1.0, 1.0]))
        assert driver.read().stamp == stamp
        assert driver.max_state_age_s == pytest.approx(0.1)
    assert peer.wait_for(lambda s: s["commands"] == 2)  # the stop instead, close()'s stop
    stats = peer.stop()
    assert stats["last_command"] == [0.0, 0.0, 0.0]
    assert stats["no_attachment"] == 0


def test_no_router_is_a_link_error(zrobot: tuple[RobotModel, RobotFile]) -> None:
    """Nothing listening at the router endpoint: LinkError (exit 3) naming the endpoint."""
    endpoint = free_endpoint()
    with pytest.raises(LinkError, match=r"cannot reach the ROS 2 router \(rmw_zenohd\) at tcp/"):
        _driver(zrobot, endpoint, start_timeout_s="0.5")


def test_unknown_option_and_bad_topic_are_config_errors(
    zrobot: tuple[RobotModel, RobotFile],
) -> None:
    """A typo'd option lists the known ones; a topic that is not a ROS name is named."""
    with pytest.raises(ConfigError, match=r"unknown option 'topic'; options: .*joint_states"):
        _driver(zrobot, free_endpoint(), topic="/x")
    with pytest.raises(ConfigError, match=r"joint_states '/a b' is not a ROS 2 topic name"):
        _driver(zrobot, free_endpoint(), joint_states="/a b")


def test_stop_event_ends_the_wait_for_the_first_joint_state(
    peers: list[PeerProcess], zrobot: tuple[RobotModel, RobotFile]
) -> None:
    """The context's stop event, set while the driver waits for /joint_states: LinkError.

    The start timeout is 600 s; the driver gives up as soon as the event is set, closes its
    session and has sent the arm nothing.
    """
    endpoint = free_endpoint()
    peer = _peer(peers, endpoint, "--silent")
    model, robot_file = zrobot
    stop = threading.Event()
    context = DriverContext(
        model,
        robot_file,
        rate_hz=100.0,
        options={"router": endpoint, "start_timeout_s": "600"},
        stop=stop,
    )
    outcome: list[BaseException | object] = []

    def start() -> None:
        try:
            outcome.append(Ros2Driver(context))
        except BaseException as exc:
            outcome.append(exc)

    thread = threading.Thread(target=start, daemon=True)
    thread.start()
    try:
        subscribed = peer.wait_for(
            lambda s: any(e["kind"] == "MS" and e["topic"] == "/joint_states" for e in s["graph"]),
            30,
        )
        assert subscribed, peer.latest()
        assert not outcome  # still waiting
    finally:
        stop.set()
        thread.join(60)
    assert not thread.is_alive()
    assert len(outcome) == 1 and isinstance(outcome[0], LinkError), outcome
    assert "stopped while waiting for the first JointState on /joint_states" in str(outcome[0])
    stats = peer.stop()
    assert stats["commands"] == 0 and stats["no_attachment"] == 0


@pytest.mark.parametrize(
    ("names", "listed"),
    [
        ("joint1,joint2,joint3,finger", "['finger', 'joint1', 'joint2', 'joint3']"),
        ("joint1,joint2", "['joint1', 'joint2']"),
    ],
)
def test_an_extra_or_a_missing_joint_lists_both_sets(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess], names: str, listed: str
) -> None:
    """A JointState with one joint too many (a gripper finger) or too few: both sets, one line."""
    endpoint = free_endpoint()
    _peer(peers, endpoint, "--state-names", names)
    with pytest.raises(ConfigError) as info:
        _driver(zrobot, endpoint)
    text = str(info.value)
    assert "\n" not in text
    assert f"/joint_states has {listed}, the robot file has ['joint1', 'joint2', 'joint3']" in text


def test_velocities_and_efforts_are_measured_state_by_name(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """q, q̇ and effort come from the JointState, each reordered by name to the robot's order.

    The arm lists its joints as joint3, joint1, joint2 and reports the velocity it integrates
    and fixed efforts; read() gives them in joint1..joint3 order.
    """
    endpoint = free_endpoint()
    _peer(peers, endpoint, "--state-names", "joint3,joint1,joint2", "--effort", "1.5,-2.5,3.5")
    with _driver(zrobot, endpoint, stale_ms="5000") as driver:
        state = driver.read()
        assert state.effort is not None and state.effort.tolist() == [1.5, -2.5, 3.5]
        assert state.qdot.tolist() == [0.0, 0.0, 0.0]
        qdot = np.array([0.3, -0.2, 0.1])
        driver.command_velocity(qdot)
        assert wait_until(lambda: np.allclose(driver.read().qdot, qdot), 10.0)
        assert driver.read().effort.tolist() == [1.5, -2.5, 3.5]  # type: ignore[union-attr]


def test_an_arm_on_rmw_zenoh_before_the_33_byte_attachment_is_named(
    zrobot: tuple[RobotModel, RobotFile], peers: list[PeerProcess]
) -> None:
    """JointStates with the keyed attachment of old rmw_zenoh: ConfigError naming the releases.

    Such an arm would drop every command taskctl sends (it cannot read the 33-byte layout),
    so the driver refuses at once instead of waiting out start_timeout_s for a valid state.
    """
    endpoint = free_endpoint()
    peer = _peer(peers, endpoint, "--legacy-attachment")
    with pytest.raises(
        ConfigError, match=r"before humble 0\.1\.2, jazzy 0\.2\.4.*update rmw_zenoh"
    ):
        _driver(zrobot, endpoint, start_timeout_s="60")
    assert peer.stop()["commands"] == 0


TOML_ARM = """
[robot]
name = "tomlarm"
mode = "sim"

[[joints]]
name = "j1"
d = 0.1
alpha = 1.5707963267948966
lower = -3
upper = 3

[[joints]]
name = "j2"
a = 0.2
lower = -3
upper = 3

[[joints]]
name = "j3"
a = 0.2
lower = -3
upper = 3

[[tasks]]
name = "distance"

[ros2]
router = ["{endpoint}"]
distro = "humble"
joint_names = ["a", "b", "c"]
command_topic = "/arm_controller/commands"
joint_states = "/arm/joint_states"
interface = "position"
domain_id = 5
node_name = "planner"
stale_ms = 5000
"""


def test_the_robot_files_ros2_table_configures_the_driver(
    tmp_path: Path, peers: list[PeerProcess]
) -> None:
    """[ros2] alone (router, distro, joints, topics, interface, domain) reaches the arm.

    The arm (a Humble one in domain 5, joints a, b, c on /arm/joint_states, a position
    controller on /arm_controller/commands) is reachable only with every one of those
    settings, and sees the node under its [ros2] name; an option overrides the table
    (distro=jazzy: the type hash mismatch is named).
    """
    endpoint = free_endpoint()
    path = tmp_path / "tomlarm.toml"
    path.write_text(TOML_ARM.format(endpoint=endpoint), encoding="utf-8")
    robot = load_robot(path)
    peer = PeerProcess(
        "--listen", endpoint, "--joints", "a,b,c", "--q0", "0.5,0.25,-0.5", "--distro", "humble",
        "--interface", "position", "--command-topic", "/arm_controller/commands",
        "--joint-states", "/arm/joint_states", "--domain", "5",
    )  # fmt: skip
    peers.append(peer)
    peer.wait_ready()
    model, robot_file = robot
    context = DriverContext(model, robot_file, rate_hz=100.0, options={})
    driver = Ros2Driver(context)
    with driver:
        assert (driver.interface, driver.distro.name) == ("position", "humble")
        assert np.allclose(driver.read().q, [0.5, 0.25, -0.5])
        driver.command_position(np.array([0.4, 0.3, -0.4]))
        assert wait_until(lambda: np.allclose(driver.read().q, [0.4, 0.3, -0.4]), 10.0)
    with pytest.raises(ConfigError, match="TypeHashNotSupported, distro jazzy expects RIHS01_"):
        Ros2Driver(DriverContext(model, robot_file, rate_hz=100.0, options={"distro": "jazzy"}))
    stats = peer.stop()
    assert stats["last_command"] == [0.4, 0.3, -0.4] and stats["no_attachment"] == 0
    nodes = {e["node"] for e in stats["graph"] if e["kind"] == "NN"}
    assert "/planner" in nodes, stats["graph"]
