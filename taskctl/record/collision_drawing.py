"""Draw the collision geometry in a recording: robot capsules, obstacles, the closest pair.

Entities (see taskctl.record.entities for the others):

| path                     | what                                                          |
| ------------------------ | ------------------------------------------------------------- |
| world/collision/<link>   | Capsules3D in the frame of the link's body (static)          |
| world/obstacles          | Ellipsoids3D / Boxes3D / Capsules3D, base frame, per new set  |
| collision/closest        | Scalars: signed distance of the closest checked pair [m]      |
| collision/closest_pair   | TextLog: the closest pair's names when they change            |
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from taskctl.record.entities import SIM_TIME, WALL_TIME, WORLD

CAPSULES = f"{WORLD}/collision"
OBSTACLES = f"{WORLD}/obstacles"
CLOSEST = "collision/closest"
CLOSEST_PAIR = "collision/closest_pair"
CAPSULE_COLOR = 0x4C9BE880
OBSTACLE_COLOR = 0xD2463CB0


def _index(time_s: float, wall_s: float) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn(SIM_TIME, duration=[time_s]),
        rr.TimeColumn(WALL_TIME, timestamp=[wall_s]),
    ]


def log_capsules(rec: rr.RecordingStream, capsules: list[dict[str, Any]]) -> None:
    """The robot's capsules, one entity per capsule in its link's frame (static)."""
    for i, c in enumerate(capsules):
        rec.log(
            f"{CAPSULES}/{i}_{c['link']}",
            rr.CoordinateFrame(c["frame"]),
            rr.Capsules3D(
                lengths=[c["length"]],
                radii=[c["radius"]],
                translations=[c["end"]],
                quaternions=[c["quat_xyzw"]],
                colors=[CAPSULE_COLOR],
                labels=[c["link"]],
            ),
            static=True,
        )


def log_obstacles(
    rec: rr.RecordingStream,
    root: str,
    obstacles: list[dict[str, Any]],
    time_s: float,
    wall_s: float,
) -> None:
    """The obstacle set in force from `time_s` on (replaces the previous one)."""
    kinds: dict[str, list[dict[str, Any]]] = {"sphere": [], "box": [], "capsule": []}
    for o in obstacles:
        kinds[o["shape"]].append(o)
    idx = _index(time_s, wall_s)
    columns: list[Any] = [*rr.CoordinateFrame.columns(frame=[root])]
    spheres, boxes, capsules = kinds["sphere"], kinds["box"], kinds["capsule"]
    rec.send_columns(
        f"{OBSTACLES}/spheres",
        indexes=idx,
        columns=[
            *columns,
            *rr.Ellipsoids3D.columns(
                centers=np.array([o["centre"] for o in spheres]).reshape(-1, 3),
                half_sizes=np.array([[o["radius"]] * 3 for o in spheres]).reshape(-1, 3),
                colors=[OBSTACLE_COLOR] * len(spheres),
            ).partition([len(spheres)]),
        ],
    )
    rec.send_columns(
        f"{OBSTACLES}/boxes",
        indexes=idx,
        columns=[
            *columns,
            *rr.Boxes3D.columns(
                centers=np.array([o["centre"] for o in boxes]).reshape(-1, 3),
                half_sizes=np.array([o["half_size"] for o in boxes]).reshape(-1, 3),
                quaternions=np.array([o["rotation_xyzw"] for o in boxes]).reshape(-1, 4),
                colors=[OBSTACLE_COLOR] * len(boxes),
            ).partition([len(boxes)]),
        ],
    )
    ends = [np.array(o["a"]) for o in capsules]
    rec.send_columns(
        f"{OBSTACLES}/capsules",
        indexes=idx,
        columns=[
            *columns,
            *rr.Capsules3D.columns(
                lengths=[o["length"] for o in capsules],
                radii=[o["radius"] for o in capsules],
                translations=np.array(ends).reshape(-1, 3),
                quaternions=np.array([o["rotation_xyzw"] for o in capsules]).reshape(-1, 4),
                colors=[OBSTACLE_COLOR] * len(capsules),
            ).partition([len(capsules)]),
        ],
    )


def log_closest(
    rec: rr.RecordingStream,
    closest: dict[str, Any] | None,
    time_s: float,
    wall_s: float,
    pair_changed: bool,
) -> None:
    """The closest pair's distance (a scalar) and, when the pair changed, its names."""
    if closest is None:
        return
    idx = _index(time_s, wall_s)
    rec.send_columns(
        CLOSEST, indexes=idx, columns=rr.Scalars.columns(scalars=[closest["distance"]])
    )
    if pair_changed:
        a, b = closest["pair"]
        text = f"closest pair: {a} – {b}" + (" (obstacle)" if closest["obstacle"] else "")
        rec.send_columns(
            CLOSEST_PAIR, indexes=idx, columns=rr.TextLog.columns(text=[text], level=["INFO"])
        )


def draw_scene(
    rec: rr.RecordingStream,
    root: str,
    scene: dict[str, Any],
    time_s: float,
    wall_s: float,
    previous_pair: tuple[str, ...] | None,
) -> tuple[str, ...] | None:
    """Draw what `scene` holds (taskctl.control.collision.scene; each key optional).

    "capsules": the robot's (static, once), "obstacles": a new set, "closest": the closest
    pair. Returns the closest pair's names (to tell a change at the next call).
    """
    if scene.get("capsules"):
        log_capsules(rec, scene["capsules"])
    if scene.get("obstacles") is not None:
        log_obstacles(rec, root, scene["obstacles"], time_s, wall_s)
    closest = scene.get("closest")
    if closest is None:
        return previous_pair
    pair = tuple(closest["pair"])
    log_closest(rec, closest, time_s, wall_s, pair != previous_pair)
    return pair


__all__ = ["CLOSEST", "CLOSEST_PAIR", "draw_scene", "log_capsules", "log_closest", "log_obstacles"]
