"""The `[ros2]` table of a TOML robot file: how `taskctl robot --driver ros2` reaches the arm.

Every key is optional; flags of `taskctl robot` override them. Checked here for type and
shape (one line naming file:line on error); the ROS-specific checks (topic names, known
distributions) happen when the driver starts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from urdf_gen.errors import RobotFileError

ROS2_KEYS = (
    "joint_names",
    "joint_states",
    "command_topic",
    "interface",
    "domain_id",
    "distro",
    "router",
    "zenoh_config",
    "node_name",
    "stale_ms",
)


@dataclass(frozen=True)
class Ros2Section:
    """The `[ros2]` settings; None where the file does not give them.

    joint_names: the ROS names of the robot file's joints, in the robot file's order (the
    order of the forward controller's `joints` list); stale_ms: /joint_states older than this
    [ms] holds the arm; router: Zenoh endpoints of the robot's rmw_zenohd.
    """

    joint_names: tuple[str, ...] | None = None
    joint_states: str | None = None
    command_topic: str | None = None
    interface: str | None = None
    domain_id: int | None = None
    distro: str | None = None
    router: tuple[str, ...] | None = None
    zenoh_config: str | None = None
    node_name: str | None = None
    stale_ms: float | None = None


class _Context(Protocol):
    def fail(self, section: str, index: int, key: str | None, message: str) -> RobotFileError:
        """The error for `key` of `section`."""

    def table(
        self, value: object, section: str, index: int, what: str, allowed: tuple[str, ...]
    ) -> Mapping[str, Any]:
        """`value` as a table with only `allowed` keys."""


def parse_ros2(ctx: _Context, value: object, n_joints: int | None, base: Path) -> Ros2Section:
    """Check the `[ros2]` table; n_joints: the DH table's size (None for URDF input).

    A relative `zenoh_config` is taken relative to `base` (the TOML file's directory).
    """
    table = ctx.table(value, "ros2", 0, "[ros2]", ROS2_KEYS)

    def text(key: str) -> str | None:
        if key not in table:
            return None
        v = table[key]
        if not isinstance(v, str) or not v:
            raise ctx.fail("ros2", 0, key, f"[ros2] {key} must be a non-empty string, got {v!r}")
        return v

    def strings(key: str) -> tuple[str, ...] | None:
        if key not in table:
            return None
        v = table[key]
        if not (isinstance(v, list) and v and all(isinstance(s, str) and s for s in v)):
            raise ctx.fail(
                "ros2", 0, key, f"[ros2] {key} must be a list of non-empty strings, got {v!r}"
            )
        return tuple(v)

    names = strings("joint_names")
    if names is not None:
        if n_joints is not None and len(names) != n_joints:
            raise ctx.fail(
                "ros2",
                0,
                "joint_names",
                f"[ros2] joint_names has {len(names)} names for {n_joints} joints",
            )
        if len(set(names)) != len(names):
            raise ctx.fail("ros2", 0, "joint_names", "[ros2] joint_names repeats a name")
    interface = text("interface")
    if interface is not None and interface not in ("velocity", "position"):
        raise ctx.fail(
            "ros2",
            0,
            "interface",
            f"[ros2] interface must be velocity or position, got {interface!r}",
        )
    domain = table.get("domain_id")
    if domain is not None and (
        isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= 232
    ):
        raise ctx.fail(
            "ros2",
            0,
            "domain_id",
            f"[ros2] domain_id must be an integer in [0, 232], got {domain!r}",
        )
    stale = table.get("stale_ms")
    if stale is not None and (
        isinstance(stale, bool)
        or not isinstance(stale, int | float)
        or not (math.isfinite(stale) and stale > 0)
    ):
        raise ctx.fail(
            "ros2",
            0,
            "stale_ms",
            f"[ros2] stale_ms must be a positive number of ms, got {stale!r}",
        )
    config = text("zenoh_config")
    return Ros2Section(
        joint_names=names,
        joint_states=text("joint_states"),
        command_topic=text("command_topic"),
        interface=interface,
        domain_id=domain,
        distro=text("distro"),
        router=strings("router"),
        zenoh_config=None if config is None else str(base / config),
        node_name=text("node_name"),
        stale_ms=None if stale is None else float(stale),
    )
