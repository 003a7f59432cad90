"""The task stack as data: which tasks, at which priority levels, with which gains and weights.

A StackSpec (plain data: from a `taskctl/<robot>/tasks` message, a robot file or serve TOML) is
checked against a robot and built into a BuiltStack (Task objects grouped by level, highest
priority first). Task kinds (KINDS, parameters in brackets):

- distance: the end-effector origin to the goal's position [m] (PositionTask)
- alignment: the end-effector axes to the goal's orientation [rad] (AlignmentTask)
- posture: every joint toward the robot's rest configuration (PostureTask)
- posture_target [target: nq joint values]: every joint toward that configuration
- joint_target [joints, target: one value per joint]: the named joints to targets
- relative [frame, reference, target: 3 numbers, m]: frame's origin at target in reference's
  coordinates (RelativePositionTask)
- centring: every joint toward the middle of its range (JointCentringTask)
- manipulability [frame: optional, default the end effector]: up the gradient of Yoshikawa's
  sqrt(det(J Jᵀ)) (ManipulabilityTask)

Joint position and velocity limits (and collision rows) are constraints above every level,
always on: no stack can remove them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taskctl.control.spec import build_tasks
from taskctl.control.stack_spec import (
    DEFAULT_RAMP_S,
    KINDS,
    MAX_LEVELS,
    MAX_RAMP_S,
    MAX_STACK_TASKS,
    PARAMETERS,
    StackSpec,
    TaskEntry,
)
from taskctl.control.tasks import (
    AlignmentTask,
    JointCentringTask,
    JointTargetTask,
    ManipulabilityTask,
    PositionTask,
    PostureTask,
    RelativePositionTask,
    Task,
)
from taskctl.errors import MessageError, ModelError, TaskDefinitionError
from taskctl.model.robot_model import RobotModel
from urdf_gen.robot_file import TaskSpec


@dataclass(frozen=True)
class BuiltStack:
    """A StackSpec built for one robot: levels of Task objects, highest priority first.

    version: 0 for the stack the controller started with, then the count of stacks applied.
    distance / alignment: the tasks the goal drives (None: not in this stack).
    """

    spec: StackSpec
    levels: tuple[tuple[Task, ...], ...]
    distance: PositionTask | None
    alignment: AlignmentTask | None
    version: int = 0
    entries: tuple[TaskEntry, ...] = field(default=())

    @property
    def tasks(self) -> tuple[Task, ...]:
        """Every task, level by level."""
        return tuple(t for level in self.levels for t in level)

    def describe(self) -> list[dict[str, Any]]:
        """The stack as JSON objects (kind, level, name, gain, weight, parameters)."""
        return [e.to_dict() for e in self.entries]


def _fail(index: int, key: str, detail: str) -> MessageError:
    return MessageError(f"tasks[{index}].{key}", detail)


def _finite_positive(value: float | None, index: int, key: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise _fail(index, key, f"expected a finite number > 0, got {value!r}")


def _check_frame(robot: RobotModel, name: str | None, index: int, key: str) -> str:
    if name is None:
        raise _fail(index, key, "required for this kind (a frame name)")
    try:
        robot.frame_id(name)
    except ModelError as exc:
        raise _fail(index, key, str(exc)) from exc
    return name


def _target(entry: TaskEntry, index: int, size: int | None) -> tuple[float, ...]:
    if entry.target is None:
        raise _fail(index, "target", "required for this kind")
    if size is not None and len(entry.target) != size:
        raise _fail(index, "target", f"expected {size} numbers, got {len(entry.target)}")
    if not all(math.isfinite(x) for x in entry.target):
        raise _fail(index, "target", "expected finite numbers")
    return entry.target


def _check_entry(entry: TaskEntry, index: int) -> None:
    """The checks that need no Task object: kind, level, numbers, unused parameters."""
    if entry.kind not in KINDS:
        raise _fail(index, "kind", f"unknown task kind {entry.kind!r}; kinds: {', '.join(KINDS)}")
    if not 0 <= entry.level < MAX_LEVELS:
        raise _fail(index, "level", f"expected 0 to {MAX_LEVELS - 1}, got {entry.level}")
    _finite_positive(entry.gain, index, "gain")
    _finite_positive(entry.weight, index, "weight")
    _finite_positive(entry.max_velocity, index, "max_velocity")
    allowed = PARAMETERS[entry.kind]
    for key in ("frame", "reference", "target", "joints"):
        if getattr(entry, key) is not None and key not in allowed:
            takes = ", ".join(allowed) or "none"
            raise _fail(index, key, f"not a parameter of kind {entry.kind!r} (it takes: {takes})")


def _build_task(robot: RobotModel, entry: TaskEntry, index: int, limits: dict[str, Any]) -> Task:
    """One Task for a checked entry; MessageError names the entry's bad field."""
    kw: dict[str, Any] = {
        "name": entry.task_name,
        "gain": entry.gain,
        "weight": entry.weight,
        "max_velocity": entry.max_velocity,
    }
    ee = robot.end_effector_frame
    kind = entry.kind
    if kind == "distance":
        if kw["max_velocity"] is None:
            kw["max_velocity"] = limits.get("linear")
        return PositionTask(ee, **kw)
    if kind == "alignment":
        if kw["max_velocity"] is None:
            kw["max_velocity"] = limits.get("angular")
        return AlignmentTask(ee, **kw)
    if kind == "posture":
        return PostureTask(robot.rest_q, **kw)
    if kind == "posture_target":
        target = _target(entry, index, robot.nq)
        for j, (x, lo, hi) in enumerate(zip(target, robot.lower, robot.upper, strict=True)):
            if not lo <= x <= hi:
                name = robot.joint_names[j]
                raise _fail(
                    index, "target", f"joint {name!r}: {x} is outside its limits [{lo}, {hi}]"
                )
        return PostureTask(np.array(target), **kw)
    if kind == "joint_target":
        if not entry.joints:
            raise _fail(index, "joints", "required for this kind (joint names)")
        for joint in entry.joints:
            if joint not in robot.joint_names:
                joints = ", ".join(robot.joint_names)
                raise _fail(
                    index, "joints", f"joint {joint!r} is not in the robot; joints: {joints}"
                )
        if len(set(entry.joints)) != len(entry.joints):
            raise _fail(index, "joints", "a joint is given twice")
        target = _target(entry, index, len(entry.joints))
        for joint, x in zip(entry.joints, target, strict=True):
            j = robot.joint_names.index(joint)
            lo, hi = robot.lower[j], robot.upper[j]
            if not lo <= x <= hi:
                raise _fail(
                    index, "target", f"joint {joint!r}: {x} is outside its limits [{lo}, {hi}]"
                )
        return JointTargetTask(robot, list(entry.joints), list(target), **kw)
    if kind == "relative":
        frame = _check_frame(robot, entry.frame, index, "frame")
        reference = _check_frame(robot, entry.reference, index, "reference")
        if frame == reference:
            raise _fail(index, "reference", f"must differ from frame {frame!r}")
        task = RelativePositionTask(frame, reference, **kw)
        task.set_target(np.array(_target(entry, index, 3)))
        return task
    if kind == "centring":
        return JointCentringTask(robot, **kw)
    frame = ee if entry.frame is None else _check_frame(robot, entry.frame, index, "frame")
    return ManipulabilityTask(frame, robot.nq, **kw)


def build_stack(
    robot: RobotModel,
    spec: StackSpec,
    *,
    version: int = 0,
    max_linear_velocity: float | None = None,
    max_angular_velocity: float | None = None,
) -> BuiltStack:
    """Check `spec` against the robot and build it; MessageError names the first bad field.

    Refused: no tasks or more than MAX_STACK_TASKS, an unknown kind, a level outside
    0..MAX_LEVELS-1 or a level left empty below a used one, a repeated name, a second distance
    or alignment task (the goal drives one of each), a parameter the kind does not take, a
    missing one, a vector of the wrong length, a non-finite or out-of-limits number, an
    unknown frame or joint. max_*_velocity: the controller's ‖ẋ*‖ caps of the distance and
    alignment tasks [m/s, rad/s] (a task's own max_velocity wins).
    """
    if not spec.tasks:
        raise MessageError("tasks", f"expected 1 to {MAX_STACK_TASKS} tasks, got none")
    if len(spec.tasks) > MAX_STACK_TASKS:
        raise MessageError("tasks", f"expected at most {MAX_STACK_TASKS}, got {len(spec.tasks)}")
    if not (math.isfinite(spec.ramp_s) and 0.0 <= spec.ramp_s <= MAX_RAMP_S):
        raise MessageError("ramp_s", f"expected 0 to {MAX_RAMP_S} s, got {spec.ramp_s!r}")
    names: set[str] = set()
    once: dict[str, int] = {}
    for index, entry in enumerate(spec.tasks):
        _check_entry(entry, index)
        if entry.task_name in names:
            raise _fail(index, "name", f"task name {entry.task_name!r} is given twice")
        names.add(entry.task_name)
        if entry.kind in ("distance", "alignment"):
            if entry.kind in once:
                raise _fail(
                    index,
                    "kind",
                    f"a second {entry.kind!r} task (the first is tasks[{once[entry.kind]}])",
                )
            once[entry.kind] = index
    used = sorted({e.level for e in spec.tasks})
    for expected, level in enumerate(used):
        if level != expected:
            index = next(i for i, e in enumerate(spec.tasks) if e.level == level)
            raise _fail(index, "level", f"level {level} is used but level {expected} is empty")
    limits = {"linear": max_linear_velocity, "angular": max_angular_velocity}
    built: list[list[Task]] = [[] for _ in used]
    distance: PositionTask | None = None
    alignment: AlignmentTask | None = None
    for index, entry in enumerate(spec.tasks):
        try:
            task = _build_task(robot, entry, index, limits)
        except TaskDefinitionError as exc:
            if isinstance(exc, MessageError):
                raise
            raise _fail(index, "kind", str(exc)) from exc
        built[entry.level].append(task)
        if isinstance(task, PositionTask):
            distance = task
        elif isinstance(task, AlignmentTask):
            alignment = task
    return BuiltStack(
        spec,
        tuple(tuple(level) for level in built),
        distance,
        alignment,
        version,
        spec.tasks,
    )


SEED_KINDS = ("distance", "alignment", "posture")
"""The seed's task kinds: a robot file naming only these (no levels, no parameters) keeps the
seed's stack rules (one level per task in file order, posture last; taskctl.control.spec)."""


def robot_file_stack(
    robot: RobotModel,
    specs: Sequence[TaskSpec],
    *,
    max_linear_velocity: float | None = None,
    max_angular_velocity: float | None = None,
) -> BuiltStack:
    """The stack a robot file's tasks ask for (version 0).

    Only seed kinds without `level` or parameters: the seed's rules (build_tasks). Otherwise
    every task is one entry of build_stack, at its `level` (default: its place in the file);
    a problem is reported as `line N: task 'kind': <field>: <reason>`.
    """
    if all(s.name in SEED_KINDS and s.level is None and not s.params for s in specs):
        built = build_tasks(
            robot,
            specs,
            max_linear_velocity=max_linear_velocity,
            max_angular_velocity=max_angular_velocity,
        )
        return stack_of_tasks(built, [t.name for t in built])
    entries = []
    for index, s in enumerate(specs):
        p = dict(s.params)
        entries.append(
            TaskEntry(
                s.name,
                index if s.level is None else s.level,
                "",
                s.gain,
                s.weight,
                p.get("max_velocity"),
                p.get("frame"),
                p.get("reference"),
                p.get("target"),
                p.get("joints"),
            )
        )
    try:
        return build_stack(
            robot,
            StackSpec(tuple(entries), 0.0),
            max_linear_velocity=max_linear_velocity,
            max_angular_velocity=max_angular_velocity,
        )
    except MessageError as exc:
        found = re.fullmatch(r"tasks\[(\d+)\]\.(\w+)", exc.field)
        if found is None:
            raise TaskDefinitionError(f"tasks: {exc.detail}") from exc
        spec = specs[int(found.group(1))]
        where = f"line {spec.line}: " if spec.line > 0 else ""
        raise TaskDefinitionError(
            f"{where}task {spec.name!r}: {found.group(2)}: {exc.detail}"
        ) from exc


def stack_of_tasks(tasks: Sequence[Task], kinds: Sequence[str]) -> BuiltStack:
    """A BuiltStack of already built tasks, one level each in order (a robot file's stack)."""
    entries = tuple(
        TaskEntry(kind, level, t.name, t.gain, t.weight, t.max_velocity)
        for level, (t, kind) in enumerate(zip(tasks, kinds, strict=True))
    )
    return BuiltStack(
        StackSpec(entries, 0.0),
        tuple((t,) for t in tasks),
        next((t for t in tasks if isinstance(t, PositionTask)), None),
        next((t for t in tasks if isinstance(t, AlignmentTask)), None),
        0,
        entries,
    )


__all__ = [
    "DEFAULT_RAMP_S",
    "KINDS",
    "MAX_LEVELS",
    "MAX_RAMP_S",
    "MAX_STACK_TASKS",
    "PARAMETERS",
    "BuiltStack",
    "StackSpec",
    "TaskEntry",
    "build_stack",
    "robot_file_stack",
    "stack_of_tasks",
]
