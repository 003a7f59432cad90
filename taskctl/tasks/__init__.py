"""Tasks: an error e(q), its Jacobian, a gain and a weight (pink-style)."""

from taskctl.tasks.alignment_task import AlignmentTask, quat_xyzw_to_matrix
from taskctl.tasks.position_task import PositionTask
from taskctl.tasks.posture_task import PostureTask
from taskctl.tasks.task import Objective, TargetNotSet, Task

__all__ = [
    "AlignmentTask",
    "Objective",
    "PositionTask",
    "PostureTask",
    "TargetNotSet",
    "Task",
    "quat_xyzw_to_matrix",
]
