"""The messages taskctl exchanges, as frozen dataclasses, and their JSON codecs.

Poses are in the robot's base (URDF root) frame, lengths in metres, angles in radians,
times in seconds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from taskctl.control.goal import Goal as Goal  # the wire decodes into the core type
from taskctl.errors import MessageError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EStop:
    """A message on `taskctl/<robot>/estop`: engage (True) or release (False) the e-stop.

    Wire format: {"engage": true} or {"release": true}, exactly one of the two, plus the
    optional "reason" (up to MAX_REASON_CHARS characters) and "source" (the sender's name).
    """

    engage: bool
    reason: str | None = None
    source: str | None = None


# --- wire format (JSON, schema SCHEMA_VERSION; see docs/protocol.md) ---------------------------

SCHEMA_VERSION = 1
"""Version of the JSON schema on every taskctl key; sent as "schema", optional on input."""

ENCODING = "application/json"
"""Zenoh encoding set on every sample taskctl publishes."""

MAX_PAYLOAD_BYTES = 64 * 1024
"""Larger payloads are rejected before parsing."""

QUAT_NORM_RANGE = (0.9, 1.1)
"""A goal quaternion whose norm lies in this range is normalised; outside it, rejected."""

MAX_JOINTS = 64
"""Longest q / qdot vector accepted on the wire."""

MAX_SOURCE_CHARS = 64
"""Longest `source` name accepted in a goal or an e-stop."""

MAX_REASON_CHARS = 200
"""Longest e-stop `reason` accepted."""

GOAL_FIELDS = (
    "schema",
    "position",
    "quat_xyzw",
    "linear_velocity",
    "angular_velocity",
    "source",
)
ESTOP_FIELDS = ("schema", "engage", "release", "reason", "source")
STATE_FIELDS = ("schema", "q", "stamp", "qdot", "effort")
COMMAND_FIELDS = ("schema", "q", "qdot", "stamp", "seq", "controller", "epoch", "epoch_stamp")

StatusState = Literal["idle", "tracking", "converged", "holding", "estop", "stopped"]
STATUS_STATES: tuple[StatusState, ...] = (
    "idle",
    "tracking",
    "converged",
    "holding",
    "estop",
    "stopped",
)


@dataclass(frozen=True)
class JointState:
    """The robot's measured joint state at `stamp` [s, sender's clock].

    q: positions [rad or m]; qdot: velocities [rad/s or m/s] and effort: joint torques [N·m]
    or forces [N], both measured, None where the robot does not send them.
    """

    q: FloatArray
    stamp: float
    qdot: FloatArray | None = None
    effort: FloatArray | None = None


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


@dataclass(frozen=True)
class Status:
    """What a controller reports about one robot, at a lower rate than it ticks.

    state: "idle" (no goal yet, holding), "tracking", "converged", "holding" (see
    hold_reason: no state yet, stale state, solver failure), "estop" (the e-stop is latched:
    zero velocity until a release) or "stopped" (shutting down).
    position_error [m] and orientation_error [rad] are None when not defined (no goal, no
    alignment). tasks: each task's error vector by task name. error: the most recent problem
    (a rejected goal, a hold), None when all is well. rejected_goals / accepted_goals /
    normalised_goals count goals since start; last_rejection is the last rejection's reason,
    last_note the last normalisation's. seq counts status messages, tick counts controller
    ticks; rate_hz is the measured tick rate [Hz]; state_age_s the age of the latest joint
    state [s]; rejected_states counts bad joint states; robot_alive is the robot's liveliness
    token (None: not known yet). goal: the goal in force ({position, quat_xyzw}).
    envelope_rejected_goals counts the rejected goals that were outside the safety envelope
    (included in rejected_goals); rate_limited_goals counts goals dropped by the per-source
    rate limit (not in rejected_goals). estop: True while the e-stop is latched; estop_reason
    says who engaged it and why. commands_sent counts the commands published (one per tick
    once a joint state has arrived: tick == commands_sent + ticks_without_command);
    overruns counts ticks that started more than one period late (the schedule restarted).
    controller_note: the controller's note on the latest tick (e.g. the stall recovery's
    "recovering: joint-space approach to a global IK solution", a solver's fallback), or None.
    realtime_priority: the SCHED_FIFO priority of the control loop, 0 for the normal policy.
    lateness_p50_us / lateness_p99_us / lateness_max_us: how late ticks started since start
    (wake-up minus deadline) [µs], from the loop's own clock; None before the first tick.
    robot_health: the robot's own latest report, in part (holder, armed, awaiting, estop,
    command counts, last_reason, stamp; taskctl.link.robot_health), None before the first.
    """

    robot: str
    state: StatusState
    seq: int
    tick: int
    stamp: float
    position_error: float | None = None
    orientation_error: float | None = None
    converged: bool = False
    tasks: dict[str, list[float]] = field(default_factory=dict)
    solve_time_us: float | None = None
    hold_reason: str | None = None
    error: str | None = None
    rejected_goals: int = 0
    accepted_goals: int = 0
    normalised_goals: int = 0
    last_rejection: str | None = None
    goal: dict[str, list[float] | None] | None = None
    rate_hz: float | None = None
    state_age_s: float | None = None
    last_note: str | None = None
    rejected_states: int = 0
    robot_alive: bool | None = None
    envelope_rejected_goals: int = 0
    rate_limited_goals: int = 0
    estop: bool = False
    estop_reason: str | None = None
    commands_sent: int = 0
    ticks_without_command: int = 0
    overruns: int = 0
    controller_note: str | None = None
    realtime_priority: int = 0
    lateness_p50_us: float | None = None
    lateness_p99_us: float | None = None
    lateness_max_us: float | None = None
    robot_health: dict[str, Any] | None = None


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number in JSON")


_DECODER = json.JSONDecoder(parse_constant=_reject_constant)
"""Built once: `json.loads(..., parse_constant=...)` builds a decoder on every call."""


def _load_object(payload: bytes, key: str, fields: Sequence[str] | None) -> dict[str, Any]:
    """Parse `payload` as one JSON object whose members are all in `fields` (None: any)."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError("<payload>", f"expected bytes, got {type(payload).__name__}", key=key)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(
            "<payload>",
            f"payload is {len(payload)} bytes, larger than the {MAX_PAYLOAD_BYTES} allowed",
            key=key,
        )
    try:
        text = bytes(payload).decode("utf-8")
        value = _DECODER.decode(text)
    except UnicodeDecodeError as exc:
        raise MessageError("<payload>", f"not UTF-8 text: {exc.reason}", key=key) from exc
    except RecursionError as exc:
        raise MessageError("<payload>", "not JSON: nested too deeply", key=key) from exc
    except ValueError as exc:  # json.JSONDecodeError, NaN/Infinity, huge integers
        raise MessageError("<payload>", f"not JSON: {_one_line(str(exc))}", key=key) from exc
    if not isinstance(value, dict):
        raise MessageError(
            "<payload>", f"expected a JSON object, got {_json_type(value)}", key=key
        )
    unknown = [] if fields is None else [name for name in value if name not in fields]
    if unknown and fields is not None:
        raise MessageError(
            _clip(unknown[0]),
            f"unknown field; expected fields: {', '.join(fields)}",
            key=key,
        )
    schema = value.get("schema", SCHEMA_VERSION)
    if schema != SCHEMA_VERSION or isinstance(schema, bool):
        raise MessageError(
            "schema",
            f"schema {_clip(repr(schema))} is not supported; expected {SCHEMA_VERSION}",
            key=key,
        )
    return value


def _clip(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _one_line(text: str) -> str:
    return _clip(" ".join(text.split()), 120)


def _json_type(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    return "an object"


def _number(value: object, key: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MessageError(name, f"expected a number, got {_json_type(value)}", key=key)
    try:
        number = float(value)
    except OverflowError as exc:
        raise MessageError(name, "number out of range", key=key) from exc
    if not math.isfinite(number):
        raise MessageError(name, f"expected a finite number, got {number}", key=key)
    return number


def _vector(value: object, key: str, name: str, size: int | None) -> FloatArray:
    """A JSON array of finite numbers, of length `size` (any length up to MAX_JOINTS if None)."""
    expected = f"{size} numbers" if size is not None else "an array of numbers"
    if not isinstance(value, list):
        raise MessageError(name, f"expected {expected}, got {_json_type(value)}", key=key)
    if size is not None and len(value) != size:
        raise MessageError(name, f"expected {size} numbers, got {len(value)}", key=key)
    if size is None and not 0 < len(value) <= MAX_JOINTS:
        raise MessageError(name, f"expected 1 to {MAX_JOINTS} numbers, got {len(value)}", key=key)
    try:  # the common case, every item a finite float or an int: one conversion
        if all((type(x) is float and math.isfinite(x)) or type(x) is int for x in value):
            return np.array(value, dtype=float)
    except OverflowError:  # an int too large for a float: the loop below names it
        pass
    out = np.empty(len(value))
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise MessageError(
                name, f"item {i}: expected a number, got {_json_type(item)}", key=key
            )
        try:
            number = float(item)
        except OverflowError as exc:
            raise MessageError(name, f"item {i}: number out of range", key=key) from exc
        if not math.isfinite(number):
            raise MessageError(name, f"item {i}: expected a finite number, got {number}", key=key)
        out[i] = number
    return out


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)
"""Built once, like _DECODER: `json.dumps` with options builds an encoder on every call."""


def _dumps(obj: dict[str, Any]) -> bytes:
    return _ENCODER.encode(obj).encode("utf-8")


def _finite_or_none(value: float | None) -> float | None:
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def decode_goal(payload: bytes, key: str = "goal", notes: list[str] | None = None) -> Goal:
    """Parse a goal; raise MessageError naming `key` and the field on any problem.

    Accepted: one JSON object with `position` (3 finite numbers, required), optional
    `quat_xyzw` (4 finite numbers; a norm within QUAT_NORM_RANGE is normalised and a note is
    appended to `notes`, otherwise rejected), optional `linear_velocity` and
    `angular_velocity` (3 finite numbers each), optional `source` (a name, see Goal), optional
    `schema` (must be SCHEMA_VERSION).
    Unknown fields are rejected, so that a misspelt optional field is never silently ignored.
    """
    obj = _load_object(payload, key, GOAL_FIELDS)
    if "position" not in obj:
        raise MessageError("position", "missing; expected 3 numbers [m]", key=key)
    position = _vector(obj["position"], key, "position", 3)
    quat: FloatArray | None = None
    raw_quat = obj.get("quat_xyzw")
    if raw_quat is not None:
        quat = _vector(raw_quat, key, "quat_xyzw", 4)
        norm = math.hypot(*raw_quat)  # the items are finite numbers (checked above)
        low, high = QUAT_NORM_RANGE
        if not low <= norm <= high:
            raise MessageError(
                "quat_xyzw",
                f"norm {norm:.6g} is not within [{low}, {high}]; expected a unit quaternion",
                key=key,
            )
        if abs(norm - 1.0) > 1e-9:
            quat = quat / norm
            if notes is not None:
                notes.append(
                    f"goal on {key!r}: field 'quat_xyzw': norm {norm:.6g} normalised to 1"
                )
    linear = _optional_vector3(obj, "linear_velocity", key)
    angular = _optional_vector3(obj, "angular_velocity", key)
    return Goal(
        position=position,
        quat_xyzw=quat,
        linear_velocity=linear,
        angular_velocity=angular,
        source=_optional_text(obj, "source", key, MAX_SOURCE_CHARS),
    )


def _optional_text(obj: dict[str, Any], name: str, key: str, limit: int) -> str | None:
    """A string of 1 to `limit` printable characters, or None when absent or null."""
    value = obj.get(name)
    if value is None:
        return None
    if not isinstance(value, str):
        raise MessageError(name, f"expected a string, got {_json_type(value)}", key=key)
    if not 0 < len(value) <= limit:
        raise MessageError(name, f"expected 1 to {limit} characters, got {len(value)}", key=key)
    if not value.isprintable():
        raise MessageError(name, "expected printable characters only", key=key)
    return value


def _optional_vector3(obj: dict[str, Any], name: str, key: str) -> FloatArray:
    value = obj.get(name)
    return np.zeros(3) if value is None else _vector(value, key, name, 3)


def encode_goal(goal: Goal) -> bytes:
    """Serialise a goal as JSON (quat_xyzw omitted when None)."""
    obj: dict[str, Any] = {"schema": SCHEMA_VERSION, "position": _list(goal.position)}
    if goal.quat_xyzw is not None:
        obj["quat_xyzw"] = _list(goal.quat_xyzw)
    if np.any(goal.linear_velocity != 0.0):
        obj["linear_velocity"] = _list(goal.linear_velocity)
    if np.any(goal.angular_velocity != 0.0):
        obj["angular_velocity"] = _list(goal.angular_velocity)
    if goal.source is not None:
        obj["source"] = goal.source
    return _dumps(obj)


def decode_estop(payload: bytes, key: str = "estop") -> EStop:
    """Parse an e-stop message: {"engage": true} or {"release": true} (see EStop).

    Exactly one of `engage` and `release`, and it must be `true`: a release is never implied
    (`{"engage": false}` is rejected). Optional `reason`, `source` and `schema`.
    """
    obj = _load_object(payload, key, ESTOP_FIELDS)
    present = [name for name in ("engage", "release") if name in obj]
    if len(present) != 1:
        raise MessageError(
            "engage" if not present else "release",
            'expected exactly one of "engage": true or "release": true',
            key=key,
        )
    name = present[0]
    if obj[name] is not True:
        raise MessageError(name, f"expected true, got {_json_type(obj[name])}", key=key)
    return EStop(
        engage=name == "engage",
        reason=_optional_text(obj, "reason", key, MAX_REASON_CHARS),
        source=_optional_text(obj, "source", key, MAX_SOURCE_CHARS),
    )


def encode_estop(estop: EStop) -> bytes:
    """Serialise an e-stop message as JSON."""
    obj: dict[str, Any] = {"schema": SCHEMA_VERSION, "engage" if estop.engage else "release": True}
    if estop.reason is not None:
        obj["reason"] = estop.reason
    if estop.source is not None:
        obj["source"] = estop.source
    return _dumps(obj)


def _list(values: FloatArray) -> list[float]:
    out: list[float] = np.asarray(values, dtype=float).ravel().tolist()  # Python floats
    return out


def decode_joint_state(payload: bytes, key: str = "state", nq: int | None = None) -> JointState:
    """Parse a joint state {q, stamp}; `nq`, when given, is the required length of q."""
    obj = _load_object(payload, key, STATE_FIELDS)
    if "q" not in obj:
        raise MessageError("q", "missing; expected joint positions", key=key)
    q = _vector(obj["q"], key, "q", nq)
    if "stamp" not in obj:
        raise MessageError("stamp", "missing; expected a time in seconds", key=key)
    qdot = None if obj.get("qdot") is None else _vector(obj["qdot"], key, "qdot", q.size)
    effort = None if obj.get("effort") is None else _vector(obj["effort"], key, "effort", q.size)
    return JointState(q=q, stamp=_number(obj["stamp"], key, "stamp"), qdot=qdot, effort=effort)


def encode_joint_state(state: JointState) -> bytes:
    """Serialise a joint state as JSON (qdot and effort only when present)."""
    obj: dict[str, Any] = {
        "schema": SCHEMA_VERSION,
        "q": _list(state.q),
        "stamp": float(state.stamp),
    }
    if state.qdot is not None:
        obj["qdot"] = _list(state.qdot)
    if state.effort is not None:
        obj["effort"] = _list(state.effort)
    return _dumps(obj)


def decode_command(payload: bytes, key: str = "command", nq: int | None = None) -> Command:
    """Parse a command {q, qdot, stamp, seq}; q and qdot must have the same length (`nq`)."""
    obj = _load_object(payload, key, COMMAND_FIELDS)
    for name in ("q", "qdot", "stamp", "seq"):
        if name not in obj:
            raise MessageError(name, "missing", key=key)
    q = _vector(obj["q"], key, "q", nq)
    qdot = _vector(obj["qdot"], key, "qdot", q.size)
    seq = _count(obj["seq"], key, "seq")
    epoch = _count(obj.get("epoch", 0), key, "epoch")
    controller = _optional_text(obj, "controller", key, MAX_SOURCE_CHARS)
    stamp = _number(obj["stamp"], key, "stamp")
    epoch_stamp = _number(obj.get("epoch_stamp", 0.0), key, "epoch_stamp")
    return Command(
        q=q,
        qdot=qdot,
        stamp=stamp,
        seq=seq,
        controller=controller,
        epoch=epoch,
        epoch_stamp=epoch_stamp,
    )


def _count(value: object, key: str, name: str) -> int:
    """A non-negative JSON integer."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise MessageError(
            name, f"expected a non-negative integer, got {_clip(repr(value))}", key=key
        )
    return value


def encode_command(command: Command) -> bytes:
    """Serialise a command as JSON."""
    return _dumps(
        {
            "schema": SCHEMA_VERSION,
            "q": _list(command.q),
            "qdot": _list(command.qdot),
            "stamp": float(command.stamp),
            "seq": int(command.seq),
            **({} if command.controller is None else {"controller": command.controller}),
            "epoch": int(command.epoch),
            "epoch_stamp": float(command.epoch_stamp),
        }
    )


def status_to_dict(status: Status) -> dict[str, Any]:
    """The JSON object of a status; non-finite numbers become null."""
    obj: dict[str, Any] = {"schema": SCHEMA_VERSION}
    for f in fields(status):
        value = getattr(status, f.name)
        if isinstance(value, float):
            value = _finite_or_none(value)
        obj[f.name] = value
    obj["tasks"] = {
        name: [v if math.isfinite(v) else None for v in map(float, vec)]
        for name, vec in status.tasks.items()
    }
    return obj


def encode_status(status: Status) -> bytes:
    """Serialise a status as JSON (one line, no NaN)."""
    return _dumps(status_to_dict(status))


def decode_status(payload: bytes, key: str = "status") -> dict[str, Any]:
    """Parse a status as a JSON object (for clients: `taskctl status`, tests).

    Fields this version does not know are kept, not rejected: status grows within a schema
    version (docs/protocol.md, Versioning) and clients must ignore what they do not know.
    """
    obj = _load_object(payload, key, None)
    for name in ("robot", "state", "seq"):
        if name not in obj:
            raise MessageError(name, "missing", key=key)
    if obj["state"] not in STATUS_STATES:
        raise MessageError(
            "state",
            f"expected one of {', '.join(STATUS_STATES)}, got {_clip(repr(obj['state']))}",
            key=key,
        )
    return obj
