"""Zenoh link: sessions, taskctl's key expressions, publishers, subscribers, liveliness.

The only module that imports `zenoh`. Everything here is loopback-only unless configured:

- multicast scouting and gossip are off (unless a Zenoh JSON5 file turns them on),
- a process that listens (`taskctl serve`, `taskctl router`) listens on DEFAULT_ENDPOINT
  when given no endpoint, and a process that connects (`taskctl robot`, `goal`, `status`)
  connects to DEFAULT_ENDPOINT,
- a session that listens is a Zenoh peer (a router for `taskctl router`); a session that only
  connects is a Zenoh client. Clients always route through the node they connect to (a peer or
  a router); two peers connected to the same node do not exchange data without gossip, so a
  star of clients is the topology that works with scouting off.

Flags override a Zenoh JSON5 file, which overrides these defaults.

Latency (goal → command at 1 kHz, see docs/protocol.md "Sessions"): every session asks for
Zenoh's low-latency unicast transport (LOW_LATENCY_TRANSPORT, used only when the other end asks
for it too; it drops QoS priorities, which taskctl does not use), subscriber callbacks run
directly on Zenoh's receiving thread (no hand-off to a Python thread), and the process's Zenoh
receive runtime has one worker thread (ZENOH_RUNTIME, unless the environment sets it).
"""

from __future__ import annotations

import json
import logging
import os
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from taskctl.closing import Closing
from taskctl.errors import ConfigError, LinkError
from taskctl.link.ring import LatestSamples
from taskctl.link.schemas import ENCODING
from taskctl.link.zenoh_errors import clean_cause, zenoh_error_line

logger = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where `serve`/`router` listen and `robot`/`goal`/`status` connect when given no endpoint."""

KEY_PREFIX = "taskctl"
Role = Literal["listen", "connect", "router"]
Mode = Literal["peer", "client", "router"]
MODES: tuple[Mode, ...] = ("peer", "client", "router")

LOW_LATENCY_TRANSPORT: dict[str, bool] = {
    "transport/unicast/lowlatency": True,
    "transport/unicast/qos/enabled": False,
}
"""Set on every session unless its Zenoh file names either key (Zenoh requires QoS off)."""

ZENOH_RUNTIME = "(rx: (worker_threads: 1))"
"""The `ZENOH_RUNTIME` environment default: one receive worker, so a sample is read and handed
to its callback on the same thread (Zenoh's default of two adds a thread wake-up per sample)."""

_BAD_NAME_CHARS = set("/*$?#\\ \t\r\n")


def parse_zenoh_config(path: Path, overrides: Sequence[str] = ()) -> Callable[[str], Any]:
    """Parse a Zenoh config file with Zenoh itself, then apply ``KEY:VALUE`` overrides.

    Returns a getter: key (e.g. "listen/endpoints") → its JSON value. Raises ConfigError with
    one line (Zenoh's own reason) when Zenoh rejects the file or an override.
    """
    try:
        config = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh rejects the config: {zenoh_error_line(exc)}") from exc
    for override in overrides:
        key, sep, value = override.partition(":")
        if not (sep and key and value):
            raise ConfigError(f'--cfg {override!r}: expected KEY:VALUE, e.g. mode:"client"')
        try:
            config.insert_json5(key, value)
        except zenoh.ZError as exc:
            raise ConfigError(
                f"--cfg {key}: zenoh rejects the value: {zenoh_error_line(exc)}"
            ) from exc

    def get(key: str) -> Any:
        return json.loads(config.get_json(key))

    return get


# --- keys --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotKeys:
    """The key expressions of one robot: `taskctl/<robot>/...`."""

    robot: str

    def _key(self, leaf: str) -> str:
        return f"{KEY_PREFIX}/{self.robot}/{leaf}"

    @property
    def goal(self) -> str:
        """Goals, put by anyone."""
        return self._key("goal")

    @property
    def state(self) -> str:
        """Joint states, put by the robot."""
        return self._key("state")

    @property
    def command(self) -> str:
        """Commands, put by the controller each tick."""
        return self._key("command")

    @property
    def status(self) -> str:
        """Status, put by the controller at a lower rate."""
        return self._key("status")

    @property
    def info(self) -> str:
        """Queryable of the controller: URDF, joints and task stack."""
        return self._key("info")

    @property
    def alive_controller(self) -> str:
        """Liveliness token of the controller serving this robot."""
        return self._key("alive/controller")

    @property
    def alive_robot(self) -> str:
        """Liveliness token of the robot (or simulator) process."""
        return self._key("alive/robot")

    @property
    def health(self) -> str:
        """Health of the robot process (lease holder, guard counts), put by the robot."""
        return self._key("health")

    @property
    def resume(self) -> str:
        """Resume requests: arm motion after a stop without a new goal (`taskctl resume`)."""
        return self._key("resume")

    @property
    def lease(self) -> str:
        """Liveliness tokens of the controllers holding (or claiming) the robot's lease."""
        return self._key("lease/*")

    def lease_token(self, controller: str) -> str:
        """The lease token of one controller id (see taskctl.link.lease)."""
        return self._key(f"lease/{controller}")


def robot_keys(robot: str) -> RobotKeys:
    """Keys for `robot`; the name must be one non-empty key chunk (no '/', '*', '$', '?')."""
    if not robot or any(c in _BAD_NAME_CHARS for c in robot):
        raise ConfigError(
            f"robot name {robot!r} cannot be used in a key expression; expected a non-empty "
            "name without '/', '*', '$', '?', '#', '\\' or spaces"
        )
    return RobotKeys(robot)


# --- session configuration ---------------------------------------------------------------------


def estop_key(robot: str) -> str:
    """The e-stop key of `robot`: `taskctl/<robot>/estop` (see EStopLatch)."""
    return f"{KEY_PREFIX}/{robot_keys(robot).robot}/estop"


@dataclass(frozen=True)
class LinkSettings:
    """How to open a session: endpoints from flags, an optional Zenoh JSON5 file, a mode.

    Empty `listen`/`connect` mean "not given": the file's endpoints apply, else the role's
    default (see the module docstring). `mode` None: the file's mode, else by role.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: Mode | None = None
    config_file: Path | None = None

    def describe(self) -> str:
        """Where this session's settings come from, for error messages."""
        if self.config_file is not None:
            return str(self.config_file)
        parts = [f"listen {', '.join(self.listen)}"] if self.listen else []
        parts += [f"connect {', '.join(self.connect)}"] if self.connect else []
        return "; ".join(parts) or "the default settings"


def _is_set(config: zenoh.Config, default: zenoh.Config, key: str) -> bool:
    return bool(config.get_json(key) != default.get_json(key))


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    config.insert_json5(key, json.dumps(value))


def build_config(settings: LinkSettings, role: Role) -> tuple[zenoh.Config, Mode, list[str]]:
    """Return the Zenoh config, its mode and its listen endpoints; raise LinkError if invalid."""
    where = settings.describe()
    default = zenoh.Config()
    if settings.config_file is not None:
        try:
            config = zenoh.Config.from_file(str(settings.config_file))
        except (zenoh.ZError, OSError, ValueError) as exc:
            raise LinkError(
                f"cannot read Zenoh config {settings.config_file}: {clean_cause(exc)}"
            ) from exc
    else:
        config = zenoh.Config()
    try:
        for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
            if not _is_set(config, default, key):
                _insert(config, key, False)
        if not _names_transport_keys(settings.config_file):
            for key, value in LOW_LATENCY_TRANSPORT.items():
                _insert(config, key, value)
        listen = list(settings.listen)
        connect = list(settings.connect)
        file_listen = _is_set(config, default, "listen/endpoints")
        file_connect = _is_set(config, default, "connect/endpoints")
        if not (listen or connect or file_listen or file_connect):
            if role == "connect":
                connect = [DEFAULT_ENDPOINT]
            else:
                listen = [DEFAULT_ENDPOINT]
        if listen or not file_listen:
            _insert(config, "listen/endpoints", listen)
        if connect or not file_connect:
            _insert(config, "connect/endpoints", connect)
        mode: Mode
        if settings.mode is not None:
            mode = settings.mode
        elif _is_set(config, default, "mode"):
            mode = json.loads(config.get_json("mode"))
        elif role == "router":
            mode = "router"
        else:
            mode = "peer" if _listens(config) else "client"
        _insert(config, "mode", mode)
        if mode == "client":
            _insert(config, "listen/endpoints", [])
        endpoints = _endpoints(config.get_json("listen/endpoints"), mode)
    except (zenoh.ZError, ValueError) as exc:
        raise LinkError(f"invalid Zenoh settings ({where}): {clean_cause(exc)}") from exc
    return config, mode, endpoints


def _names_transport_keys(path: Path | None) -> bool:
    """True if the Zenoh file names `lowlatency` or `qos`: it then decides both.

    Read from the text, because a value equal to Zenoh's default (`qos: {enabled: true}`)
    cannot be told from an absent one in the parsed config.
    """
    if path is None:
        return False
    try:
        text = path.read_text(errors="replace")
    except OSError:  # Zenoh has just read it; gone since: Zenoh's values stand
        return True
    return re.search(r"\b(lowlatency|qos)\b", text) is not None


def _listens(config: zenoh.Config) -> bool:
    return bool(_endpoints(config.get_json("listen/endpoints"), "peer"))


def _endpoints(raw: Any, mode: Mode) -> list[str]:
    value = json.loads(raw) if isinstance(raw, str) else raw
    if isinstance(value, dict):
        value = value.get(mode, [])
    return [str(v) for v in value] if isinstance(value, list) else []


def read_zenoh_file(path: Path) -> dict[str, Any]:
    """Validate a Zenoh JSON5 file and return its `metadata` object.

    taskctl reads its own settings from `metadata.taskctl`; raise ConfigError if Zenoh
    rejects the file.
    """
    try:
        config = zenoh.Config.from_file(str(path))
        raw = config.get_json("metadata")
    except (zenoh.ZError, OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a valid Zenoh config: {clean_cause(exc)}") from exc
    value = json.loads(raw) if isinstance(raw, str) else raw
    return value if isinstance(value, dict) else {}


# --- the link ----------------------------------------------------------------------------------


class Publisher:
    """A declared publisher on one key; every put carries the JSON encoding."""

    def __init__(self, publisher: zenoh.Publisher, key: str) -> None:
        self._publisher = publisher
        self.key = key

    def put(self, payload: bytes) -> None:
        """Publish `payload`; errors (e.g. a closed session) are logged, not raised."""
        try:
            self._publisher.put(payload, encoding=ENCODING)
        except zenoh.ZError as exc:
            logger.debug("put on %s failed: %s", self.key, clean_cause(exc))

    @property
    def matched(self) -> bool:
        """True when at least one subscriber matches this key."""
        try:
            # The stub says bool; zenoh 1.10 returns a MatchingStatus with `.matching`.
            status: Any = self._publisher.matching_status
            return bool(getattr(status, "matching", status))
        except zenoh.ZError:
            return False

    def wait_matched(self, timeout_s: float) -> bool:
        """Poll until a subscriber matches or `timeout_s` passes; return whether one does."""
        deadline = time.monotonic() + timeout_s
        while not self.matched:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True


class Link(Closing):
    """One Zenoh session with taskctl's conventions. A context manager: exit closes it."""

    def __init__(self, session: zenoh.Session, mode: Mode, listen: Sequence[str]) -> None:
        self._session = session
        self.mode = mode
        self.listen = tuple(listen)
        self._entities: list[Any] = []
        self._closed = False
        self._lock = threading.Lock()

    @classmethod
    def open(
        cls,
        settings: LinkSettings,
        role: Role,
        *,
        wait_s: float = 0.0,
        stop: threading.Event | None = None,
    ) -> Link:
        """Open a session; raise LinkError with the cause if it cannot be opened.

        A client retries for up to `wait_s` (until `stop` is set) while nothing listens at
        its endpoints.
        """
        config, mode, listen = build_config(settings, role)
        os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)  # read when Zenoh first needs it
        deadline = time.monotonic() + wait_s
        while True:
            try:
                session = zenoh.open(config)
            except zenoh.ZError as exc:
                retry = (
                    mode == "client"
                    and time.monotonic() < deadline
                    and not (stop is not None and stop.is_set())
                )
                if retry:
                    time.sleep(0.1)
                    continue
                raise LinkError(
                    f"cannot open Zenoh session with {settings.describe()}: {clean_cause(exc)}"
                ) from exc
            logger.info("zenoh session open: mode %s, listen %s", mode, listen or "-")
            return cls(session, mode, listen)

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._session.close()  # type: ignore[no-untyped-call]  # untyped in the stub
        except zenoh.ZError as exc:  # closing twice or during interpreter exit
            logger.debug("closing zenoh session: %s", clean_cause(exc))

    def publisher(self, key: str, *, reliable: bool = False) -> Publisher:
        """Declare a JSON publisher on `key`.

        `reliable` blocks rather than drops on congestion (for one-off messages: a goal).
        """
        congestion = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        pub = self._session.declare_publisher(
            key, encoding=zenoh.Encoding(ENCODING), congestion_control=congestion
        )
        self._entities.append(pub)
        return Publisher(pub, key)

    def put(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        """Publish one JSON sample on `key` without declaring a publisher."""
        congestion = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        try:
            self._session.put(key, payload, encoding=ENCODING, congestion_control=congestion)
        except zenoh.ZError as exc:
            logger.debug("put on %s failed: %s", key, clean_cause(exc))

    def subscribe(self, key: str, callback: Callable[[bytes], None]) -> None:
        """Call `callback(payload)` for each sample on `key`.

        It runs on Zenoh's receiving thread itself (`indirect=False`: no hand-off to a Python
        thread, one wake-up less per sample): keep it short and never block in it, store the
        latest value only. Exceptions in the callback are logged, never raised.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            try:
                callback(sample.payload.to_bytes())
            except Exception:
                logger.exception("subscriber callback on %s failed", key)

        handler = zenoh.handlers.Callback(on_sample, indirect=False)
        self._entities.append(self._session.declare_subscriber(key, handler))

    def subscribe_latest(self, key: str, capacity: int) -> LatestSamples:
        """Keep the newest `capacity` samples on `key` in a ring (taskctl.link.ring)."""
        subscriber = self._session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))
        self._entities.append(subscriber)
        return LatestSamples(subscriber)

    def declare_token(self, key: str) -> None:
        """Declare a liveliness token on `key`, alive until the session closes."""
        self._entities.append(self._session.liveliness().declare_token(key))

    def liveliness_keys(self, key: str, timeout_s: float) -> list[str]:
        """The keys of the liveliness tokens on `key` alive now (waits up to timeout_s)."""
        replies = self._session.liveliness().get(key, timeout=timeout_s)
        return [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]

    def watch_liveliness(self, key: str, on_change: Callable[[str, bool], None]) -> None:
        """Call `on_change(token_key, alive)` for tokens on `key`, existing ones included."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                logger.exception("liveliness callback on %s failed", key)

        self._entities.append(
            self._session.liveliness().declare_subscriber(key, on_sample, history=True)
        )

    def serve(self, key: str, reply: Callable[[], bytes]) -> None:
        """Declare a queryable on `key` answering each query with `reply()` (JSON)."""

        def on_query(query: zenoh.Query) -> None:
            try:
                query.reply(key, reply(), encoding=ENCODING)
            except Exception:
                logger.exception("queryable %s failed", key)

        self._entities.append(self._session.declare_queryable(key, on_query))

    def get(self, key: str, timeout_s: float) -> list[bytes]:
        """Query `key`; return the payloads of the successful replies."""
        out: list[bytes] = []
        for reply in self._session.get(key, timeout=timeout_s):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out
