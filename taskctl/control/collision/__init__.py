"""Self-collision and obstacle avoidance: coal geometry via Pinocchio, velocity-damper rows."""

from __future__ import annotations

from collections.abc import Sequence

from taskctl.control.collision.collision_limit import (
    DEFAULT_DAMPER_SPEED,
    DEFAULT_DETECTION_DISTANCE,
    DEFAULT_SAFETY_DISTANCE,
    ClosestPair,
    CollisionLimit,
)
from taskctl.control.collision.geometry import CollisionModel, Part, robot_parts
from taskctl.control.collision.obstacles import (
    Obstacle,
    obstacle_from_mapping,
    obstacles_from_list,
)
from taskctl.model.robot_model import RobotModel
from urdf_gen.robot_file import RobotFile


def build_collision_limit(
    robot: RobotModel,
    robot_file: RobotFile,
    *,
    obstacles: Sequence[Obstacle] = (),
    safety_distance: float = DEFAULT_SAFETY_DISTANCE,
    detection_distance: float = DEFAULT_DETECTION_DISTANCE,
    damper_speed: float = DEFAULT_DAMPER_SPEED,
) -> CollisionLimit:
    """The collision limit of a robot file's robot: its geometry, exclusions, obstacles."""
    spec = robot_file.collision
    urdf_dir = None if robot_file.urdf is None else robot_file.urdf.parent
    parts = robot_parts(robot, spec, source=str(robot_file.path), urdf_dir=urdf_dir)
    return CollisionLimit(
        robot,
        parts,
        exclude=spec.exclude,
        obstacles=obstacles,
        safety_distance=safety_distance,
        detection_distance=detection_distance,
        damper_speed=damper_speed,
    )


__all__ = [
    "DEFAULT_DAMPER_SPEED",
    "DEFAULT_DETECTION_DISTANCE",
    "DEFAULT_SAFETY_DISTANCE",
    "ClosestPair",
    "CollisionLimit",
    "CollisionModel",
    "Obstacle",
    "Part",
    "build_collision_limit",
    "obstacle_from_mapping",
    "obstacles_from_list",
    "robot_parts",
]
