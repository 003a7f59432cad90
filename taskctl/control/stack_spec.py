"""The task stack as plain data (no numerics): task kinds, TaskEntry, StackSpec, the limits.

Light on purpose: the wire (taskctl.link.task_messages) and the clients read it without
importing the controller. taskctl.control.task_stack checks a StackSpec against a robot and
builds it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

KINDS: tuple[str, ...] = (
    "distance",
    "alignment",
    "posture",
    "posture_target",
    "joint_target",
    "relative",
    "centring",
    "manipulability",
)
"""Every task kind a stack may name."""

PARAMETERS: dict[str, tuple[str, ...]] = {
    "distance": (),
    "alignment": (),
    "posture": (),
    "posture_target": ("target",),
    "joint_target": ("joints", "target"),
    "relative": ("frame", "reference", "target"),
    "centring": (),
    "manipulability": ("frame",),
}
"""The kind-specific parameters each kind takes (every other one is refused)."""

MAX_LEVELS = 8
"""Priority levels 0 (highest) … MAX_LEVELS − 1."""

MAX_STACK_TASKS = 32
"""Most tasks in one stack."""

DEFAULT_RAMP_S = 0.5
"""Time over which a new stack's activation ramps from 0 to 1 [s]."""

MAX_RAMP_S = 10.0
"""Longest ramp accepted [s]."""


@dataclass(frozen=True)
class TaskEntry:
    """One task of a stack: kind, level (0 = highest), name (unique, default: the kind).

    gain [1/s] > 0, weight > 0 (within its level), max_velocity (task units/s, None: off);
    frame / reference (frame names), target (numbers), joints (joint names): see KINDS.
    """

    kind: str
    level: int
    name: str = ""
    gain: float = 1.0
    weight: float = 1.0
    max_velocity: float | None = None
    frame: str | None = None
    reference: str | None = None
    target: tuple[float, ...] | None = None
    joints: tuple[str, ...] | None = None

    @property
    def task_name(self) -> str:
        """The name the task reports under (its kind when not given)."""
        return self.name or self.kind

    def to_dict(self) -> dict[str, Any]:
        """The entry as a JSON object (the wire form; parameters it does not use omitted)."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "level": self.level,
            "name": self.task_name,
            "gain": self.gain,
            "weight": self.weight,
        }
        if self.max_velocity is not None:
            out["max_velocity"] = self.max_velocity
        for key in ("frame", "reference", "target", "joints"):
            value = getattr(self, key)
            if value is not None:
                out[key] = list(value) if isinstance(value, tuple) else value
        return out


@dataclass(frozen=True)
class StackSpec:
    """A whole stack: its tasks, the ramp [s] it is brought in over, who sent it."""

    tasks: tuple[TaskEntry, ...]
    ramp_s: float = DEFAULT_RAMP_S
    source: str | None = None


__all__ = [
    "DEFAULT_RAMP_S",
    "KINDS",
    "MAX_LEVELS",
    "MAX_RAMP_S",
    "MAX_STACK_TASKS",
    "PARAMETERS",
    "StackSpec",
    "TaskEntry",
]
