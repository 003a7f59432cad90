"""Tasks: an error e(q), its Jacobian, a gain and a weight (pink-style)."""

from taskctl.tasks.alignment_task import AlignmentTask
from taskctl.tasks.frame_task import FrameTask
from taskctl.tasks.position_task import PositionTask
from taskctl.tasks.posture_task import PostureTask
from taskctl.tasks.task import Objective, TargetNotSet, Task

__all__ = [
    "AlignmentTask",
    "FrameTask",
    "Objective",
    "PositionTask",
    "PostureTask",
    "TargetNotSet",
    "Task",
]
