"""Tasks: an error e(q), its Jacobian, a gain and a weight (pink-style)."""

from taskctl.control.tasks.alignment_task import AlignmentTask
from taskctl.control.tasks.frame_task import FrameTask
from taskctl.control.tasks.joint_tasks import JointCentringTask, JointTargetTask
from taskctl.control.tasks.manipulability_task import ManipulabilityTask
from taskctl.control.tasks.position_task import PositionTask
from taskctl.control.tasks.posture_task import PostureTask
from taskctl.control.tasks.relative_task import RelativePositionTask
from taskctl.control.tasks.task import Objective, TargetNotSet, Task

__all__ = [
    "AlignmentTask",
    "FrameTask",
    "JointCentringTask",
    "JointTargetTask",
    "ManipulabilityTask",
    "Objective",
    "PositionTask",
    "PostureTask",
    "RelativePositionTask",
    "TargetNotSet",
    "Task",
]
