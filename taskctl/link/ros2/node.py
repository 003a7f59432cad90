"""A ROS 2 node on rmw_zenoh's wire, without ROS: one Zenoh session, tokens, pub/sub.

The session is a Zenoh client of the robot's `rmw_zenohd` router (default
tcp/127.0.0.1:7447, rmw_zenoh's own default), multicast scouting off, none of taskctl's
low-latency transport settings (the router does not use them, and both ends must agree). A Zenoh
JSON5 file may replace these defaults; router endpoints given as flags override its connect list.

What a ROS 2 peer sees of it (rmw_zenoh's graph cache reads the liveliness tokens):
`ros2 node list` shows the node, `ros2 topic list/info` its publishers and subscriptions with
their types and QoS. Every sample it publishes carries rmw_zenoh's attachment (sequence number
from 1, source timestamp, the publisher's GID); a sample without one is dropped on receipt,
as rmw_zenoh drops it.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from taskctl.closing import Closing
from taskctl.errors import LinkError, MessageError
from taskctl.link.ros2.attachment import (
    Attachment,
    decode_attachment,
    encode_attachment,
    is_legacy_attachment,
)
from taskctl.link.ros2.names import (
    ADMIN_SPACE,
    DEFAULT_DISTRO,
    RELIABLE,
    Distro,
    Endpoint,
    NodeIdentity,
    Qos,
    distro,
    domain_id,
    endpoint_token,
    gid,
    node_name,
    node_token,
    parse_endpoint,
    topic_key,
    topic_name,
)
from taskctl.link.session import ZENOH_RUNTIME
from taskctl.runtime.problems import ProblemLog

logger = logging.getLogger(__name__)

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
"""Where rmw_zenohd listens by default (rmw_zenoh's DEFAULT_RMW_ZENOH_ROUTER_CONFIG)."""


def _clean(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


@dataclass(frozen=True)
class Ros2Settings:
    """How taskctl joins a ROS 2 graph: router endpoints, domain, distribution, node name.

    config_file: a Zenoh JSON5 file for the session (TLS, other modes); `router` endpoints
    override its connect list when given (empty `router`: the file's, else DEFAULT_ROUTER).
    """

    router: tuple[str, ...] = ()
    domain_id: int = 0
    distro: str = DEFAULT_DISTRO
    node_name: str = "taskctl"
    namespace: str = "/"
    config_file: Path | None = None

    def validate(self) -> Ros2Settings:
        """Return self or raise ConfigError."""
        domain_id(self.domain_id)
        distro(self.distro)
        node_name(self.node_name)
        if self.namespace != "/":
            topic_name(self.namespace, "node namespace")
        return self


def _config(settings: Ros2Settings) -> zenoh.Config:
    default = zenoh.Config()
    try:
        config = (
            zenoh.Config.from_file(str(settings.config_file))
            if settings.config_file is not None
            else zenoh.Config()
        )

        def is_set(key: str) -> bool:
            return bool(config.get_json(key) != default.get_json(key))

        if not is_set("scouting/multicast/enabled"):
            config.insert_json5("scouting/multicast/enabled", "false")
        if not is_set("mode"):
            config.insert_json5("mode", json.dumps("client"))
        if settings.router or not is_set("connect/endpoints"):
            config.insert_json5(
                "connect/endpoints", json.dumps(list(settings.router or [DEFAULT_ROUTER]))
            )
    except (zenoh.ZError, OSError, ValueError) as exc:
        where = settings.config_file or ", ".join(settings.router)
        raise LinkError(f"invalid Zenoh settings for ROS 2 ({where}): {_clean(exc)}") from exc
    return config


class Ros2Publisher:
    """Publishes CDR payloads on one topic, each with rmw_zenoh's attachment."""

    def __init__(self, publisher: zenoh.Publisher, key: str, token: str) -> None:
        self._publisher = publisher
        self.key = key
        self.token = token
        self.gid = gid(token)
        self._lock = threading.Lock()
        self._seq = 1  # rmw_publisher_data.cpp: sequence_number_(1)
        self.sent = 0

    def put(self, payload: bytes) -> None:
        """Publish one message; errors (a closed session) are logged, not raised."""
        with self._lock:
            seq = self._seq
            self._seq += 1
        attachment = encode_attachment(Attachment(seq, time.time_ns(), self.gid))
        try:
            self._publisher.put(payload, attachment=attachment)
        except zenoh.ZError as exc:
            logger.debug("put on %s failed: %s", self.key, _clean(exc))
            return
        self.sent += 1

    @property
    def matched(self) -> bool:
        """True when a subscriber on the robot's side matches this topic's key."""
        try:
            status = self._publisher.matching_status
            return bool(getattr(status, "matching", status))
        except zenoh.ZError:
            return False


@dataclass
class SubscriptionCounts:
    """What one subscription received: taken, and dropped for lack of a valid attachment.

    legacy_attachment: of the bad ones, those in the keyed layout of rmw_zenoh releases before
    the 33-byte one (taskctl.link.ros2.attachment).
    """

    taken: int = 0
    no_attachment: int = 0
    bad_attachment: int = 0
    legacy_attachment: int = 0


class Ros2Node(Closing):
    """One ROS 2 node: the Zenoh session, its liveliness tokens, publishers, subscriptions."""

    def __init__(self, session: zenoh.Session, settings: Ros2Settings) -> None:
        self._session = session
        self.settings = settings
        self.distro: Distro = distro(settings.distro)
        self.domain = settings.domain_id
        self.identity = NodeIdentity(
            settings.domain_id, str(session.zid()), 0, settings.namespace, settings.node_name
        )
        self._next_id = 1  # the node is entity 0; its endpoints follow (rmw_context_impl_s)
        self._entities: list[object] = []
        self._closed = False
        self._lock = threading.Lock()
        self._problems = ProblemLog()
        self.token = node_token(self.identity)
        self._entities.append(session.liveliness().declare_token(self.token))

    @classmethod
    def open(
        cls, settings: Ros2Settings, *, wait_s: float = 0.0, stop: threading.Event | None = None
    ) -> Ros2Node:
        """Connect to the router; retry for up to `wait_s` (until `stop`); raise LinkError."""
        settings.validate()
        config = _config(settings)
        # the process's Zenoh runtime is built by its first session: the same one rx worker
        # as taskctl's own sessions (taskctl.link.session), whichever opens first
        os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                session = zenoh.open(config)
            except zenoh.ZError as exc:
                if time.monotonic() < deadline and not (stop is not None and stop.is_set()):
                    time.sleep(0.1)
                    continue
                where = ", ".join(settings.router) or settings.config_file or DEFAULT_ROUTER
                raise LinkError(
                    f"cannot reach the ROS 2 router (rmw_zenohd) at {where}: {_clean(exc)}"
                ) from exc
            try:
                return cls(session, settings)
            except BaseException:
                session.close()  # type: ignore[no-untyped-call]  # untyped in the stub
                raise

    def close(self) -> None:
        """Undeclare the tokens and close the session (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._session.close()  # type: ignore[no-untyped-call]  # untyped in the stub
        except zenoh.ZError as exc:
            logger.debug("closing the ROS 2 session: %s", _clean(exc))

    def _entity_id(self) -> int:
        with self._lock:
            entity_id = self._next_id
            self._next_id += 1
        return entity_id

    def publisher(self, topic: str, ros_type: str, qos: Qos | None = None) -> Ros2Publisher:
        """Declare a publisher of `ros_type` on `topic` and its liveliness token."""
        qos = qos or Qos()
        topic = topic_name(topic)
        key = topic_key(self.domain, topic, ros_type, self.distro)
        token = endpoint_token(
            self.identity, self._entity_id(), "MP", topic, ros_type, self.distro, qos
        )
        reliability = (
            zenoh.Reliability.RELIABLE
            if qos.reliability == RELIABLE
            else zenoh.Reliability.BEST_EFFORT
        )
        pub = self._session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP, reliability=reliability
        )
        self._entities.append(pub)
        self._entities.append(self._session.liveliness().declare_token(token))
        return Ros2Publisher(pub, key, token)

    def subscribe(
        self,
        topic: str,
        ros_type: str,
        callback: Callable[[bytes, Attachment], None],
        qos: Qos | None = None,
    ) -> SubscriptionCounts:
        """Call `callback(payload, attachment)` for each sample of `ros_type` on `topic`.

        A sample without a valid attachment is dropped and counted (rmw_zenoh drops it too).
        The callback runs on Zenoh's receiving thread: keep it short.
        """
        qos = qos or Qos()
        topic = topic_name(topic)
        key = topic_key(self.domain, topic, ros_type, self.distro)
        token = endpoint_token(
            self.identity, self._entity_id(), "MS", topic, ros_type, self.distro, qos
        )
        counts = SubscriptionCounts()

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            raw = sample.attachment
            if raw is None:
                counts.no_attachment += 1
                self._problems.report(key, "attachment", "sample without attachment dropped")
                return
            raw_bytes = raw.to_bytes()
            try:
                attachment = decode_attachment(raw_bytes, key)
            except MessageError as exc:
                counts.bad_attachment += 1
                counts.legacy_attachment += is_legacy_attachment(raw_bytes)
                self._problems.report(key, exc.field, f"sample dropped: {exc}")
                return
            counts.taken += 1
            try:
                callback(sample.payload.to_bytes(), attachment)
            except Exception:
                logger.exception("ROS 2 subscription callback on %s failed", key)

        handler = zenoh.handlers.Callback(on_sample, indirect=False)
        self._entities.append(self._session.declare_subscriber(key, handler))
        self._entities.append(self._session.liveliness().declare_token(token))
        return counts

    def endpoints(self, timeout_s: float = 1.0) -> list[Endpoint]:
        """The publishers and subscriptions alive in this domain (a liveliness query).

        Each token once, though several routes may answer for it.
        """
        found: dict[str, Endpoint] = {}
        replies = self._session.liveliness().get(
            f"{ADMIN_SPACE}/{self.domain}/**", timeout=timeout_s
        )
        for reply in replies:
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            endpoint = parse_endpoint(key)
            if endpoint is not None:
                found[key] = endpoint
        return list(found.values())
