"""taskctl.link.session: session settings and a real pub/sub round trip on loopback."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from taskctl.errors import ConfigError, LinkError
from taskctl.link.messages import ENCODING
from taskctl.link.session import (
    DEFAULT_ENDPOINT,
    Link,
    LinkSettings,
    build_config,
    read_zenoh_file,
    robot_keys,
)


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port that was free a moment ago."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def wait_until(condition: Callable[[], bool], timeout_s: float = 30.0) -> bool:
    """Poll `condition` until it holds or `timeout_s` passes (generous: a busy machine)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


@pytest.fixture
def hub() -> Iterator[tuple[Link, str]]:
    endpoint = free_endpoint()
    with Link.open(LinkSettings(listen=(endpoint,)), "listen") as link:
        yield link, endpoint


def test_keys_follow_the_protocol() -> None:
    """Keys are taskctl/<robot>/{goal,state,command,status} and alive/{controller,robot}."""
    keys = robot_keys("ur5")
    assert (keys.goal, keys.state, keys.command, keys.status) == (
        "taskctl/ur5/goal",
        "taskctl/ur5/state",
        "taskctl/ur5/command",
        "taskctl/ur5/status",
    )
    assert keys.alive_controller == "taskctl/ur5/alive/controller"
    assert keys.alive_robot == "taskctl/ur5/alive/robot"
    with pytest.raises(ConfigError, match="cannot be used in a key expression"):
        robot_keys("a/b")


def test_defaults_are_loopback_with_scouting_off() -> None:
    """No flags: listeners are peers on the default endpoint, others clients connecting to it."""
    config, mode, listen = build_config(LinkSettings(), "listen")
    assert (mode, listen) == ("peer", [DEFAULT_ENDPOINT])
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    config, mode, listen = build_config(LinkSettings(), "connect")
    assert (mode, listen) == ("client", [])
    assert json.loads(config.get_json("connect/endpoints")) == [DEFAULT_ENDPOINT]
    _, mode, _ = build_config(LinkSettings(), "router")
    assert mode == "router"


def test_flags_override_the_zenoh_file(tmp_path: Path) -> None:
    """Endpoints given as flags replace the JSON5 file's; the file's other keys stay."""
    path = tmp_path / "z.json5"
    path.write_text(
        "{ mode: 'peer', listen: { endpoints: ['tcp/127.0.0.1:1'] },"
        " metadata: { taskctl: { rate_hz: 250 } } }"
    )
    _config, mode, listen = build_config(
        LinkSettings(listen=("tcp/127.0.0.1:2",), config_file=path), "listen"
    )
    assert (mode, listen) == ("peer", ["tcp/127.0.0.1:2"])
    assert read_zenoh_file(path) == {"taskctl": {"rate_hz": 250}}


def test_bad_zenoh_file_is_a_link_error(tmp_path: Path) -> None:
    """A file Zenoh rejects gives a LinkError naming the file and the cause."""
    path = tmp_path / "bad.json5"
    path.write_text("{ mode: 'bogus' }")
    with pytest.raises(LinkError, match=r"bad\.json5: .*bogus"):
        build_config(LinkSettings(config_file=path), "listen")


def test_port_in_use_is_a_link_error(hub: tuple[Link, str]) -> None:
    """A second listener on the same endpoint fails with one line naming the endpoint."""
    _, endpoint = hub
    with pytest.raises(LinkError, match=r"cannot open Zenoh session with listen .*in use"):
        Link.open(LinkSettings(listen=(endpoint,)), "listen").close()


def test_client_with_nothing_listening_fails_after_waiting() -> None:
    """A client gives up with a LinkError once its wait is over."""
    endpoint = free_endpoint()
    with pytest.raises(LinkError, match="Unable to connect") as err:
        Link.open(LinkSettings(connect=(endpoint,)), "connect", wait_s=0.3)
    assert f"Unable to connect to any of {endpoint}" in str(err.value)  # not [Single(...)]


@pytest.mark.parametrize("flag", ["listen", "connect"])
def test_a_malformed_endpoint_is_told_in_words(flag: str) -> None:
    """Zenoh's reason for a bad endpoint, without Rust's Debug text (Json5Err(Message {...}))."""
    with pytest.raises(LinkError) as err:
        if flag == "listen":
            Link.open(LinkSettings(listen=("bogus",)), "listen", wait_s=0.3).close()
        else:
            Link.open(LinkSettings(connect=("bogus",)), "connect", wait_s=0.3).close()
    message = str(err.value)
    assert f"({flag} bogus): Endpoints must be of the form <protocol>/<address>" in message
    assert "Json5Err" not in message and "Message {" not in message and "location" not in message


def test_publish_subscribe_round_trip_with_json_encoding(hub: tuple[Link, str]) -> None:
    """A client's put reaches a subscriber on the listening peer, with the JSON encoding."""
    server, endpoint = hub
    got: list[bytes] = []
    lock = threading.Lock()

    def store(payload: bytes) -> None:
        with lock:
            got.append(payload)

    server.subscribe("taskctl/r1/goal", store)
    with Link.open(LinkSettings(connect=(endpoint,)), "connect") as client:
        pub = client.publisher("taskctl/r1/goal", reliable=True)
        assert pub.wait_matched(5.0)
        assert str(pub._publisher.encoding) == ENCODING
        pub.put(b'{"position": [1, 2, 3]}')
        assert wait_until(lambda: len(got) == 1)
    assert got == [b'{"position": [1, 2, 3]}']


def test_liveliness_tokens_appear_and_vanish(hub: tuple[Link, str]) -> None:
    """A client's token is seen alive, then gone when its session closes."""
    server, endpoint = hub
    events: list[tuple[str, bool]] = []
    server.watch_liveliness("taskctl/*/alive/**", lambda k, alive: events.append((k, alive)))
    with Link.open(LinkSettings(connect=(endpoint,)), "connect") as client:
        client.declare_token("taskctl/r1/alive/robot")
        assert wait_until(lambda: ("taskctl/r1/alive/robot", True) in events)
    assert wait_until(lambda: ("taskctl/r1/alive/robot", False) in events)


def test_queryable_answers_a_get(hub: tuple[Link, str]) -> None:
    """A queryable on the peer answers a client's get with its JSON reply."""
    server, endpoint = hub
    server.serve("taskctl/r1/info", lambda: b'{"robot": "r1"}')
    with Link.open(LinkSettings(connect=(endpoint,)), "connect") as client:
        assert client.get("taskctl/r1/info", timeout_s=2.0) == [b'{"robot": "r1"}']


def _get(config: Any, key: str) -> Any:
    return json.loads(config.get_json(key))


def put_until(put: Callable[[], None], condition: Callable[[], bool]) -> bool:
    """Call `put()` every poll until `condition` holds (a sample may be lost at discovery)."""

    def again() -> bool:
        put()
        return condition()

    return wait_until(again)


def test_sessions_ask_for_the_low_latency_transport_unless_the_file_decides(
    tmp_path: Path,
) -> None:
    """Low-latency transport on, QoS off (Zenoh needs both); a file naming either key wins."""
    for role in ("listen", "connect", "router"):
        config, _, _ = build_config(LinkSettings(), role)
        assert _get(config, "transport/unicast/lowlatency") is True
        assert _get(config, "transport/unicast/qos/enabled") is False
    path = tmp_path / "qos.json5"
    path.write_text("{ transport: { unicast: { qos: { enabled: true } } } }")  # = the default
    config, _, _ = build_config(LinkSettings(config_file=path), "listen")
    assert _get(config, "transport/unicast/lowlatency") is False
    assert _get(config, "transport/unicast/qos/enabled") is True


def test_a_client_with_zenoh_defaults_talks_to_a_low_latency_peer(hub: tuple[Link, str]) -> None:
    """Zenoh falls back to its default transport when only one end asks for low latency."""
    server, endpoint = hub
    got: list[bytes] = []
    server.subscribe("taskctl/r1/goal", got.append)
    server_pub = server.publisher("taskctl/r1/status")
    config = zenoh.Config()  # Zenoh's defaults: QoS on, low latency off
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    assert _get(config, "transport/unicast/lowlatency") is False
    statuses: list[bytes] = []
    with zenoh.open(config) as plain:
        sub = plain.declare_subscriber(
            "taskctl/r1/status", lambda s: statuses.append(s.payload.to_bytes())
        )
        pub = plain.declare_publisher("taskctl/r1/goal")
        assert wait_until(lambda: server_pub.matched)
        assert put_until(lambda: pub.put(b'{"position": [1, 2, 3]}'), lambda: bool(got))
        assert put_until(lambda: server_pub.put(b'{"state": "idle"}'), lambda: bool(statuses))
        del sub
    assert got[0] == b'{"position": [1, 2, 3]}'
    assert statuses[0] == b'{"state": "idle"}'


def test_subscriber_callbacks_run_on_zenoh_s_receiving_thread(hub: tuple[Link, str]) -> None:
    """No hand-off to a Python thread: a remote sample's callback runs on Zenoh's rx thread."""
    server, endpoint = hub
    threads: list[str] = []

    def on_payload(payload: bytes) -> None:
        comm = Path(f"/proc/self/task/{threading.get_native_id()}/comm")
        threads.append(comm.read_text().strip())

    server.subscribe("taskctl/r1/goal", on_payload)
    with Link.open(LinkSettings(connect=(endpoint,)), "connect") as client:
        pub = client.publisher("taskctl/r1/goal")
        assert pub.wait_matched(5.0)
        assert put_until(lambda: pub.put(b"{}"), lambda: bool(threads))
    assert threads[0].startswith("rx-"), threads  # tokio names its threads <runtime>-<n>


_COUNT_RX_THREADS = """
import os, sys, time
from pathlib import Path
from taskctl.link.session import Link, LinkSettings
endpoint, zenoh_file = sys.argv[1], Path(sys.argv[2])
with Link.open(LinkSettings(listen=(endpoint,), config_file=zenoh_file), "listen") as server:
    got = []
    server.subscribe("taskctl/r1/goal", got.append)
    with Link.open(LinkSettings(connect=(endpoint,), config_file=zenoh_file), "connect") as client:
        pub = client.publisher("taskctl/r1/goal")
        assert pub.wait_matched(30.0)
        deadline = time.monotonic() + 30.0
        while not got:  # a sample went through: the receive side is up (a bounded poll)
            assert time.monotonic() < deadline, "no sample received"
            pub.put(b"{}")
            time.sleep(0.01)
        tasks = os.listdir("/proc/self/task")
        names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in tasks]
        print(sum(n.startswith("rx-") for n in names))
"""


@pytest.mark.parametrize(("environment", "workers"), [(None, 1), ("(rx: (worker_threads: 2))", 2)])
def test_one_zenoh_receive_worker_unless_the_environment_says(
    environment: str | None, workers: int, tmp_path: Path
) -> None:
    """A taskctl process sets ZENOH_RUNTIME to one rx worker; a ZENOH_RUNTIME given is kept.

    Zenoh's default transport here (the low-latency one reads each link on a thread of its own).
    """
    zenoh_file = tmp_path / "default-transport.json5"
    zenoh_file.write_text("{ transport: { unicast: { qos: { enabled: true } } } }")
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if environment is not None:
        env["ZENOH_RUNTIME"] = environment
    proc = subprocess.run(
        [sys.executable, "-c", _COUNT_RX_THREADS, free_endpoint(), str(zenoh_file)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.strip()) == workers
