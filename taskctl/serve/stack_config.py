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

from pathlib import Path

from taskctl.control.stack_spec import StackSpec
from taskctl.errors import ConfigError, MessageError
from taskctl.link.task_messages import tasks_from_object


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


__all__ = ["stacks_from_table"]
