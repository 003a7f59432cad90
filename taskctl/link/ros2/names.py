"""ROS 2 names on rmw_zenoh's wire: distributions, type names and hashes, keys, tokens, GIDs.

Written from ros2/rmw_zenoh (release branches humble 0.1.9, jazzy 0.2.10, kilted, lyrical,
rolling; `src/detail/liveliness_utils.cpp`, `type_support_common.cpp`, `qos.cpp`,
`rmw_publisher_data.cpp`, `rmw_subscription_data.cpp`):

- data key `<domain>/<topic without leading and trailing '/'>/<dds type>/<type hash>`, where
  the DDS type of `pkg/msg/Name` is `pkg::msg::dds_::Name_` and the type hash is the RIHS01
  string on Iron and later and the literal `TypeHashNotSupported` on Humble;
- liveliness token `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/
  <node>[/<topic>/<dds type>/<type hash>/<qos>]`, kind NN (node), MP (publisher), MS
  (subscription), every '/' inside a part replaced by '%';
- the entity GID: the XXH3-128 hash of the whole token, low 64 bits then high 64 bits, each
  little-endian (16 bytes).

Nothing here opens a session; `taskctl.link.ros2.node` does.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

import xxhash
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from taskctl.errors import ConfigError

ADMIN_SPACE = "@ros2_lv"
TYPE_HASH_NOT_SUPPORTED = "TypeHashNotSupported"
EntityKind = Literal["NN", "MP", "MS"]

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"


@dataclass(frozen=True)
class Distro:
    """A ROS 2 distribution as rmw_zenoh puts it on the wire.

    type_hashes: the data keys and tokens carry RIHS01 type hashes (Iron and later); Humble's
    carry `TypeHashNotSupported`. store: the rosbags type store of its message definitions.
    """

    name: str
    type_hashes: bool
    store: Stores


DISTROS: dict[str, Distro] = {
    d.name: d
    for d in (
        Distro("humble", False, Stores.ROS2_HUMBLE),
        Distro("jazzy", True, Stores.ROS2_JAZZY),
        Distro("kilted", True, Stores.ROS2_KILTED),
        Distro("lyrical", True, Stores.ROS2_LYRICAL),
        Distro("rolling", True, Stores.LATEST),
    )
}
"""The distributions rmw_zenoh is released for (it has no Iron release)."""

DEFAULT_DISTRO = "jazzy"

_TYPESTORES: dict[Stores, Typestore] = {}


def distro(name: str) -> Distro:
    """The distribution called `name`; raise ConfigError listing the known ones."""
    try:
        return DISTROS[name]
    except KeyError:
        raise ConfigError(
            f"unknown ROS 2 distribution {name!r}; expected one of {', '.join(DISTROS)}"
        ) from None


def typestore(d: Distro) -> Typestore:
    """The rosbags type store of `d` (built once per process)."""
    store = _TYPESTORES.get(d.store)
    if store is None:
        store = _TYPESTORES[d.store] = get_typestore(d.store)
    return store


def dds_type_name(ros_type: str) -> str:
    """`pkg/msg/Name` → `pkg::msg::dds_::Name_` (rmw_zenoh's type_support_common.cpp)."""
    package, kind, name = _split_type(ros_type)
    return f"{package}::{kind}::dds_::{name}_"


def ros_type_name(dds_type: str) -> str:
    """`pkg::msg::dds_::Name_` → `pkg/msg/Name`; other names are returned unchanged."""
    parts = dds_type.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return dds_type


def type_hash(ros_type: str, d: Distro) -> str:
    """The type-hash part of keys and tokens: RIHS01_<64 hex> or `TypeHashNotSupported`."""
    _split_type(ros_type)
    if not d.type_hashes:
        return TYPE_HASH_NOT_SUPPORTED
    return str(typestore(d).hash_rihs01(ros_type))


def _split_type(ros_type: str) -> tuple[str, str, str]:
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", p) for p in parts):
        raise ConfigError(f"ROS type {ros_type!r}: expected 'package/msg/Name'")
    return parts[0], parts[1], parts[2]


_TOPIC = re.compile(r"/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
_NODE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def topic_name(topic: str, what: str = "topic") -> str:
    """The fully qualified topic: a leading '/' added; raise ConfigError if not a ROS name."""
    if not _TOPIC.fullmatch(topic) or topic.startswith("~"):
        raise ConfigError(
            f"{what} {topic!r} is not a ROS 2 topic name; expected e.g. '/joint_states' "
            "(letters, digits, '_', separated by '/')"
        )
    return topic if topic.startswith("/") else "/" + topic


def node_name(name: str) -> str:
    """`name` if it is a valid ROS 2 node name, else raise ConfigError."""
    if not _NODE.fullmatch(name):
        raise ConfigError(f"ROS 2 node name {name!r}: expected letters, digits and '_'")
    return name


def domain_id(value: int) -> int:
    """`value` if it is a ROS domain id (0 to 232), else raise ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 232:
        raise ConfigError(f"ROS domain id must be an integer in [0, 232], got {value!r}")
    return value


def topic_key(domain: int, topic: str, ros_type: str, d: Distro) -> str:
    """The Zenoh key a ROS 2 topic's samples travel on."""
    return f"{domain}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash(ros_type, d)}"


# --- QoS in tokens -----------------------------------------------------------------------------

RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
_DEFAULT = (RELIABLE, VOLATILE, KEEP_LAST, 42)
"""rmw_zenoh's default profile (qos.cpp): reliable, volatile, keep last 42, infinite times."""


@dataclass(frozen=True)
class Qos:
    """The QoS policies taskctl uses (rmw enum values); deadline, lifespan, liveliness default."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    def keyexpr(self) -> str:
        """The token's QoS part: each value written only where it differs from the default.

        `<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>`
        (liveliness_utils.cpp qos_to_keyexpr).
        """
        values = (self.reliability, self.durability, self.history, self.depth)
        rel, dur, hist, depth = (
            "" if v == d else str(v) for v, d in zip(values, _DEFAULT, strict=True)
        )
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"


# --- liveliness tokens -------------------------------------------------------------------------


def mangle(name: str) -> str:
    """Every '/' replaced by '%' (a token part may not contain '/')."""
    return name.replace("/", "%")


def demangle(part: str) -> str:
    """Every '%' replaced by '/'."""
    return part.replace("%", "/")


@dataclass(frozen=True)
class NodeIdentity:
    """Who a token belongs to: domain, Zenoh session id (hex), node id, namespace, name."""

    domain: int
    zid: str
    node_id: int
    namespace: str = "/"
    name: str = "taskctl"
    enclave: str = "/"


def node_token(node: NodeIdentity) -> str:
    """The node's liveliness token (its entity id is its node id)."""
    return _token(node, node.node_id, "NN")


def endpoint_token(
    node: NodeIdentity,
    entity_id: int,
    kind: Literal["MP", "MS"],
    topic: str,
    ros_type: str,
    d: Distro,
    qos: Qos,
) -> str:
    """The liveliness token of a publisher (MP) or subscription (MS) of `node`."""
    tail = (
        f"/{mangle(topic)}/{mangle(dds_type_name(ros_type))}/"
        f"{mangle(type_hash(ros_type, d))}/{qos.keyexpr()}"
    )
    return _token(node, entity_id, kind) + tail


def _token(node: NodeIdentity, entity_id: int, kind: EntityKind) -> str:
    return (
        f"{ADMIN_SPACE}/{node.domain}/{node.zid}/{node.node_id}/{entity_id}/{kind}/"
        f"{mangle(node.enclave)}/{mangle(node.namespace)}/{mangle(node.name)}"
    )


def gid(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh derives from an entity's token (XXH3-128, low half first)."""
    return int(xxhash.xxh3_128_intdigest(token.encode())).to_bytes(16, "little")


@dataclass(frozen=True)
class Endpoint:
    """A publisher or subscription seen in the ROS graph (parsed from its token).

    node: the node's full name as `ros2 node list` shows it (namespace + name).
    """

    kind: Literal["MP", "MS"]
    node: str
    topic: str
    ros_type: str
    type_hash: str


def parse_endpoint(token: str) -> Endpoint | None:
    """The endpoint a token describes, or None for a node token or a foreign key."""
    parts = token.split("/")
    if len(parts) < 13 or parts[0] != ADMIN_SPACE or parts[5] not in ("MP", "MS"):
        return None
    namespace, node = demangle(parts[7]), demangle(parts[8])
    kind: Literal["MP", "MS"] = "MP" if parts[5] == "MP" else "MS"
    path = f"{namespace.rstrip('/')}/{node}"
    return Endpoint(kind, path, demangle(parts[9]), ros_type_name(demangle(parts[10])), parts[11])
