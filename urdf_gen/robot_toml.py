"""The richer robot file format (TOML): DH tables with names, velocities, base/tool, or a URDF.

See docs/robot-files.md for the format. Every error is a RobotFileError naming the TOML file
and the line of the offending key (the table's header line if the key is missing, 0 if neither
can be found).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from urdf_gen.dh import xyz_rpy_transform
from urdf_gen.errors import RobotFileError
from urdf_gen.robot_collision import parse_collision
from urdf_gen.robot_file import (
    KNOWN_TASKS,
    MAX_JOINTS,
    MAX_TASKS,
    TASK_PARAMETERS,
    Convention,
    DhParameters,
    JointSpec,
    JointType,
    Matrix4,
    RobotFile,
    TaskSpec,
    check_initial,
    check_limits,
    check_mode,
    check_name,
    check_task,
)
from urdf_gen.ros2_section import parse_ros2
from urdf_gen.toml_context import TomlContext
from urdf_gen.toml_inertial import INERTIAL_KEYS, Fail, parse_inertial
from urdf_gen.urdf_input import parse_urdf_input

_ROBOT_KEYS = (
    "name",
    "mode",
    "convention",
    "end_effector",
    "end_effector_frame",
    "base",
    "tool",
    "rest_q",
    "urdf",
    "initial_q",
)


_JOINT_KEYS = (
    "name",
    "type",
    "theta",
    "d",
    "a",
    "alpha",
    "lower",
    "upper",
    "velocity",
    "acceleration",
    "effort",
    *INERTIAL_KEYS,
)


_TASK_KEYS = ("name", "gain", "weight", "level", *TASK_PARAMETERS)
MAX_LEVEL = 7
"""Highest priority level number a task may name (levels 0..7)."""


_PLACEMENT_KEYS = ("xyz", "rpy")


_DH_UNITS = {"theta": "radians", "d": "metres", "a": "metres", "alpha": "radians"}


RESERVED_NAMES = re.compile(
    r"world|base_link|base_joint|ee_joint|link\d+(_motion)?|joint\d+_fixed"
)
"""Names the URDF emitter generates; user joint and frame names must not take them."""


_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)|\s*\(at end of document\)")


def _first_long_number_line(text: str) -> int:
    """Line (1-based) of the first run of 1000+ digits, else the last line."""
    m = re.search(r"\d{1000,}", text)
    return text.count("\n", 0, m.start()) + 1 if m else text.count("\n") + 1


def parse_toml(path: Path, text: str) -> RobotFile:
    """Parse the TOML robot format (docs/robot-files.md) from `text` read from `path`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        m = _TOML_POSITION.search(message)
        line = text.count("\n") + 1
        if m and m.group(1):
            line = int(m.group(1))
        detail = _TOML_POSITION.sub("", message)
        detail = detail[:1].lower() + detail[1:]
        raise RobotFileError(path, line, f"invalid toml: {detail}") from exc
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        line = _first_long_number_line(text)
        raise RobotFileError(path, line, f"invalid toml: {exc}") from exc
    ctx = TomlContext(path, text)
    for key in data:
        if key not in ("robot", "joints", "tasks", "ros2", "collision"):
            raise ctx.fail(
                "",
                0,
                key,
                f"unknown table {key!r}; expected one of robot, joints, tasks, ros2, collision",
            )
    if "robot" not in data:
        raise RobotFileError(path, 1, "missing [robot] table (name, mode, ...)")
    robot = ctx.table(data["robot"], "robot", 0, "[robot]", _ROBOT_KEYS)
    if "name" not in robot:
        raise ctx.fail("robot", 0, None, "[robot]: missing key 'name'")
    name = check_name(
        path,
        ctx.lines.line("robot", 0, "name"),
        "robot name",
        ctx.string(robot, "robot", 0, "name", "robot name"),
    )
    mode_line = ctx.lines.line("robot", 0, "mode")
    mode = "run"
    if "mode" in robot:
        mode = ctx.string(robot, "robot", 0, "mode", "mode")
    tasks = _parse_tasks(ctx, data.get("tasks", []))
    if "urdf" in robot:
        parsed = parse_urdf_input(ctx, robot, name, check_mode(path, mode_line, mode), tasks)
        return _with_ros2(ctx, data, parsed, None)

    convention: Convention = "standard"
    if "convention" in robot:
        value = ctx.string(robot, "robot", 0, "convention", "convention")
        if value not in ("standard", "modified"):
            raise ctx.fail(
                "robot",
                0,
                "convention",
                f"unknown convention {value!r}; expected standard or modified",
            )
        convention = "standard" if value == "standard" else "modified"
    if "initial_q" in robot:
        raise ctx.fail(
            "robot",
            0,
            "initial_q",
            "initial_q is for urdf input; a dh joint's theta (revolute) or d (prismatic) "
            "is its initial position",
        )
    joints = _parse_joints(ctx, data.get("joints"))
    end_effector = DhParameters(0.0, 0.0, 0.0, 0.0)
    if "end_effector" in robot:
        end_effector = _parse_ee_row(ctx, robot["end_effector"])
    ee_frame = "ee_link"
    if "end_effector_frame" in robot:
        ee_frame = _frame_name(ctx, robot)
        if ee_frame in {j.name for j in joints}:
            raise ctx.fail(
                "robot",
                0,
                "end_effector_frame",
                f"end_effector_frame {ee_frame!r} is also a joint name",
            )
    base = _placement(ctx, robot, "base") if "base" in robot else None
    tool = _placement(ctx, robot, "tool") if "tool" in robot else None
    rest_q = None
    if "rest_q" in robot:
        rest_q = ctx.numbers(robot, "robot", "rest_q", "rest_q", len(joints), "radians or metres")
        for i, (q, joint) in enumerate(zip(rest_q, joints, strict=True), start=1):
            if not joint.lower <= q <= joint.upper:
                raise ctx.fail(
                    "robot",
                    0,
                    "rest_q",
                    f"rest_q: joint {i}: {q!r} is outside its limits "
                    f"[{joint.lower!r}, {joint.upper!r}]",
                )
    parsed = RobotFile(
        path=path,
        name=name,
        joints=joints,
        end_effector=end_effector,
        tasks=tasks,
        mode=check_mode(path, mode_line, mode),
        convention=convention,
        base=base,
        tool=tool,
        end_effector_frame=ee_frame,
        rest_q=rest_q,
    )
    return _with_ros2(ctx, data, parsed, len(joints))


def _with_ros2(
    ctx: TomlContext, data: Mapping[str, Any], parsed: RobotFile, n_joints: int | None
) -> RobotFile:
    if "collision" in data:

        def fail(key: str | None, message: str) -> RobotFileError:
            return ctx.fail("collision", 0, key, message)

        spec = parse_collision(
            data["collision"], fail, lambda key: ctx.lines.line("collision", 0, key or None)
        )
        parsed = replace(parsed, collision=spec)
    if "ros2" not in data:
        return parsed
    return replace(parsed, ros2=parse_ros2(ctx, data["ros2"], n_joints, ctx.path.parent))


def _frame_name(ctx: TomlContext, robot: Mapping[str, Any]) -> str:
    line = ctx.lines.line("robot", 0, "end_effector_frame")
    value = ctx.string(robot, "robot", 0, "end_effector_frame", "end_effector_frame")
    check_name(ctx.path, line, "end_effector_frame", value)
    if RESERVED_NAMES.fullmatch(value):
        raise RobotFileError(
            ctx.path, line, f"end_effector_frame {value!r} is a name the urdf emitter generates"
        )
    return value


def _parse_ee_row(ctx: TomlContext, value: object) -> DhParameters:
    what = "end_effector"
    if isinstance(value, list):
        values = ctx.numbers({what: value}, "robot", what, what, 4, "theta d a alpha")
        return DhParameters(*values)
    if isinstance(value, dict):
        table = ctx.table(value, "robot.end_effector", 0, what, tuple(_DH_UNITS))
        row = [
            ctx.number(table, "robot.end_effector", 0, k, f"{what}: {k}", unit)
            if k in table
            else 0.0
            for k, unit in _DH_UNITS.items()
        ]
        return DhParameters(*row)
    raise ctx.fail(
        "robot",
        0,
        what,
        f"end_effector must be a dh row [theta, d, a, alpha] or a table, got {value!r} "
        "(a frame name is only for urdf input)",
    )


def _placement(ctx: TomlContext, robot: Mapping[str, Any], key: str) -> Matrix4:
    section = f"robot.{key}"
    table = ctx.table(robot[key], section, 0, key, _PLACEMENT_KEYS)
    xyz = (0.0, 0.0, 0.0)
    rpy = (0.0, 0.0, 0.0)
    if "xyz" in table:
        x, y, z = ctx.numbers(table, section, "xyz", f"{key}.xyz", 3, "metres")
        xyz = (x, y, z)
    if "rpy" in table:
        r, p, yaw = ctx.numbers(table, section, "rpy", f"{key}.rpy", 3, "radians")
        rpy = (r, p, yaw)
    T = xyz_rpy_transform(xyz, rpy)
    return tuple((float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in T)


def _parse_joints(ctx: TomlContext, value: object) -> tuple[JointSpec, ...]:
    if value is None:
        raise RobotFileError(ctx.path, 0, "missing [[joints]]: expected 1 to 64 joint tables")
    if not isinstance(value, list):
        raise ctx.fail("", 0, "joints", "joints must be an array of tables ([[joints]])")
    if not 1 <= len(value) <= MAX_JOINTS:
        raise ctx.fail("joints", 0, None, f"expected 1 to {MAX_JOINTS} joints, got {len(value)}")
    joints: list[JointSpec] = []
    names: set[str] = set()
    for index, item in enumerate(value):
        i = index + 1
        table = ctx.table(item, "joints", index, f"joint {i}", _JOINT_KEYS)
        name = f"joint{i}"
        if "name" in table:
            line = ctx.lines.line("joints", index, "name")
            name = check_name(
                ctx.path,
                line,
                f"joint {i}: name",
                ctx.string(table, "joints", index, "name", "name"),
            )
            if RESERVED_NAMES.fullmatch(name) and name != f"joint{i}":
                raise RobotFileError(
                    ctx.path,
                    line,
                    f"joint {i}: name {name!r} is a name the urdf emitter generates",
                )
        if name in names:
            raise ctx.fail("joints", index, "name", f"joint {i}: name {name!r} is used twice")
        names.add(name)
        kind: JointType = "revolute"
        if "type" in table:
            text = ctx.string(table, "joints", index, "type", f"joint {i}: type")
            if text not in ("revolute", "prismatic"):
                raise ctx.fail(
                    "joints",
                    index,
                    "type",
                    f"joint {i}: unknown type {text!r}; expected revolute or prismatic",
                )
            kind = "revolute" if text == "revolute" else "prismatic"
        unit = "radians" if kind == "revolute" else "metres"
        row = []
        for key, dh_unit in _DH_UNITS.items():
            row.append(
                ctx.number(table, "joints", index, key, f"joint {i}: {key}", dh_unit)
                if key in table
                else 0.0
            )
        limits = []
        for key in ("lower", "upper"):
            if key not in table:
                raise ctx.fail("joints", index, None, f"joint {i}: missing key {key!r} ({unit})")
            limits.append(ctx.number(table, "joints", index, key, f"joint {i}: {key}", unit))
        check_limits(ctx.path, ctx.lines.line("joints", index, "upper"), i, *limits)
        rates: dict[str, float | None] = {"velocity": None, "acceleration": None, "effort": None}
        effort_unit = "N·m" if kind == "revolute" else "N"
        for key, rate_unit in (
            ("velocity", f"{unit}/s"),
            ("acceleration", f"{unit}/s²"),
            ("effort", effort_unit),
        ):
            if key not in table:
                continue
            value = ctx.number(table, "joints", index, key, f"joint {i}: {key}", rate_unit)
            if value <= 0.0:
                raise ctx.fail(
                    "joints", index, key, f"joint {i}: {key} must be > 0, got {value!r}"
                )
            rates[key] = value
        inertial = parse_inertial(table, i, _joint_fail(ctx, index))
        joint = JointSpec(
            name,
            kind,
            DhParameters(*row),
            limits[0],
            limits[1],
            rates["velocity"],
            rates["acceleration"],
            inertial,
            rates["effort"],
        )
        check_initial(
            ctx.path,
            ctx.lines.line("joints", index, "theta" if kind == "revolute" else "d"),
            joint,
            i,
        )
        joints.append(joint)
    return tuple(joints)


def _joint_fail(ctx: TomlContext, index: int) -> Fail:
    def fail(key: str | None, message: str) -> RobotFileError:
        return ctx.fail("joints", index, key, message)

    return fail


def _parse_tasks(ctx: TomlContext, value: object) -> tuple[TaskSpec, ...]:
    if not isinstance(value, list):
        raise ctx.fail("", 0, "tasks", "tasks must be an array of tables ([[tasks]])")
    if len(value) > MAX_TASKS:
        raise ctx.fail("tasks", 0, None, f"expected at most {MAX_TASKS} tasks, got {len(value)}")
    tasks: list[TaskSpec] = []
    seen: set[str] = set()
    for index, item in enumerate(value):
        table = ctx.table(item, "tasks", index, f"task {index + 1}", _TASK_KEYS)
        if "name" not in table:
            raise ctx.fail("tasks", index, None, f"task {index + 1}: missing key 'name'")
        name = ctx.string(table, "tasks", index, "name", f"task {index + 1}: name")
        gain = 1.0
        if "gain" in table:
            gain = ctx.number(table, "tasks", index, "gain", f"task {name!r}: gain", "1/s")
        weight = 1.0
        if "weight" in table:
            weight = ctx.number(table, "tasks", index, "weight", f"task {name!r}: weight", "units")
            if weight <= 0.0:
                raise ctx.fail(
                    "tasks", index, "weight", f"task {name!r}: weight must be > 0, got {weight!r}"
                )
        line = ctx.lines.line("tasks", index, "name")
        if name in KNOWN_TASKS and name not in seen:
            check_task(ctx.path, ctx.lines.line("tasks", index, "gain"), name, gain, seen)
        else:
            check_task(ctx.path, line, name, gain, seen)
        level = None
        if "level" in table:
            level = table["level"]
            if type(level) is not int or not 0 <= level <= MAX_LEVEL:
                raise ctx.fail(
                    "tasks",
                    index,
                    "level",
                    f"task {name!r}: level must be an integer 0 to {MAX_LEVEL}, got {level!r}",
                )
        params = _task_params(ctx, table, index, name)
        tasks.append(TaskSpec(name, gain, line, weight, level, params))
    return tuple(tasks)


def _task_params(
    ctx: TomlContext, table: Mapping[str, Any], index: int, name: str
) -> tuple[tuple[str, Any], ...]:
    """The kind-specific keys of a task (types only; which kind takes which: taskctl)."""
    out: list[tuple[str, Any]] = []
    for key in TASK_PARAMETERS:
        if key not in table:
            continue
        value = table[key]
        what = f"task {name!r}: {key}"
        if key in ("frame", "reference"):
            out.append((key, ctx.string(table, "tasks", index, key, what)))
        elif key == "max_velocity":
            speed = ctx.number(table, "tasks", index, key, what, "task units/s")
            if speed <= 0.0:
                raise ctx.fail("tasks", index, key, f"{what} must be > 0, got {speed!r}")
            out.append((key, speed))
        elif key == "joints":
            if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
                raise ctx.fail("tasks", index, key, f"{what} must be a list of joint names")
            out.append((key, tuple(value)))
        else:
            ok = isinstance(value, list) and bool(value)
            ok = ok and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
            if not ok:
                raise ctx.fail("tasks", index, key, f"{what} must be a list of finite numbers")
            out.append((key, tuple(float(v) for v in value)))
    return tuple(out)
