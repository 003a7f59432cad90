"""A robot given by an existing URDF: its movable joints, limits and links, checked.

Two ways in: a TOML file with `urdf = "..."` (parse_urdf_input) and a `.urdf` file given
directly (parse_urdf_file). Errors name the file the user gave and a line: the TOML's `urdf`
key, or the URDF element's line.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from urdf_gen.errors import RobotFileError
from urdf_gen.robot_file import DhParameters, Mode, RobotFile, TaskSpec, check_name
from urdf_gen.toml_context import TomlContext

DEFAULT_URDF_TASKS = (TaskSpec("distance", 1.0, 0), TaskSpec("alignment", 1.0, 0))
"""Tasks of a bare .urdf robot file: the end effector to the goal pose (as ur5_urdf.toml)."""


@dataclass(frozen=True)
class UrdfChain:
    """What a robot file needs of a URDF: its name, links, movable joints and leaf links.

    movable: (joint name, lower, upper) in Pinocchio's order (depth first from the root),
    limits in rad or m. leaves: links that are no joint's parent, with the number of movable
    joints between the root and them, in file order.
    """

    name: str
    links: tuple[str, ...]
    movable: tuple[tuple[str, float, float], ...]
    leaves: tuple[tuple[str, int], ...]

    def end_link(self) -> str:
        """The leaf with the most movable joints above it (ties: the first in the file)."""
        most = max(depth for _, depth in self.leaves)
        return next(name for name, depth in self.leaves if depth == most)


def read_urdf_chain(urdf_path: Path, where: Path, line: int) -> UrdfChain:
    """Read and check `urdf_path`; errors are raised as `where:line: ...` (line 0: none)."""
    try:
        root = ET.fromstring(urdf_path.read_bytes())
    except (OSError, ET.ParseError) as exc:
        raise RobotFileError(where, line, f"cannot read urdf {str(urdf_path)!r}: {exc}") from exc
    if root.tag != "robot":
        raise RobotFileError(
            where, line, f"{urdf_path}: expected a <robot> element at the top, got <{root.tag}>"
        )
    links = tuple(str(link.get("name")) for link in root.iter("link"))
    movable: list[tuple[str, float, float]] = []
    parents: set[str] = set()
    depth: dict[str, int] = {}
    for joint in chain_order(root):
        parent, child = joint.find("parent"), joint.find("child")
        parent_name = "" if parent is None else str(parent.get("link"))
        parents.add(parent_name)
        jtype = joint.get("type")
        jname = str(joint.get("name"))
        if child is not None:
            depth[str(child.get("link"))] = depth.get(parent_name, 0) + (jtype != "fixed")
        if jtype == "fixed":
            continue
        if jtype not in ("revolute", "prismatic"):
            raise RobotFileError(
                where,
                line,
                f"{urdf_path}: joint {jname!r} is {jtype}; expected revolute or prismatic "
                "joints with limits (a continuous joint needs a <limit> and type revolute)",
            )
        limit = joint.find("limit")
        try:
            lower = float(limit.get("lower", "nan")) if limit is not None else math.nan
            upper = float(limit.get("upper", "nan")) if limit is not None else math.nan
        except ValueError:
            lower = upper = math.nan
        if not (math.isfinite(lower) and math.isfinite(upper)):
            raise RobotFileError(
                where, line, f"{urdf_path}: joint {jname!r} needs finite <limit lower upper>"
            )
        movable.append((jname, lower, upper))
    leaves = tuple((name, depth.get(name, 0)) for name in links if name not in parents)
    return UrdfChain(str(root.get("name", "")), links, tuple(movable), leaves)


def parse_urdf_file(path: Path) -> RobotFile:
    """A `.urdf` given as the robot file: name from <robot name>, end effector UrdfChain.end_link.

    Tasks: DEFAULT_URDF_TASKS; mode run; initial q: zeros clipped into the limits. Another end
    effector, tasks or q: a .toml robot file with urdf input.
    """
    chain = read_urdf_chain(path, path, 0)
    name = check_name(path, 0, "urdf robot name (<robot name=...>)", chain.name)
    if not chain.movable:
        raise RobotFileError(path, 0, "the urdf has no revolute or prismatic joint to control")
    return RobotFile(
        path=path,
        name=name,
        joints=(),
        end_effector=DhParameters(0.0, 0.0, 0.0, 0.0),
        tasks=DEFAULT_URDF_TASKS,
        mode="run",
        urdf=path,
        end_effector_frame=chain.end_link(),
    )


def parse_urdf_input(
    ctx: TomlContext, robot: Mapping[str, Any], name: str, mode: Mode, tasks: tuple[TaskSpec, ...]
) -> RobotFile:
    """The RobotFile of a TOML [robot] table with `urdf = "<path relative to the TOML>"`."""
    for key in ("convention", "base", "tool", "end_effector_frame"):
        if key in robot:
            raise ctx.fail(
                "robot",
                0,
                key,
                f"{key} is not used with urdf input; name the end effector with "
                'end_effector = "<frame>" and put fixed offsets in the urdf',
            )
    rel = ctx.string(robot, "robot", 0, "urdf", "urdf")
    urdf_line = ctx.lines.line("robot", 0, "urdf")
    urdf_path = ctx.path.parent / rel
    if not urdf_path.is_file():
        raise RobotFileError(ctx.path, urdf_line, f"urdf file {str(urdf_path)!r} does not exist")
    chain = read_urdf_chain(urdf_path, ctx.path, urdf_line)
    links = list(chain.links)
    if "end_effector" not in robot:
        raise ctx.fail("robot", 0, None, '[robot]: urdf input needs end_effector = "<link>"')
    ee = robot["end_effector"]
    if not isinstance(ee, str) or ee not in links:
        raise ctx.fail(
            "robot",
            0,
            "end_effector",
            f"end_effector {ee!r} is not a link of {urdf_path.name}; links: {links}",
        )
    vectors: dict[str, tuple[float, ...]] = {}
    for key in ("initial_q", "rest_q"):
        if key not in robot:
            continue
        values = ctx.numbers(robot, "robot", key, key, len(chain.movable), "radians or metres")
        for (jname, lower, upper), q in zip(chain.movable, values, strict=True):
            if not lower <= q <= upper:
                raise ctx.fail(
                    "robot",
                    0,
                    key,
                    f"{key}: joint {jname!r}: {q!r} is outside its limits [{lower!r}, {upper!r}]",
                )
        vectors[key] = values
    return RobotFile(
        path=ctx.path,
        name=name,
        joints=(),
        end_effector=DhParameters(0.0, 0.0, 0.0, 0.0),
        tasks=tasks,
        mode=mode,
        urdf=urdf_path,
        end_effector_frame=ee,
        initial_q=vectors.get("initial_q"),
        rest_q=vectors.get("rest_q"),
    )


def chain_order(root: ET.Element) -> list[ET.Element]:
    """The URDF's joints depth first from the root link, as Pinocchio numbers them."""
    joints = list(root.iter("joint"))
    children: dict[str, list[ET.Element]] = {}
    child_links = set()
    for joint in joints:
        parent, child = joint.find("parent"), joint.find("child")
        parent_name = "" if parent is None else str(parent.get("link"))
        children.setdefault(parent_name, []).append(joint)
        if child is not None:
            child_links.add(str(child.get("link")))
    roots = [str(link.get("name")) for link in root.iter("link")]
    roots = [name for name in roots if name not in child_links]
    ordered: list[ET.Element] = []
    visited: set[str] = set()

    def visit(link: str) -> None:
        if link in visited:  # a cycle: Pinocchio rejects it later
            return
        visited.add(link)
        for joint in children.get(link, []):
            ordered.append(joint)
            child = joint.find("child")
            visit("" if child is None else str(child.get("link")))

    for name in roots:
        visit(name)
    seen = {id(j) for j in ordered}
    return ordered + [j for j in joints if id(j) not in seen]
