"""The `[collision]` table of a TOML robot file: capsule radii and excluded link pairs.

    [collision]
    radius = 0.04                           # [m], every link without an entry in radii
    radii = { link2 = 0.06, tool0 = 0.02 }  # [m] per link name
    exclude = [["link1", "link3"]]          # link pairs never checked against each other

Link names are checked against the model when the collision geometry is built (taskctl).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from urdf_gen.errors import RobotFileError
from urdf_gen.robot_file import NAME_PATTERN, CollisionSpec

COLLISION_KEYS = ("radius", "radii", "exclude")
MAX_RADIUS = 2.0
"""Largest capsule radius [m] accepted: anything larger is taken for a unit mistake."""
MAX_EXCLUDED = 4096

Fail = Callable[[str | None, str], RobotFileError]
"""Builds the error for a key of the table (None: the table itself) with a message."""
LineOf = Callable[[str], int]


def _radius(value: object, what: str, key: str, fail: Fail) -> float:
    if isinstance(value, int | float) and not isinstance(value, bool):
        r = float(value)
        if math.isfinite(r) and 0.0 < r <= MAX_RADIUS:
            return r
    raise fail(key, f"{what} must be a number in metres in (0, {MAX_RADIUS}], got {value!r}")


def _link(value: object, what: str, key: str, fail: Fail) -> str:
    if not (isinstance(value, str) and NAME_PATTERN.fullmatch(value)):
        raise fail(key, f"{what} must be a link name ([A-Za-z0-9_-]+), got {value!r}")
    return value


def parse_collision(table: object, fail: Fail, line_of: LineOf) -> CollisionSpec:
    """Parse the `[collision]` table; fail(key, message) builds the error naming file:line."""
    if not isinstance(table, dict):
        raise fail(None, "[collision] must be a table")
    for key in table:
        if key not in COLLISION_KEYS:
            raise fail(
                key,
                f"[collision]: unknown key {key!r}; expected one of {', '.join(COLLISION_KEYS)}",
            )
    data: Mapping[str, Any] = table
    radius = None
    if "radius" in data:
        radius = _radius(data["radius"], "[collision] radius", "radius", fail)
    radii: list[tuple[str, float]] = []
    if "radii" in data:
        value = data["radii"]
        if not isinstance(value, dict):
            raise fail(
                "radii", f"[collision] radii must be a table of link = radius, got {value!r}"
            )
        for name, r in value.items():
            link = _link(name, "[collision] radii: key", "radii", fail)
            radii.append((link, _radius(r, f"[collision] radii: {link}", "radii", fail)))
    exclude: list[tuple[str, str]] = []
    if "exclude" in data:
        value = data["exclude"]
        if not isinstance(value, list) or len(value) > MAX_EXCLUDED:
            raise fail(
                "exclude",
                f"[collision] exclude must be a list of [link, link] pairs (at most "
                f"{MAX_EXCLUDED}), got {type(value).__name__}",
            )
        for i, pair in enumerate(value, start=1):
            if not (isinstance(pair, list) and len(pair) == 2):
                raise fail(
                    "exclude", f"[collision] exclude: item {i} must be [link, link], got {pair!r}"
                )
            a = _link(pair[0], f"[collision] exclude: item {i}", "exclude", fail)
            b = _link(pair[1], f"[collision] exclude: item {i}", "exclude", fail)
            if a == b:
                raise fail("exclude", f"[collision] exclude: item {i} names {a!r} twice")
            exclude.append((a, b))
    return CollisionSpec(
        radius=radius,
        radii=tuple(radii),
        exclude=tuple(exclude),
        line=line_of(""),
        radii_line=line_of("radii") if "radii" in data else 0,
        exclude_line=line_of("exclude") if "exclude" in data else 0,
    )


__all__ = ["COLLISION_KEYS", "parse_collision"]
