"""The inertial keys of a TOML joint table: mass [kg], com [m], inertia [kg·m²], checked.

``mass = 3.7``, ``com = [0.0, -0.02, 0.0]`` (default the frame origin) and
``inertia = [ixx, iyy, izz, ixy, ixz, iyz]`` about the centre of mass, all in DH frame i
(the URDF link ``link<i>``). mass and inertia come together or not at all.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from urdf_gen.errors import RobotFileError
from urdf_gen.inertia import Inertial, inertial_problem

INERTIAL_KEYS = ("mass", "com", "inertia")

Fail = Callable[[str | None, str], RobotFileError]
"""fail(key, message): the error naming the line of `key` in this joint's table."""


def _numbers(table: Mapping[str, Any], key: str, count: int, what: str, fail: Fail) -> list[float]:
    value = table[key]
    ok = isinstance(value, list) and len(value) == count
    ok = ok and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    )
    if not ok:
        raise fail(key, f"{what} must be {count} finite numbers, got {value!r}")
    return [float(v) for v in value]


def parse_inertial(table: Mapping[str, Any], joint: int, fail: Fail) -> Inertial | None:
    """The inertial of joint `joint`'s link (1-based) from its table, or None if not given."""
    given = [key for key in INERTIAL_KEYS if key in table]
    if not given:
        return None
    what = f"joint {joint}"
    for key in ("mass", "inertia"):
        if key not in table:
            raise fail(
                given[0], f"{what}: {key!r} is missing: an inertial needs both mass and inertia"
            )
    mass = table["mass"]
    if isinstance(mass, bool) or not isinstance(mass, int | float) or not math.isfinite(mass):
        raise fail("mass", f"{what}: mass must be a finite number in kg, got {mass!r}")
    com = [0.0, 0.0, 0.0]
    if "com" in table:
        com = _numbers(table, "com", 3, f"{what}: com (metres, frame {joint})", fail)
    inertia = _numbers(
        table, "inertia", 6, f"{what}: inertia [ixx, iyy, izz, ixy, ixz, iyz] (kg·m²)", fail
    )
    if mass <= 0.0:
        raise fail("mass", f"{what}: mass must be > 0 kg, got {mass!r}")
    problem = inertial_problem(float(mass), inertia)
    if problem is not None:
        raise fail("inertia", f"{what}: {problem}")
    return Inertial(
        float(mass),
        (com[0], com[1], com[2]),
        (inertia[0], inertia[1], inertia[2], inertia[3], inertia[4], inertia[5]),
    )
