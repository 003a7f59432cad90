"""Robot-file task specs → tasks (one priority level each, in file order) and limits."""

from __future__ import annotations

from collections.abc import Sequence

from taskctl.control.limits import JointPositionLimit, Limit, VelocityLimit
from taskctl.control.tasks import AlignmentTask, PositionTask, PostureTask, Task
from taskctl.errors import TaskDefinitionError
from taskctl.model.robot_model import RobotModel
from urdf_gen.robot_file import KNOWN_TASKS, TaskSpec


def _where(spec: TaskSpec) -> str:
    return f"line {spec.line}: " if spec.line > 0 else ""


def build_tasks(
    robot: RobotModel,
    specs: Sequence[TaskSpec],
    *,
    max_linear_velocity: float | None = None,
    max_angular_velocity: float | None = None,
) -> list[Task]:
    """One task per spec, ordered by priority: the file's order, with posture always last.

    distance → PositionTask on the end-effector frame, alignment → AlignmentTask on it,
    posture → PostureTask toward robot.rest_q. max_*_velocity saturate ‖ẋ*‖ [m/s, rad/s].
    """
    if not specs:
        raise TaskDefinitionError(f"no tasks given; expected some of {list(KNOWN_TASKS)}")
    tasks: list[Task] = []
    posture: Task | None = None
    seen: set[str] = set()
    frame = robot.end_effector_frame
    for spec in specs:
        if spec.name in seen:
            raise TaskDefinitionError(f"{_where(spec)}task {spec.name!r} is given twice")
        seen.add(spec.name)
        try:
            if spec.name == "distance":
                tasks.append(
                    PositionTask(
                        frame, gain=spec.gain, weight=spec.weight, max_velocity=max_linear_velocity
                    )
                )
            elif spec.name == "alignment":
                tasks.append(
                    AlignmentTask(
                        frame,
                        gain=spec.gain,
                        weight=spec.weight,
                        max_velocity=max_angular_velocity,
                    )
                )
            elif spec.name == "posture":
                posture = PostureTask(robot.rest_q, gain=spec.gain, weight=spec.weight)
            else:
                raise TaskDefinitionError(
                    f"unknown task {spec.name!r}; tasks: {list(KNOWN_TASKS)}"
                )
        except TaskDefinitionError as exc:
            raise TaskDefinitionError(f"{_where(spec)}{exc}") from exc
    if posture is not None:
        tasks.append(posture)
    return tasks


def build_limits(robot: RobotModel, *, gain: float = 0.5, margin: float = 0.02) -> list[Limit]:
    """Joint position limits (velocity damper `gain`, activation `margin`), then velocity."""
    return [JointPositionLimit(robot, gain=gain, margin=margin), VelocityLimit(robot)]
