"""Collision geometry in recordings: capsules, obstacles and the closest pair, read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taskctl.control.collision import build_collision_limit, obstacles_from_list
from taskctl.control.collision.scene import capsule_scene, closest_scene, obstacle_scene
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import load_robot
from taskctl.model.rotations import quat_xyzw_to_matrix
from taskctl.record.collision_drawing import CLOSEST, CLOSEST_PAIR
from taskctl.record.reader import RecordingData
from taskctl.record.recording import Recorder

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def test_capsule_scene_puts_each_capsule_on_its_segment() -> None:
    """A capsule's two ends, placed in its frame at q, are the segment's link origins."""
    robot, rf = load_robot(ROBOTS / "iiwa14.toml")
    limit = build_collision_limit(robot, rf)
    cfg = Configuration(robot, robot.initial_q)
    scene = {c["link"]: c for c in capsule_scene(limit)}
    c = scene["link3"]  # d3 = 0.42 m from the link2/link3_motion origin to link3
    frame = cfg.transform(robot.frame_id(c["frame"]))
    axis = quat_xyzw_to_matrix(np.array(c["quat_xyzw"]))[:, 2]
    a = frame.act(np.array(c["end"]))
    b = frame.act(np.array(c["end"]) + c["length"] * axis)
    np.testing.assert_allclose(a, cfg.position(robot.frame_id("link2")), atol=1e-9)
    np.testing.assert_allclose(b, cfg.position(robot.frame_id("link3")), atol=1e-9)
    assert c["length"] == pytest.approx(0.42)


def test_recording_has_capsules_obstacles_and_the_closest_pair(tmp_path: Path) -> None:
    """log_collision writes the capsules (static), the obstacles and the closest distance."""
    robot, rf = load_robot(ROBOTS / "iiwa14.toml")
    obstacles = obstacles_from_list(
        [
            {"name": "ball", "shape": "sphere", "position": [0.5, 0.0, 0.5], "radius": 0.1},
            {
                "name": "crate",
                "shape": "box",
                "position": [0.0, 0.5, 0.2],
                "size": [0.2, 0.2, 0.2],
            },
            {
                "name": "bar",
                "shape": "capsule",
                "a": [0.4, -0.4, 0.0],
                "b": [0.4, -0.4, 0.6],
                "radius": 0.03,
            },
        ]
    )
    limit = build_collision_limit(robot, rf, obstacles=obstacles)
    cfg = Configuration(robot, robot.initial_q)
    closest = limit.closest(cfg)
    assert closest is not None
    path = tmp_path / "c.rrd"
    with Recorder(robot, path=path, background=False) as recorder:
        recorder.log_collision(
            0.5,
            {
                "capsules": capsule_scene(limit),
                "obstacles": obstacle_scene(limit.obstacles),
                "closest": closest_scene(closest),
            },
        )
    data = RecordingData(path)
    names = data.entities
    assert sum(1 for e in names if e.startswith("/world/collision/")) == 4
    assert {
        "/world/obstacles/spheres",
        "/world/obstacles/boxes",
        "/world/obstacles/capsules",
    } <= names
    t, values = data.scalars(CLOSEST)
    assert t.tolist() == [0.5]
    assert values[0, 0] == pytest.approx(closest.distance)
    _, texts = data.column(CLOSEST_PAIR, "TextLog:text")
    suffix = " (obstacle)" if closest.obstacle else ""
    assert texts == [[f"closest pair: {closest.first} – {closest.second}{suffix}"]]
