"""The messages taskctl exchanges and their JSON codecs, over the schemas of taskctl.link.schemas.

The wire types are msgspec Structs (schemas.py); the in-process types are numpy-holding
dataclasses: the core's Goal (taskctl.control.goal, which must not import the wire),
JointState, Command and EStop. Status is a wire Struct used as is. Decoders raise MessageError
naming the key and the field (taskctl.link.wire_errors); encoders write compact JSON and refuse
NaN and infinities in inputs of other processes (a status writes them as null).

Poses are in the robot's base (URDF root) frame, lengths in metres, angles in radians,
times in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

import msgspec
import numpy as np
from numpy.typing import NDArray

from taskctl.control.goal import Goal as Goal  # the wire decodes into the core type
from taskctl.errors import MessageError
from taskctl.link.schemas import ENCODING as ENCODING
from taskctl.link.schemas import MAX_JOINTS as MAX_JOINTS
from taskctl.link.schemas import MAX_PAYLOAD_BYTES as MAX_PAYLOAD_BYTES
from taskctl.link.schemas import MAX_REASON_CHARS as MAX_REASON_CHARS
from taskctl.link.schemas import MAX_SOURCE_CHARS as MAX_SOURCE_CHARS
from taskctl.link.schemas import QUAT_NORM_RANGE as QUAT_NORM_RANGE
from taskctl.link.schemas import SCHEMA_VERSION as SCHEMA_VERSION
from taskctl.link.schemas import STATUS_STATES as STATUS_STATES
from taskctl.link.schemas import (
    CommandMessage,
    EStopMessage,
    GoalMessage,
    JointStateMessage,
    field_names,
)
from taskctl.link.schemas import Status as Status
from taskctl.link.schemas import StatusState as StatusState
from taskctl.link.wire_errors import check_envelope, check_size, explain

FloatArray = NDArray[np.float64]
M = TypeVar("M", bound=msgspec.Struct)

GOAL_FIELDS = field_names(GoalMessage)
ESTOP_FIELDS = field_names(EStopMessage)
STATE_FIELDS = field_names(JointStateMessage)
COMMAND_FIELDS = field_names(CommandMessage)


@dataclass(frozen=True)
class EStop:
    """A message on `taskctl/<robot>/estop`: engage (True) or release (False) the e-stop.

    Wire format: {"engage": true} or {"release": true}, exactly one of the two, plus the
    optional "reason" (up to MAX_REASON_CHARS characters) and "source" (the sender's name).
    """

    engage: bool
    reason: str | None = None
    source: str | None = None


@dataclass(frozen=True)
class JointState:
    """The robot's measured joint state at `stamp` [s, sender's clock].

    q: positions [rad or m]; qdot: velocities [rad/s or m/s] and effort: joint torques [N·m]
    or forces [N], both measured, None where the robot does not send them. command_seq: the
    seq of the controller's latest command the robot had taken when it measured q, None where
    the robot does not report it.
    """

    q: FloatArray
    stamp: float
    qdot: FloatArray | None = None
    effort: FloatArray | None = None
    command_seq: int | None = None


@dataclass(frozen=True)
class Command:
    """One controller tick's output for the robot.

    q: integrated joint position target [rad or m] (q_measured + qdot·dt, inside the limits);
    qdot: joint velocities [rad/s or m/s]; stamp [s, sender's clock]; seq: tick number,
    strictly increasing for one controller run. controller: the lease id of the sender
    (taskctl.link.lease; the robot obeys only the lease holder), None: no lease. epoch: the
    controller's goal count, raised by every goal it accepts; after any stop the robot moves
    again only for a higher epoch (or `taskctl resume`). epoch_stamp: when that epoch's goal
    was accepted [s, sender's clock], 0 for epoch 0.
    """

    q: FloatArray
    qdot: FloatArray
    stamp: float
    seq: int
    controller: str | None = None
    epoch: int = 0
    epoch_stamp: float = 0.0


def _from_numpy(obj: object) -> object:
    if isinstance(obj, np.generic | np.ndarray):
        return obj.tolist()
    raise NotImplementedError(f"cannot encode {type(obj).__name__} as JSON")


ENCODER = msgspec.json.Encoder(enc_hook=_from_numpy)
"""The one JSON encoder of every message (numpy scalars and arrays become numbers, lists)."""
_GOAL = msgspec.json.Decoder(GoalMessage)
_ESTOP = msgspec.json.Decoder(EStopMessage)
_STATE = msgspec.json.Decoder(JointStateMessage)
_COMMAND = msgspec.json.Decoder(CommandMessage)


def decode_message(payload: bytes, key: str, decoder: msgspec.json.Decoder[M]) -> M:
    """Decode and validate one message; on any problem, MessageError naming `key` and field."""
    check_size(payload, key)
    try:
        return decoder.decode(payload)
    except (msgspec.MsgspecError, RecursionError) as exc:
        error: Exception = exc
    if str(error).endswith("at `$.schema`"):  # "schema": 1.0 is 1 (as in JSON Schema's enum)
        try:
            return _with_float_schema(payload, decoder.type)
        except (msgspec.MsgspecError, RecursionError, ValueError) as exc:
            error = exc
    raise explain(error, payload, decoder.type, key) from error


def _with_float_schema(payload: bytes, message: type[M]) -> M:
    """Decode a message whose `schema` is the number SCHEMA_VERSION written as a float."""
    obj = msgspec.json.decode(payload)
    schema = obj.get("schema") if isinstance(obj, dict) else None
    if not (type(schema) is float and schema == SCHEMA_VERSION):
        raise ValueError("not a float schema version")
    del obj["schema"]
    return msgspec.convert(obj, message)


def _finite_list(values: FloatArray, name: str) -> list[float]:
    """The numbers as Python floats; ValueError when one is NaN or infinite (not JSON)."""
    out: list[float] = np.asarray(values, dtype=float).ravel().tolist()
    if not math.isfinite(sum(out)):  # a finite sum: every item is finite (one C loop)
        for x in out:
            _finite(x, name)
    return out


def _finite(value: float, name: str) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"Out of range float values are not JSON compliant: {name}")
    return number


def printable(text: str | None, name: str, key: str) -> str | None:
    """`text` (None passes), or MessageError on field `name` if it is not all printable."""
    if text is not None and not text.isprintable():
        raise MessageError(name, "expected printable characters only", key=key)
    return text


def decode_goal(payload: bytes, key: str = "goal", notes: list[str] | None = None) -> Goal:
    """Parse a goal; raise MessageError naming `key` and the field on any problem.

    Accepted: one JSON object with `position` (3 finite numbers, required), optional
    `quat_xyzw` (4 finite numbers; a norm within QUAT_NORM_RANGE is normalised and a note is
    appended to `notes`, otherwise rejected), optional `linear_velocity` and
    `angular_velocity` (3 finite numbers each), optional `source` (a name, see Goal), optional
    `schema` (must be SCHEMA_VERSION).
    Unknown fields are rejected, so that a misspelt optional field is never silently ignored.
    """
    message = decode_message(payload, key, _GOAL)
    quat: FloatArray | None = None
    if message.quat_xyzw is not None:
        norm = math.hypot(*message.quat_xyzw)
        low, high = QUAT_NORM_RANGE
        if not low <= norm <= high:
            raise MessageError(
                "quat_xyzw",
                f"norm {norm:.6g} is not within [{low}, {high}]; expected a unit quaternion",
                key=key,
            )
        quat = np.array(message.quat_xyzw)
        if abs(norm - 1.0) > 1e-9:
            quat = quat / norm
            if notes is not None:
                notes.append(
                    f"goal on {key!r}: field 'quat_xyzw': norm {norm:.6g} normalised to 1"
                )
    linear, angular = message.linear_velocity, message.angular_velocity
    return Goal(
        position=np.array(message.position),
        quat_xyzw=quat,
        linear_velocity=np.zeros(3) if linear is None else np.array(linear),
        angular_velocity=np.zeros(3) if angular is None else np.array(angular),
        source=printable(message.source, "source", key),
    )


class _GoalSource(msgspec.Struct):
    """Only a goal's `source`; every other field is ignored (peek_goal_source)."""

    source: str | None = None


_GOAL_SOURCE = msgspec.json.Decoder(_GoalSource)


def peek_goal_source(payload: bytes) -> str | None:
    """The `source` of a goal payload, without validating the rest (about 1 µs).

    Raise MessageError (field `source`) when the payload is too large, is not a JSON object,
    or has a `source` that is not a string; decode_goal then says precisely what is wrong.
    Lets the goal intake keep the latest goal of each source before decoding any.
    """
    check_size(payload, "goal")
    try:
        return _GOAL_SOURCE.decode(payload).source
    except msgspec.DecodeError as exc:
        raise MessageError("source", "unreadable goal", key="goal") from exc


def encode_goal(goal: Goal) -> bytes:
    """Serialise a goal as JSON (quat_xyzw, a zero twist and no source omitted)."""
    linear = _finite_list(goal.linear_velocity, "linear_velocity")
    angular = _finite_list(goal.angular_velocity, "angular_velocity")
    quat = goal.quat_xyzw
    return ENCODER.encode(
        GoalMessage(
            position=_finite_list(goal.position, "position"),
            quat_xyzw=None if quat is None else _finite_list(quat, "quat_xyzw"),
            linear_velocity=linear if any(linear) else None,
            angular_velocity=angular if any(angular) else None,
            source=goal.source,
        )
    )


def decode_estop(payload: bytes, key: str = "estop") -> EStop:
    """Parse an e-stop message: {"engage": true} or {"release": true} (see EStop).

    Exactly one of `engage` and `release`, and it must be `true`: a release is never implied
    (`{"engage": false}` is rejected). Optional `reason`, `source` and `schema`.
    """
    message = decode_message(payload, key, _ESTOP)
    if (message.engage is None) == (message.release is None):
        raise MessageError(
            "engage" if message.engage is None else "release",
            'expected exactly one of "engage": true or "release": true',
            key=key,
        )
    return EStop(
        engage=message.engage is True,
        reason=printable(message.reason, "reason", key),
        source=printable(message.source, "source", key),
    )


def encode_estop(estop: EStop) -> bytes:
    """Serialise an e-stop message as JSON."""
    return ENCODER.encode(
        EStopMessage(
            engage=True if estop.engage else None,
            release=None if estop.engage else True,
            reason=estop.reason,
            source=estop.source,
        )
    )


def decode_joint_state(payload: bytes, key: str = "state", nq: int | None = None) -> JointState:
    """Parse a joint state {q, stamp, qdot?, effort?, command_seq?}; `nq`: the length of q.

    qdot and effort, when present, have the length of q.
    """
    message = decode_message(payload, key, _STATE)
    q = np.array(message.q)
    if nq is not None and q.size != nq:
        raise MessageError("q", f"expected {nq} numbers, got {q.size}", key=key)
    return JointState(
        q=q,
        stamp=message.stamp,
        qdot=_same_size(message.qdot, q.size, "qdot", key),
        effort=_same_size(message.effort, q.size, "effort", key),
        command_seq=message.command_seq,
    )


def _same_size(values: list[float] | None, size: int, name: str, key: str) -> FloatArray | None:
    if values is None:
        return None
    if len(values) != size:
        raise MessageError(name, f"expected {size} numbers, got {len(values)}", key=key)
    return np.array(values)


def encode_joint_state(state: JointState) -> bytes:
    """Serialise a joint state as JSON (qdot, effort and command_seq only when present)."""
    qdot, effort = state.qdot, state.effort
    return ENCODER.encode(
        JointStateMessage(
            q=_finite_list(state.q, "q"),
            stamp=_finite(state.stamp, "stamp"),
            qdot=None if qdot is None else _finite_list(qdot, "qdot"),
            effort=None if effort is None else _finite_list(effort, "effort"),
            command_seq=state.command_seq,
        )
    )


def decode_command(payload: bytes, key: str = "command", nq: int | None = None) -> Command:
    """Parse a command {q, qdot, stamp, seq}; q and qdot must have the same length (`nq`)."""
    message = decode_message(payload, key, _COMMAND)
    q = np.array(message.q)
    if nq is not None and q.size != nq:
        raise MessageError("q", f"expected {nq} numbers, got {q.size}", key=key)
    qdot = _same_size(message.qdot, q.size, "qdot", key)
    assert qdot is not None  # required by the schema
    controller = None if message.controller is msgspec.UNSET else message.controller
    return Command(
        q=q,
        qdot=qdot,
        stamp=message.stamp,
        seq=message.seq,
        controller=printable(controller, "controller", key),
        epoch=message.epoch,
        epoch_stamp=message.epoch_stamp,
    )


def encode_command(command: Command) -> bytes:
    """Serialise a command as JSON."""
    return ENCODER.encode(
        CommandMessage(
            q=_finite_list(command.q, "q"),
            qdot=_finite_list(command.qdot, "qdot"),
            stamp=_finite(command.stamp, "stamp"),
            seq=int(command.seq),
            controller=msgspec.UNSET if command.controller is None else command.controller,
            epoch=int(command.epoch),
            epoch_stamp=_finite(command.epoch_stamp, "epoch_stamp"),
        )
    )


def encode_status(status: Status) -> bytes:
    """Serialise a status as JSON (one line; NaN and infinities become null)."""
    return ENCODER.encode(status)


def decode_status(payload: bytes, key: str = "status") -> dict[str, Any]:
    """Parse a status as a JSON object (for clients: `taskctl status`, tests).

    Checked against the Status schema; fields this version does not know are kept, not
    rejected: status grows within a schema version (docs/protocol.md, Versioning) and clients
    must ignore what they do not know.
    """
    return decode_report(payload, key, Status)


def decode_report(payload: bytes, key: str, message: type[msgspec.Struct]) -> dict[str, Any]:
    """An output message (status, health) checked against its Struct, as a JSON object.

    The object keeps the fields the Struct does not know; on any problem, MessageError.
    """
    check_size(payload, key)
    try:
        obj = msgspec.json.decode(payload)
        if isinstance(obj, dict):
            check_envelope(obj, message, key)  # "schema": 1.0 is 1, as for the other messages
            msgspec.convert({k: v for k, v in obj.items() if k != "schema"}, message)
    except (msgspec.MsgspecError, RecursionError) as exc:
        raise explain(exc, payload, message, key) from exc
    if not isinstance(obj, dict):
        raise explain(ValueError("not an object"), payload, message, key)
    return obj
