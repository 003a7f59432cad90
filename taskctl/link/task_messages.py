"""The task stack on `taskctl/<robot>/tasks` ⇄ bytes (JSON, docs/protocol.md).

{"schema": 1, "ramp_s": 0.5, "tasks": [{"kind": "distance", "level": 0, "gain": 1.0}, ...]}
replaces the whole stack. msgspec checks the types (taskctl.link.schemas.TasksMessage: kinds,
levels 0..7, positive gains and weights, lengths, no NaN); what needs the robot (frames, joints,
vector lengths against the joint count, limits, empty levels) is checked when the stack is
built (taskctl.control.task_stack.build_stack). Light: no controller imported.
"""

from __future__ import annotations

import msgspec

from taskctl.control.stack_spec import KINDS as TASK_KINDS
from taskctl.control.stack_spec import MAX_RAMP_S, StackSpec, TaskEntry
from taskctl.errors import MessageError
from taskctl.link.messages import ENCODER, decode_message
from taskctl.link.schemas import TaskItem, TasksMessage, field_names
from taskctl.link.session import KEY_PREFIX, robot_keys
from taskctl.link.wire_errors import explain_object

TASKS_FIELDS = field_names(TasksMessage)
_DECODER = msgspec.json.Decoder(TasksMessage)


def tasks_key(robot: str) -> str:
    """The task-stack key of `robot`: `taskctl/<robot>/tasks` (put by anyone)."""
    return f"{KEY_PREFIX}/{robot_keys(robot).robot}/tasks"


def _entry(item: TaskItem) -> TaskEntry:
    return TaskEntry(
        kind=item.kind,
        level=item.level,
        name=item.name or "",
        gain=item.gain,
        weight=item.weight,
        max_velocity=item.max_velocity,
        frame=item.frame,
        reference=item.reference,
        target=None if item.target is None else tuple(item.target),
        joints=None if item.joints is None else tuple(item.joints),
    )


def spec_of(message: TasksMessage) -> StackSpec:
    """The StackSpec a decoded message asks for."""
    return StackSpec(tuple(_entry(t) for t in message.tasks), message.ramp_s, message.source)


def _clearer(exc: MessageError) -> MessageError:
    """Msgspec's words, with the valid choices added where they help."""
    detail = exc.detail
    if "invalid enum value" in detail and ".kind" in detail:
        detail = f"{detail}; kinds: {', '.join(TASK_KINDS)}"
    elif exc.field == "ramp_s":
        detail = f"expected 0 to {MAX_RAMP_S:g} s ({detail})"
    elif exc.field == "tasks" and detail.startswith("expected ") and "numbers" in detail:
        detail = detail.replace("numbers", "tasks")
    else:
        return exc
    return MessageError(exc.field, detail, key=exc.key)


def decode_tasks(payload: bytes, key: str = "tasks") -> StackSpec:
    """Parse a task-stack message; MessageError names the key and the first bad field."""
    try:
        return spec_of(decode_message(payload, key, _DECODER))
    except MessageError as exc:
        raise _clearer(exc) from exc


def tasks_from_object(obj: dict[str, object], where: str) -> StackSpec:
    """A stack from a parsed TOML or JSON object (the message's form); errors name `where`."""
    try:
        message = msgspec.convert(obj, TasksMessage)
    except msgspec.ValidationError as exc:
        raise _clearer(explain_object(exc, dict(obj), TasksMessage, where)) from exc
    return spec_of(message)


def encode_tasks(spec: StackSpec) -> bytes:
    """Serialise a stack (the form decode_tasks reads)."""
    items = [TaskItem(**entry.to_dict()) for entry in spec.tasks]
    return ENCODER.encode(TasksMessage(tasks=items, ramp_s=spec.ramp_s, source=spec.source))


__all__ = [
    "TASKS_FIELDS",
    "decode_tasks",
    "encode_tasks",
    "spec_of",
    "tasks_from_object",
    "tasks_key",
]
