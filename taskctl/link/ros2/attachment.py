"""The attachment rmw_zenoh puts on every sample and requires on every sample it takes.

attachment_helpers.cpp: `zenoh::ext::Serializer` of (int64 sequence number, int64 source
timestamp [ns since the epoch], std::array<uint8_t, 16> publisher GID); the array is written as
a sequence, so its length (16, LEB128: 0x10) precedes its bytes: 33 bytes in all. A subscriber
drops a sample that has no attachment (rmw_subscription_data.cpp) and the deserializer refuses a
GID that is not 16 bytes long.

This layout dates from rmw_zenoh PR #601 (rolling/kilted 0.6.0, jazzy 0.2.4, humble 0.1.2, all
April to June 2025). Earlier releases wrote each value after its name, as zenoh-ext strings
("sequence_number", int64, "source_timestamp", int64, "source_gid", GID) and cannot read
this one, nor can this one read theirs: `is_legacy_attachment` recognises theirs, so an arm on
such a release is named rather than silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import zenoh
import zenoh.ext

from taskctl.errors import MessageError

GID_SIZE = 16

LEGACY_PREFIX = b"\x0fsequence_number"
"""How the attachment of rmw_zenoh before PR #601 starts: the key "sequence_number" (15 B)."""

MINIMUM_RELEASES = "humble 0.1.2, jazzy 0.2.4, kilted/rolling 0.6.0"
"""The first rmw_zenoh releases writing the 33-byte attachment (their CHANGELOG.rst)."""


@dataclass(frozen=True)
class Attachment:
    """Sequence number (from 1 per publisher), source timestamp [ns], publisher GID (16 B)."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes


def encode_attachment(a: Attachment) -> bytes:
    """The 33 attachment bytes of `a`."""
    if len(a.gid) != GID_SIZE:
        raise MessageError("gid", f"expected {GID_SIZE} bytes, got {len(a.gid)}")
    value = (zenoh.ext.Int64(a.sequence_number), zenoh.ext.Int64(a.source_timestamp_ns), a.gid)
    return zenoh.ext.z_serialize(value).to_bytes()


def is_legacy_attachment(raw: bytes) -> bool:
    """True if `raw` is the keyed attachment of rmw_zenoh releases before PR #601."""
    return raw.startswith(LEGACY_PREFIX)


def decode_attachment(raw: bytes, where: str) -> Attachment:
    """The attachment in `raw`; raise MessageError naming `where` if it is not one."""
    if is_legacy_attachment(raw):
        raise MessageError(
            "attachment",
            "the keyed attachment of rmw_zenoh before "
            f"{MINIMUM_RELEASES}: update rmw_zenoh on the robot",
            key=where,
        )
    try:
        seq, stamp, gid = zenoh.ext.z_deserialize(
            tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], zenoh.ZBytes(raw)
        )
    except (zenoh.ext.ZDeserializeError, ValueError, TypeError) as exc:
        raise MessageError("attachment", f"not rmw_zenoh's attachment: {exc}", key=where) from exc
    if len(gid) != GID_SIZE:
        raise MessageError("attachment", f"GID of {len(gid)} bytes, expected 16", key=where)
    return Attachment(int(seq), int(stamp), bytes(gid))
