"""Collision settings of `taskctl serve`, per robot, from the TOML `[collision.<robot>]` tables.

    [collision."*"]                # every robot without a table of its own
    enabled = true                 # self-collision and obstacle rows (default false)
    safety_distance = 0.01         # d_s [m]: every checked pair stays this far apart
    detection_distance = 0.05      # d_i [m]: pairs closer than this get a row
    damper_speed = 1.0             # ξ [m/s]: approach speed allowed at d_i
    obstacles = [                  # the obstacle set at start (base frame, metres)
      { name = "post", shape = "sphere", position = [0.5, 0.0, 0.3], radius = 0.05 },
    ]

A robot's table replaces "*" (not merged). Obstacles have the wire form (docs/protocol.md);
a set put on `taskctl/<robot>/obstacles` replaces the one in force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from taskctl.control.collision import (
    DEFAULT_DAMPER_SPEED,
    DEFAULT_DETECTION_DISTANCE,
    DEFAULT_SAFETY_DISTANCE,
    Obstacle,
    obstacles_from_list,
)
from taskctl.errors import ConfigError, MessageError

COLLISION_KEYS = (
    "enabled",
    "safety_distance",
    "detection_distance",
    "damper_speed",
    "obstacles",
)


@dataclass(frozen=True)
class CollisionSettings:
    """One robot's collision settings (see the module docstring); off by default."""

    enabled: bool = False
    safety_distance: float = DEFAULT_SAFETY_DISTANCE
    detection_distance: float = DEFAULT_DETECTION_DISTANCE
    damper_speed: float = DEFAULT_DAMPER_SPEED
    obstacles: tuple[Obstacle, ...] = ()


def collisions_from_table(table: object, path: Path, prefix: str) -> dict[str, CollisionSettings]:
    """Parse `[collision.<robot>]` tables; ConfigError names the file and the key."""
    if not isinstance(table, dict):
        raise ConfigError(
            f"{path}: {prefix}collision must be a table of robot names ([collision.<robot>])"
        )
    out: dict[str, CollisionSettings] = {}
    for robot, sub in table.items():
        where = f"{path}: {prefix}collision.{robot}"
        if not isinstance(sub, dict):
            raise ConfigError(f"{where} must be a table; keys: {', '.join(COLLISION_KEYS)}")
        out[robot] = _settings(sub, where)
    return out


def _settings(table: dict[str, Any], where: str) -> CollisionSettings:
    unknown = [k for k in table if k not in COLLISION_KEYS]
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; keys: {', '.join(COLLISION_KEYS)}"
        )
    enabled = table.get("enabled", False)
    if not isinstance(enabled, bool):
        raise ConfigError(f"{where}: enabled must be true or false, got {enabled!r}")
    numbers: dict[str, float] = {}
    for name, default in (
        ("safety_distance", DEFAULT_SAFETY_DISTANCE),
        ("detection_distance", DEFAULT_DETECTION_DISTANCE),
        ("damper_speed", DEFAULT_DAMPER_SPEED),
    ):
        value = table.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"{where}: {name} must be a finite number >= 0, got {value!r}")
        numbers[name] = float(value)
    if numbers["detection_distance"] <= numbers["safety_distance"]:
        raise ConfigError(
            f"{where}: detection_distance ({numbers['detection_distance']} m) must be greater "
            f"than safety_distance ({numbers['safety_distance']} m)"
        )
    if numbers["damper_speed"] <= 0.0:
        raise ConfigError(f"{where}: damper_speed must be > 0 [m/s]")
    try:
        obstacles = obstacles_from_list(table.get("obstacles", []))
    except MessageError as exc:
        raise ConfigError(f"{where}.{exc.field}: {exc.detail}") from exc
    return CollisionSettings(enabled, obstacles=obstacles, **numbers)


__all__ = ["COLLISION_KEYS", "CollisionSettings", "collisions_from_table"]
