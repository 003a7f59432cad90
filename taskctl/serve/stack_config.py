"""Task stacks of `taskctl serve`, per robot, from the TOML `[stack.<robot>]` tables.

    [stack.iiwa14]                 # the stack at start, in place of the robot file's
    tasks = [
      { kind = "distance", level = 0 },
      { kind = "joint_target", level = 1, joints = ["a1"], target = [0.4] },
      { kind = "manipulability", level = 2, gain = 0.5 },
    ]

A table has the fields of a `taskctl/<robot>/tasks` message (docs/protocol.md, Tasks; its
`ramp_s` is not used at start). The stack is checked against the robot when serve starts
(status `task_stack.version` 1); a stack put on `taskctl/<robot>/tasks` replaces it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from taskctl.control.stack_spec import StackSpec
from taskctl.control.task_stack import BuiltStack, build_stack
from taskctl.errors import ConfigError, MessageError
from taskctl.link.task_messages import tasks_from_object
from taskctl.model.robot_model import RobotModel


def stacks_from_table(table: object, path: Path, prefix: str) -> dict[str, StackSpec]:
    """Parse `[stack.<robot>]` tables; ConfigError names the file, the table and the field."""
    if not isinstance(table, dict):
        raise ConfigError(
            f"{path}: {prefix}stack must be a table of robot names ([stack.<robot>])"
        )
    out: dict[str, StackSpec] = {}
    for robot, sub in table.items():
        where = f"{path}: {prefix}stack.{robot}"
        if robot == "*":
            raise ConfigError(
                f"{where}: a stack names one robot's joints and frames; "
                "give [stack.<robot>] tables"
            )
        if not isinstance(sub, dict):
            raise ConfigError(f"{where} must be a table with a tasks list")
        try:
            out[robot] = tasks_from_object(sub, where)
        except MessageError as exc:
            raise ConfigError(f"{where}: field {exc.field!r}: {exc.detail}") from exc
    return out


def initial_stack(
    robot: RobotModel,
    spec: StackSpec,
    source: str,
    *,
    max_linear_velocity: float | None = None,
    max_angular_velocity: float | None = None,
) -> BuiltStack:
    """`spec` built for `robot` as serve starts it (no ramp: in force from the first tick).

    ConfigError `SOURCE: stack.<robot>: field 'tasks[i].<key>': <reason>` (one line) where
    the robot cannot have it; `taskctl serve` and `taskctl check-config` both build it here.
    max_*_velocity: the controller's ‖ẋ*‖ caps [m/s, rad/s] (build_stack).
    """
    try:
        return build_stack(
            robot,
            dataclasses.replace(spec, ramp_s=0.0),
            max_linear_velocity=max_linear_velocity,
            max_angular_velocity=max_angular_velocity,
        )
    except MessageError as exc:
        raise ConfigError(
            f"{source}: stack.{robot.name}: field {exc.field!r}: {exc.detail}"
        ) from exc


__all__ = ["initial_stack", "stacks_from_table"]
