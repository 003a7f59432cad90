"""taskctl.link: session settings and a real pub/sub round trip on loopback."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from taskctl.errors import ConfigError, LinkError
from taskctl.link import (
    DEFAULT_ENDPOINT,
    Link,
    LinkSettings,
    build_config,
    read_zenoh_file,
    robot_keys,
)
from taskctl.messages import ENCODING


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port that was free a moment ago."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def wait_until(condition: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Poll `condition` until it holds or `timeout_s` passes."""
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
    start = time.monotonic()
    with pytest.raises(LinkError, match="Unable to connect"):
        Link.open(LinkSettings(connect=(free_endpoint(),)), "connect", wait_s=0.3)
    assert time.monotonic() - start >= 0.3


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
