"""Obstacles: spheres, boxes and capsules fixed in the robot's base frame, and their checks.

The same mapping form is read from the wire (`taskctl/<robot>/obstacles`, docs/protocol.md)
and from serve TOML (`[[obstacles]]`):

    {"name": "post", "shape": "sphere", "position": [x, y, z], "radius": r}
    {"name": "table", "shape": "box", "position": [x, y, z], "size": [sx, sy, sz],
     "quat_xyzw": [x, y, z, w]}                       # quat optional (identity)
    {"name": "bar", "shape": "capsule", "a": [x, y, z], "b": [x, y, z], "radius": r}

Lengths in metres, base frame; box size is the full side lengths; a capsule is the set of
points within `radius` of the segment a-b.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.errors import MessageError
from taskctl.model.rotations import quat_xyzw_to_matrix

FloatArray = NDArray[np.float64]

Shape = Literal["sphere", "box", "capsule"]
SHAPES: tuple[Shape, ...] = ("sphere", "box", "capsule")
SHAPE_FIELDS: dict[Shape, tuple[str, ...]] = {
    "sphere": ("name", "shape", "position", "radius"),
    "box": ("name", "shape", "position", "size", "quat_xyzw"),
    "capsule": ("name", "shape", "a", "b", "radius"),
}
MAX_OBSTACLES = 64
"""Most obstacles in one set (one message or one serve file)."""
MAX_EXTENT = 100.0
"""Largest coordinate, radius or side [m] accepted: anything larger is a unit mistake."""
MAX_NAME_CHARS = 64
MIN_SIZE = 1e-4
"""Smallest radius, side or capsule length [m]."""


@dataclass(frozen=True)
class Obstacle:
    """One obstacle in the base frame: a coal shape at a fixed placement.

    position: centre [m]; rotation: 3×3 (a capsule's axis is its local z); radius [m] (sphere,
    capsule), size: full box sides [m] (zeros otherwise), length: a capsule's segment length
    [m] (0 otherwise).
    """

    name: str
    shape: Shape
    position: FloatArray
    rotation: FloatArray
    radius: float = 0.0
    size: FloatArray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0

    def coal_shape(self) -> coal.CollisionGeometry:
        """The coal geometry, centred on its local origin."""
        if self.shape == "sphere":
            return coal.Sphere(self.radius)
        if self.shape == "box":
            return coal.Box(*(float(s) for s in self.size))
        return coal.Capsule(self.radius, self.length)

    def placement(self) -> pin.SE3:
        """Placement of the shape's local frame in the base frame."""
        return pin.SE3(self.rotation, self.position)

    def to_dict(self) -> dict[str, Any]:
        """The mapping form (as on the wire), for status, echo and recordings."""
        out: dict[str, Any] = {"name": self.name, "shape": self.shape}
        if self.shape == "capsule":
            axis = self.rotation[:, 2] * (self.length / 2.0)
            out["a"] = (self.position - axis).tolist()
            out["b"] = (self.position + axis).tolist()
            out["radius"] = self.radius
        else:
            out["position"] = self.position.tolist()
            if self.shape == "sphere":
                out["radius"] = self.radius
            else:
                out["size"] = self.size.tolist()
                out["quat_xyzw"] = pin.Quaternion(self.rotation).coeffs().tolist()
        return out


def _vector3(obj: Mapping[str, Any], name: str, where: str) -> FloatArray:
    value = obj[name]
    if not (isinstance(value, list | tuple) and len(value) == 3):
        raise MessageError(f"{where}.{name}", f"expected 3 numbers [m], got {_show(value)}")
    out = np.empty(3)
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise MessageError(f"{where}.{name}", f"item {i}: expected a number, got {item!r}")
        if not (math.isfinite(item) and abs(item) <= MAX_EXTENT):
            raise MessageError(
                f"{where}.{name}", f"item {i}: expected a finite number within ±{MAX_EXTENT} m"
            )
        out[i] = float(item)
    return out


def _size(obj: Mapping[str, Any], name: str, where: str) -> float:
    value = obj[name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MessageError(f"{where}.{name}", f"expected a number [m], got {_show(value)}")
    if not (math.isfinite(value) and MIN_SIZE <= value <= MAX_EXTENT):
        raise MessageError(
            f"{where}.{name}", f"expected a number in [{MIN_SIZE}, {MAX_EXTENT}] m, got {value!r}"
        )
    return float(value)


def _show(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _rotation_from_axis(axis: FloatArray) -> FloatArray:
    """A rotation whose z column is the unit vector `axis`."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(axis, x), axis])


def obstacle_from_mapping(obj: object, where: str = "obstacles[0]") -> Obstacle:
    """Check one obstacle mapping; raise MessageError naming `where`.field on the first fault."""
    if not isinstance(obj, Mapping):
        raise MessageError(where, f"expected an object, got {type(obj).__name__}")
    shape = obj.get("shape")
    if shape not in SHAPES:
        raise MessageError(f"{where}.shape", f"expected one of {list(SHAPES)}, got {_show(shape)}")
    allowed = SHAPE_FIELDS[shape]
    for key in obj:
        if key not in allowed:
            raise MessageError(
                f"{where}.{key}", f"unknown field for a {shape}; fields: {list(allowed)}"
            )
    required = [k for k in allowed if k != "quat_xyzw"]
    for key in required:
        if key not in obj:
            raise MessageError(f"{where}.{key}", f"missing (a {shape} needs {required})")
    name = obj["name"]
    if not (isinstance(name, str) and 0 < len(name) <= MAX_NAME_CHARS and name.isprintable()):
        raise MessageError(f"{where}.name", f"expected 1 to {MAX_NAME_CHARS} printable characters")
    if shape == "sphere":
        return Obstacle(
            name,
            "sphere",
            _vector3(obj, "position", where),
            np.eye(3),
            _size(obj, "radius", where),
        )
    if shape == "box":
        rotation = np.eye(3)
        if "quat_xyzw" in obj:
            quat = obj["quat_xyzw"]
            ok = isinstance(quat, list | tuple) and len(quat) == 4
            ok = ok and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in quat
            )
            norm = math.sqrt(sum(float(v) ** 2 for v in quat)) if ok else 0.0
            if not (ok and 0.9 <= norm <= 1.1):
                raise MessageError(
                    f"{where}.quat_xyzw", "expected 4 finite numbers with a norm near 1"
                )
            rotation = quat_xyzw_to_matrix(np.array(quat, dtype=float))
        sides = np.array([_size({"size": s}, "size", where) for s in _sides(obj, where)])
        return Obstacle(name, "box", _vector3(obj, "position", where), rotation, size=sides)
    a = _vector3(obj, "a", where)
    b = _vector3(obj, "b", where)
    radius = _size(obj, "radius", where)
    length = float(np.linalg.norm(b - a))
    if length < MIN_SIZE:
        raise MessageError(f"{where}.b", f"must be at least {MIN_SIZE} m from a")
    rotation = _rotation_from_axis((b - a) / length)
    return Obstacle(name, "capsule", (a + b) / 2.0, rotation, radius=radius, length=length)


def _sides(obj: Mapping[str, Any], where: str) -> list[Any]:
    value = obj["size"]
    if not (isinstance(value, list | tuple) and len(value) == 3):
        raise MessageError(f"{where}.size", f"expected 3 side lengths [m], got {_show(value)}")
    return list(value)


def obstacles_from_list(items: object, field: str = "obstacles") -> tuple[Obstacle, ...]:
    """Check a list of obstacle mappings (unique names, at most MAX_OBSTACLES)."""
    if not isinstance(items, Sequence) or isinstance(items, str | bytes):
        raise MessageError(field, f"expected a list of obstacles, got {type(items).__name__}")
    if len(items) > MAX_OBSTACLES:
        raise MessageError(field, f"expected at most {MAX_OBSTACLES} obstacles, got {len(items)}")
    out: list[Obstacle] = []
    seen: set[str] = set()
    for i, item in enumerate(items):
        obstacle = obstacle_from_mapping(item, f"{field}[{i}]")
        if obstacle.name in seen:
            raise MessageError(f"{field}[{i}].name", f"{obstacle.name!r} is given twice")
        seen.add(obstacle.name)
        out.append(obstacle)
    return tuple(out)


__all__ = [
    "MAX_OBSTACLES",
    "SHAPES",
    "Obstacle",
    "obstacle_from_mapping",
    "obstacles_from_list",
]
