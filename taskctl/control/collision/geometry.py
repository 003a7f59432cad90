"""Collision geometry of a robot and its obstacles as one Pinocchio GeometryModel (coal shapes).

Robot geometry comes from the URDF's <collision> elements when it has any; otherwise (always
for DH robot files) it is one capsule along every segment between successive link origins of
the chain — the segments the viewer draws — with the radius of its link from the robot file's
`[collision]` table (`radii`, then `radius`, then the drawn segment radius,
urdf_gen.emit.segment_radius). A capsule is named after the link its segment ends at (DH: the
capsule of row i is `link<i>`, the end-effector offset is the end-effector frame).

Pairs checked: every two robot geometries on different bodies, except adjacent ones (a body
and the nearest body above it in the chain that carries geometry) and the pairs the robot file
excludes; and every robot geometry on a moving body against every obstacle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.control.collision.obstacles import Obstacle
from taskctl.errors import ModelError
from taskctl.model.robot_model import RobotModel
from urdf_gen.emit import segment_radius
from urdf_gen.robot_file import CollisionSpec

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

MIN_SEGMENT = 1e-6
"""Segments shorter than this [m] get no capsule."""


@dataclass(frozen=True)
class Part:
    """One robot geometry: link name, Pinocchio joint (body), shape, placement in that joint."""

    link: str
    body: int
    shape: coal.CollisionGeometry
    placement: pin.SE3


def _capsule(a: FloatArray, b: FloatArray, radius: float) -> tuple[coal.Capsule, pin.SE3]:
    """A capsule of `radius` [m] around the segment a-b (joint frame): shape and placement."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(radius, length), pin.SE3(R, (a + b) / 2.0)


def chain_segments(model: pin.Model) -> list[tuple[str, int, FloatArray, FloatArray]]:
    """(link, body, a, b) for every segment from a link's parent link origin to its origin.

    a and b are in the frame of Pinocchio joint `body` [m]: across a moving joint the segment
    ends at that joint's origin (fixed in the parent body); across a fixed joint at the child
    link's origin.
    """
    out: list[tuple[str, int, FloatArray, FloatArray]] = []
    frames = model.frames
    for f, frame in enumerate(frames):
        if frame.type != pin.FrameType.BODY or f == 0:
            continue
        jf = frame.parentFrame
        if jf == 0:
            continue
        joint_frame = frames[jf]
        parent_link = frames[joint_frame.parentFrame]
        a = np.array(parent_link.placement.translation)
        if joint_frame.type == pin.FrameType.JOINT:
            j = joint_frame.parentJoint
            body = int(model.parents[j])
            b = np.array(model.jointPlacements[j].translation)
        else:
            body = int(frame.parentJoint)
            b = np.array(frame.placement.translation)
        if int(parent_link.parentJoint) != body:  # pragma: no cover - a malformed tree
            continue
        if float(np.linalg.norm(b - a)) > MIN_SEGMENT:
            out.append((frame.name, body, a, b))
    return out


def _link_names(model: pin.Model) -> set[str]:
    return {f.name for f in model.frames if f.type == pin.FrameType.BODY}


def robot_parts(
    robot: RobotModel, spec: CollisionSpec, *, source: str = "", urdf_dir: Path | None = None
) -> tuple[Part, ...]:
    """The robot's collision geometry (see the module docstring); `source` names the file."""
    where = f"{source}:" if source else ""
    links = _link_names(robot.model)
    for name, _ in spec.radii:
        if name not in links:
            raise ModelError(
                f"{where}{spec.radii_line}: [collision] radii: {name!r} is not a link; "
                f"links: {sorted(links)}"
            )
    for a, b in spec.exclude:
        for name in (a, b):
            if name not in links:
                raise ModelError(
                    f"{where}{spec.exclude_line}: [collision] exclude: {name!r} is not a link; "
                    f"links: {sorted(links)}"
                )
    parts = _urdf_parts(robot, urdf_dir, where)
    if parts:
        return parts
    segments = chain_segments(robot.model)
    default = spec.radius
    if default is None:
        reach = sum(float(np.linalg.norm(end - start)) for _, _, start, end in segments)
        default = segment_radius(reach)
    radii = dict(spec.radii)
    out = []
    for link, body, start, end in segments:
        shape, placement = _capsule(start, end, radii.get(link, default))
        out.append(Part(link, body, shape, placement))
    return tuple(out)


def _urdf_parts(robot: RobotModel, urdf_dir: Path | None, where: str) -> tuple[Part, ...]:
    """Parts from the URDF's <collision> elements (none for a URDF without any)."""
    if "<collision" not in robot.urdf:
        return ()
    dirs = [] if urdf_dir is None else [str(urdf_dir)]
    try:
        # package_dirs by keyword: given positionally, pin 4.1 warns that a list was passed as
        # geometry_model (a UserWarning, an error where warnings are errors)
        geometry = pin.buildGeomFromUrdfString(
            robot.model, robot.urdf, pin.COLLISION, package_dirs=dirs
        )
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"{where} cannot load the urdf's collision geometry: {exc}") from exc
    frames = robot.model.frames
    return tuple(
        Part(
            frames[g.parentFrame].name,
            int(g.parentJoint),
            g.geometry,
            pin.SE3(g.placement),
        )
        for g in geometry.geometryObjects
    )


class CollisionModel:
    """The robot's parts and a set of obstacles as one GeometryModel with the checked pairs.

    Geometry index g < robot_count is a robot part, the rest obstacles (on the universe joint,
    placed in the base frame). pairs (P, 2): geometry indices, robot part first; for each pair
    `self_pair` tells a self-collision pair from an obstacle pair. centres (G, 3) and bounds (G,)
    are each geometry's bounding sphere (centre in its joint frame, radius [m]) for the broad
    phase. Immutable after construction: a new obstacle set builds a new CollisionModel.
    """

    def __init__(
        self,
        robot: RobotModel,
        parts: Sequence[Part],
        obstacles: Sequence[Obstacle] = (),
        exclude: Sequence[tuple[str, str]] = (),
    ) -> None:
        self.parts = tuple(parts)
        self.obstacles = tuple(obstacles)
        model = robot.model
        geometry = pin.GeometryModel()
        for i, part in enumerate(self.parts):
            geometry.addGeometryObject(
                pin.GeometryObject(f"{part.link}#{i}", part.body, part.placement, part.shape)
            )
        for obstacle in self.obstacles:
            geometry.addGeometryObject(
                pin.GeometryObject(
                    f"obstacle:{obstacle.name}", 0, obstacle.placement(), obstacle.coal_shape()
                )
            )
        self.robot_count = len(self.parts)
        self.names: tuple[str, ...] = tuple(p.link for p in self.parts) + tuple(
            o.name for o in self.obstacles
        )
        bodies = [p.body for p in self.parts] + [0] * len(self.obstacles)
        self.bodies = np.array(bodies, dtype=np.intp)
        carrying = {p.body for p in self.parts}
        adjacent: set[tuple[int, int]] = set()
        for body in carrying:
            up = int(model.parents[body]) if body > 0 else -1
            while up > 0 and up not in carrying:
                up = int(model.parents[up])
            if up >= 0 and up in carrying:
                adjacent.add((min(body, up), max(body, up)))
        excluded = {frozenset(pair) for pair in exclude}
        pairs: list[tuple[int, int]] = []
        for i in range(self.robot_count):
            for j in range(i + 1, self.robot_count):
                bi, bj = bodies[i], bodies[j]
                if bi == bj or (min(bi, bj), max(bi, bj)) in adjacent:
                    continue
                if frozenset((self.names[i], self.names[j])) in excluded:
                    continue
                pairs.append((i, j))
        self.self_pairs = len(pairs)
        for i in range(self.robot_count):
            if bodies[i] == 0:
                continue  # a fixed part never moves relative to a fixed obstacle
            for k in range(len(self.obstacles)):
                pairs.append((i, self.robot_count + k))
        self.pairs: IntArray = np.array(pairs, dtype=np.intp).reshape(-1, 2)
        for i, j in pairs:
            geometry.addCollisionPair(pin.CollisionPair(i, j))
        self.geometry = geometry
        self.data = pin.GeometryData(geometry)
        for request in self.data.distanceRequests:
            request.enable_signed_distance = True
        self.results: tuple[coal.DistanceResult, ...] = tuple(self.data.distanceResults)
        """Pair k's distance result in `data`, live (each computeDistances rewrites them): read
        through these, as indexing `data.distanceResults` costs some 4 µs a call."""
        centres = np.zeros((geometry.ngeoms, 3))
        bounds = np.zeros(geometry.ngeoms)
        for g, obj in enumerate(geometry.geometryObjects):
            shape = obj.geometry
            shape.computeLocalAABB()
            centres[g] = obj.placement.act(np.array(shape.aabb_center))
            bounds[g] = float(shape.aabb_radius)
        self.centres = centres
        self.bounds = bounds
        self.moving = self.bodies > 0

    @property
    def ngeoms(self) -> int:
        """Number of geometries (robot parts, then obstacles)."""
        return int(self.geometry.ngeoms)

    def pair_names(self, k: int) -> tuple[str, str]:
        """Names of pair k: (robot link, link or obstacle name)."""
        i, j = self.pairs[k]
        return self.names[int(i)], self.names[int(j)]

    def __repr__(self) -> str:
        return (
            f"CollisionModel(parts={self.robot_count}, obstacles={len(self.obstacles)}, "
            f"pairs={len(self.pairs)})"
        )


__all__ = ["CollisionModel", "Part", "chain_segments", "robot_parts"]
