"""The obstacle set on `taskctl/<robot>/obstacles` ⇄ bytes (JSON, docs/protocol.md).

{"schema": 1, "obstacles": [{"name": ..., "shape": "sphere" | "box" | "capsule", ...}]}
replaces the whole set (an empty list clears it); shapes as in
taskctl.control.collision.obstacles, in the robot's base frame [m]. msgspec checks the types
(taskctl.link.schemas.ObstaclesMessage), then each shape's fields and ranges are checked.
"""

from __future__ import annotations

from collections.abc import Sequence

import msgspec

from taskctl.control.collision.obstacles import Obstacle, obstacles_from_list
from taskctl.errors import MessageError
from taskctl.link.messages import ENCODER, decode_message
from taskctl.link.schemas import ObstacleItem, ObstaclesMessage, field_names
from taskctl.link.session import KEY_PREFIX, robot_keys

OBSTACLES_FIELDS = field_names(ObstaclesMessage)
_DECODER = msgspec.json.Decoder(ObstaclesMessage)


def obstacles_key(robot: str) -> str:
    """The obstacles key of `robot`: `taskctl/<robot>/obstacles` (put by anyone)."""
    return f"{KEY_PREFIX}/{robot_keys(robot).robot}/obstacles"


def decode_obstacles(payload: bytes, key: str = "obstacles") -> tuple[Obstacle, ...]:
    """Parse and check an obstacle set; MessageError names the key and the first bad field."""
    message = decode_message(payload, key, _DECODER)
    items = [
        {k: v for k, v in msgspec.structs.asdict(item).items() if v is not None}
        for item in message.obstacles
    ]
    try:
        return obstacles_from_list(items)
    except MessageError as exc:
        raise MessageError(exc.field, exc.detail, key=key) from exc


def encode_obstacles(obstacles: Sequence[Obstacle]) -> bytes:
    """Serialise an obstacle set (the form decode_obstacles reads)."""
    items = [ObstacleItem(**o.to_dict()) for o in obstacles]
    return ENCODER.encode(ObstaclesMessage(obstacles=items))


__all__ = ["OBSTACLES_FIELDS", "decode_obstacles", "encode_obstacles", "obstacles_key"]
