"""rmw_zenoh's wire as taskctl writes it: keys, tokens, GIDs, attachments, CDR payloads.

Expected values are written out by hand from rmw_zenoh's source (liveliness_utils.cpp,
attachment_helpers.cpp, qos.cpp) and the CDR rules, or taken from a real ROS 2 system's
`ros2 topic info --verbose` output (the JointState type hash), never from taskctl itself.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
import pytest

from taskctl.errors import ConfigError, MessageError
from taskctl.link.ros2.attachment import (
    Attachment,
    decode_attachment,
    encode_attachment,
    is_legacy_attachment,
)
from taskctl.link.ros2.cdr import Codec
from taskctl.link.ros2.names import (
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    NodeIdentity,
    Qos,
    dds_type_name,
    distro,
    endpoint_token,
    gid,
    node_token,
    parse_endpoint,
    ros_type_name,
    topic_key,
    topic_name,
    type_hash,
)

JOINT_STATE_RIHS01 = "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
"""`ros2 topic info /joint_states --verbose` on Jazzy: 'Topic type hash: RIHS01_a13e…260e'."""

FLOAT64_MULTI_ARRAY_RIHS01 = (
    "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
)
"""Float64MultiArray's RIHS01 as independent rmw_zenoh clients pin it (not from rosbags)."""

HUMBLE, JAZZY = distro("humble"), distro("jazzy")


def test_dds_type_names_follow_rmw_zenoh() -> None:
    """pkg/msg/Name ⇄ pkg::msg::dds_::Name_ (type_support_common.cpp)."""
    assert dds_type_name(JOINT_STATE) == "sensor_msgs::msg::dds_::JointState_"
    assert dds_type_name(FLOAT64_MULTI_ARRAY) == "std_msgs::msg::dds_::Float64MultiArray_"
    assert ros_type_name("std_msgs::msg::dds_::Float64MultiArray_") == FLOAT64_MULTI_ARRAY
    with pytest.raises(ConfigError, match="expected 'package/msg/Name'"):
        dds_type_name("JointState")


def test_type_hash_is_rihs01_from_iron_on_and_a_placeholder_on_humble() -> None:
    """Jazzy carries the RIHS01 a real Jazzy system reports; Humble 'TypeHashNotSupported'."""
    assert type_hash(JOINT_STATE, JAZZY) == JOINT_STATE_RIHS01
    assert type_hash(JOINT_STATE, distro("rolling")) == JOINT_STATE_RIHS01
    assert type_hash(JOINT_STATE, HUMBLE) == "TypeHashNotSupported"
    assert type_hash(FLOAT64_MULTI_ARRAY, JAZZY) == FLOAT64_MULTI_ARRAY_RIHS01
    assert type_hash(FLOAT64_MULTI_ARRAY, distro("kilted")) == FLOAT64_MULTI_ARRAY_RIHS01
    assert type_hash(FLOAT64_MULTI_ARRAY, HUMBLE) == "TypeHashNotSupported"


def test_data_keys_for_both_distros() -> None:
    """<domain>/<topic without outer slashes>/<dds type>/<hash> (TopicInfo in liveliness_utils)."""
    assert topic_key(0, "/joint_states", JOINT_STATE, JAZZY) == (
        f"0/joint_states/sensor_msgs::msg::dds_::JointState_/{JOINT_STATE_RIHS01}"
    )
    assert topic_key(7, "/forward_velocity_controller/commands", FLOAT64_MULTI_ARRAY, HUMBLE) == (
        "7/forward_velocity_controller/commands/std_msgs::msg::dds_::Float64MultiArray_/"
        "TypeHashNotSupported"
    )


def test_topic_names_are_checked_and_made_absolute() -> None:
    """A relative name gets its '/', a name with bad characters is refused in one line."""
    assert topic_name("joint_states") == "/joint_states"
    for bad in ("/a//b", "/a/", "/a b", "", "/1abc", "~/x"):
        with pytest.raises(ConfigError, match="not a ROS 2 topic name"):
            topic_name(bad)


def test_unknown_distro_lists_the_known_ones() -> None:
    """--distro iron (no rmw_zenoh release) names the supported distributions."""
    with pytest.raises(
        ConfigError, match=r"unknown ROS 2 distribution 'iron'; expected one of humble, jazzy"
    ):
        distro("iron")


def test_qos_part_writes_only_what_differs_from_rmw_zenohs_default() -> None:
    """Default profile: reliable, volatile, keep last 42, infinite durations (qos.cpp)."""
    assert Qos(depth=42).keyexpr() == "::,:,:,:,,"
    assert Qos().keyexpr() == "::,10:,:,:,,"
    assert Qos(reliability=2, durability=1, history=2, depth=1).keyexpr() == "2:1:2,1:,:,:,,"


IDENTITY = NodeIdentity(domain=0, zid="1f2e3d4c5b6a79881f2e3d4c5b6a7988", node_id=0)


def test_node_and_endpoint_tokens() -> None:
    """Token layout of liveliness_utils.cpp: every '/' inside a part becomes '%'."""
    assert node_token(IDENTITY) == (
        "@ros2_lv/0/1f2e3d4c5b6a79881f2e3d4c5b6a7988/0/0/NN/%/%/taskctl"
    )
    token = endpoint_token(
        IDENTITY,
        3,
        "MP",
        "/forward_velocity_controller/commands",
        FLOAT64_MULTI_ARRAY,
        HUMBLE,
        Qos(),
    )
    assert token == (
        "@ros2_lv/0/1f2e3d4c5b6a79881f2e3d4c5b6a7988/0/3/MP/%/%/taskctl/"
        "%forward_velocity_controller%commands/std_msgs::msg::dds_::Float64MultiArray_/"
        "TypeHashNotSupported/::,10:,:,:,,"
    )
    endpoint = parse_endpoint(token)
    assert endpoint is not None
    assert (endpoint.kind, endpoint.node, endpoint.topic, endpoint.ros_type) == (
        "MP",
        "/taskctl",
        "/forward_velocity_controller/commands",
        FLOAT64_MULTI_ARRAY,
    )
    assert parse_endpoint(node_token(IDENTITY)) is None


def test_gid_is_xxh3_128_low_half_first() -> None:
    """XXH3-128("") = 99aa06d3014798d8_6001c324468d497f, low64 then high64, little-endian.

    The value is xxHash's own test vector; the byte order is rmw_zenoh's memcpy of low64, high64.
    """
    assert gid("") == bytes.fromhex("7f498d4624c30160d8984701d306aa99")
    assert len(gid(node_token(IDENTITY))) == 16


GIDS_FROM_RMW_ZENOH = {
    "@ros2_lv/0/1f2e3d4c5b6a79881f2e3d4c5b6a7988/0/0/NN/%/%/taskctl": (
        "2264d165f2a818265e32e20514e95519"
    ),
    "@ros2_lv/0/1f2e3d4c5b6a79881f2e3d4c5b6a7988/0/1/MS/%/%/taskctl/%joint_states/"
    "sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported/::,10:,:,:,,": (
        "7f5c9e34423ac3bdfbd67d292c9bfdd6"
    ),
    "@ros2_lv/0/1f2e3d4c5b6a79881f2e3d4c5b6a7988/0/2/MP/%/%/taskctl/"
    "%forward_velocity_controller%commands/std_msgs::msg::dds_::Float64MultiArray_/"
    "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f/::,10:,:,:,,": (
        "f434cd14f947770e03bf5dedace8236c"
    ),
    "@ros2_lv/0/1f2e3d4c5b6a79881f2e3d4c5b6a7988/0/2/MP/%/%/taskctl/"
    "%a%very_long_namespace_for_the_arm_in_the_cell_number_seven%forward_velocity_controller"
    "%commands/std_msgs::msg::dds_::Float64MultiArray_/"
    "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f/::,10:,:,:,,": (
        "9afe1b979059a1c2a1c4780347bee419"
    ),
}
"""Token → GID as rmw_zenoh computes it: its own simplified_xxhash3.cpp (ros2/rmw_zenoh rolling
bfc065f8), compiled with g++, fed these tokens, the GID memcpy'd low64 then high64 as in
liveliness_utils.cpp. 62, 146, 225 and 284 bytes: XXH3's 17-128, 129-240 and >240 paths."""


def test_gid_equals_rmw_zenohs_own_hash() -> None:
    """The GID taskctl computes (PyPI xxhash) is rmw_zenoh's own C++ XXH3 of real tokens."""
    for token, expected in GIDS_FROM_RMW_ZENOH.items():
        assert gid(token).hex() == expected, token


def test_attachment_bytes() -> None:
    """int64 seq, int64 stamp, then the GID as a sequence: LEB128 length 0x10 and 16 bytes."""
    g = bytes(range(16))
    raw = encode_attachment(Attachment(5, 1_700_000_000_123_456_789, g))
    assert raw == struct.pack("<qq", 5, 1_700_000_000_123_456_789) + b"\x10" + g
    assert len(raw) == 33
    assert decode_attachment(raw, "k") == Attachment(5, 1_700_000_000_123_456_789, g)


def test_bad_attachments_are_refused() -> None:
    """Too short, or a GID that is not 16 bytes (rmw_zenoh's deserializer refuses it)."""
    with pytest.raises(MessageError, match="attachment"):
        decode_attachment(b"\x01" * 10, "k")
    with pytest.raises(MessageError, match="GID of 15 bytes"):
        decode_attachment(struct.pack("<qq", 1, 2) + b"\x0f" + bytes(15), "k")
    with pytest.raises(MessageError, match="gid"):
        encode_attachment(Attachment(1, 2, bytes(8)))


def _legacy_attachment(seq: int, stamp: int, g: bytes) -> bytes:
    """rmw_zenoh before PR #601: zenoh-ext strings (LEB128 length, UTF-8) before each value."""

    def key(name: str) -> bytes:
        return bytes([len(name)]) + name.encode()

    return (
        key("sequence_number")
        + struct.pack("<q", seq)
        + key("source_timestamp")
        + struct.pack("<q", stamp)
        + key("source_gid")
        + b"\x10"
        + g
    )


def test_the_attachment_of_rmw_zenoh_before_601_is_named() -> None:
    """The keyed layout (jazzy < 0.2.4, humble < 0.1.2) is refused, naming the releases to get.

    Read as the current layout, its first 16 bytes would pass for two int64 and the GID check
    would fail with a misleading 'GID of N bytes'; it must say which rmw_zenoh to update.
    """
    raw = _legacy_attachment(1, 1_700_000_000_000_000_000, bytes(range(16)))
    assert is_legacy_attachment(raw)
    assert not is_legacy_attachment(encode_attachment(Attachment(1, 2, bytes(16))))
    with pytest.raises(
        MessageError, match=r"before humble 0\.1\.2, jazzy 0\.2\.4.*update rmw_zenoh"
    ):
        decode_attachment(raw, "k")


# --- CDR, against a hand-written little-endian encoder -----------------------------------------


class _Cdr:
    """The CDR rules for these two types: 4-byte header, alignment relative to the body."""

    def __init__(self) -> None:
        self.body = bytearray()

    def align(self, n: int) -> None:
        while len(self.body) % n:
            self.body.append(0)

    def u32(self, v: int) -> None:
        self.align(4)
        self.body += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.body += struct.pack("<i", v)

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.u32(len(data))
        self.body += data

    def doubles(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.align(8)
            self.body += struct.pack(f"<{len(values)}d", *values)

    def bytes(self) -> bytes:
        return b"\x00\x01\x00\x00" + bytes(self.body)


def _joint_state_cdr(
    names: list[str], pos: list[float], vel: list[float], eff: list[float], sec: int, nsec: int
) -> bytes:
    w = _Cdr()
    w.i32(sec)
    w.u32(nsec)
    w.string("")
    w.u32(len(names))
    for name in names:
        w.string(name)
    for values in (pos, vel, eff):
        w.doubles(values)
    return w.bytes()


def test_joint_state_cdr_matches_the_hand_written_encoding() -> None:
    """Encode equals the hand-built bytes; decode reads them back."""
    codec = Codec(JAZZY)
    expected = _joint_state_cdr(["a", "bc"], [1.0, -2.5], [0.25, 0.0], [], 12, 345)
    got = codec.encode_joint_state(
        ["a", "bc"],
        np.array([1.0, -2.5]),
        np.array([0.25, 0.0]),
        np.array([]),
        12 * 1_000_000_000 + 345,
    )
    assert got == expected
    msg = Codec(HUMBLE).decode_joint_state(expected, "k")
    assert msg.names == ("a", "bc")
    assert msg.position.tolist() == [1.0, -2.5]
    assert msg.velocity.tolist() == [0.25, 0.0]
    assert msg.effort.size == 0
    assert msg.stamp_ns == 12_000_000_345


def test_float64_multi_array_cdr_matches_the_hand_written_encoding() -> None:
    """Empty layout (no dims, offset 0), then the data, 8-aligned."""
    w = _Cdr()
    w.u32(0)  # layout.dim: empty sequence
    w.u32(0)  # layout.data_offset
    w.doubles([0.5, -1.0, 3.0])
    codec = Codec(JAZZY)
    assert codec.encode_multi_array(np.array([0.5, -1.0, 3.0])) == w.bytes()
    assert codec.decode_multi_array(w.bytes(), "k").tolist() == [0.5, -1.0, 3.0]


def test_bad_joint_states_are_refused() -> None:
    """Another type's payload, a truncated one, mismatched sizes, NaN, no CDR header."""
    codec = Codec(JAZZY)
    multi = codec.encode_multi_array(np.array([1.0, 2.0]))
    with pytest.raises(MessageError, match="not a sensor_msgs/msg/JointState"):
        codec.decode_joint_state(multi, "k")
    good = _joint_state_cdr(["a"], [1.0], [], [], 0, 0)
    with pytest.raises(MessageError, match="payload"):
        codec.decode_joint_state(good[:-4], "k")
    with pytest.raises(MessageError, match=r"'position': 2 values for 1 names"):
        codec.decode_joint_state(_joint_state_cdr(["a"], [1.0, 2.0], [], [], 0, 0), "k")
    with pytest.raises(MessageError, match=r"'velocity': not every value is finite"):
        codec.decode_joint_state(_joint_state_cdr(["a"], [1.0], [float("nan")], [], 0, 0), "k")
    with pytest.raises(MessageError, match="header 00 01 00 00"):
        codec.decode_joint_state(b"\x01\x00" + good[2:], "k")
