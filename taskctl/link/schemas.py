"""The wire schema: every message on a taskctl key as a typed msgspec Struct, and its limits.

These Structs are the one definition of each message: msgspec decodes and validates a payload
against them in one pass (types, vector sizes, string lengths, unknown fields, the schema
version), encodes them, and `msgspec.json.schema` turns them into the JSON Schemas of
docs/protocol.md (`python -m taskctl.link.schema_doc`). What a type cannot say (a unit
quaternion, printable text, q and qdot of the robot's joint count, one of engage or release) is
checked by taskctl.link.messages after decoding.

Units and frames: lengths in metres, angles in radians, times in seconds, poses and twists in
the robot's base frame, quaternions (x, y, z, w); joint vectors in rad (revolute) or m
(prismatic), in the joint order of `info.joint_names`.

Every Struct is tagged `schema` = SCHEMA_VERSION: msgspec writes it first on every message,
reads it when present and rejects any other value; absent means SCHEMA_VERSION.
"""

from __future__ import annotations

import inspect
from typing import Annotated, Any, Literal

import msgspec
from msgspec import UNSET, Meta, Struct, UnsetType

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

# msgspec refuses NaN and Infinity (they are not JSON) and numbers that overflow a float, so a
# decoded float is always finite.
Vector3 = Annotated[list[float], Meta(min_length=3, max_length=3)]
Quaternion = Annotated[list[float], Meta(min_length=4, max_length=4)]
JointVector = Annotated[list[float], Meta(min_length=1, max_length=MAX_JOINTS)]
Source = Annotated[str, Meta(min_length=1, max_length=MAX_SOURCE_CHARS)]
Reason = Annotated[str, Meta(min_length=1, max_length=MAX_REASON_CHARS)]
Count = Annotated[int, Meta(ge=0)]

StatusState = Literal[
    "idle", "tracking", "converged", "unreachable", "holding", "estop", "stopped"
]
STATUS_STATES: tuple[StatusState, ...] = (
    "idle",
    "tracking",
    "converged",
    "unreachable",
    "holding",
    "estop",
    "stopped",
)


class _Message(
    Struct,
    frozen=True,
    kw_only=True,
    forbid_unknown_fields=True,
    omit_defaults=True,
    tag_field="schema",
    tag=SCHEMA_VERSION,
):
    """An input message: unknown fields are rejected, absent optional fields are omitted."""


class GoalMessage(_Message, frozen=True, kw_only=True):
    """`taskctl/<robot>/goal`: where the end effector should go (decoded to control.goal.Goal).

    position [m], base frame; quat_xyzw: unit quaternion (x, y, z, w), base frame, None (or
    absent): orientation free; linear_velocity [m/s] and angular_velocity [rad/s]: the goal's
    feed-forward twist, base frame, None: zero; source: the sender's name (printable).
    """

    position: Vector3
    quat_xyzw: Quaternion | None = None
    linear_velocity: Vector3 | None = None
    angular_velocity: Vector3 | None = None
    source: Source | None = None


class JointStateMessage(_Message, frozen=True, kw_only=True):
    """`taskctl/<robot>/state`: measured q [rad or m] at `stamp` [s, sender's clock].

    qdot [rad/s or m/s] and effort [N·m or N], measured, of q's length; None: not measured.
    command_seq: the `seq` of the lease holder's latest command the robot had taken when it
    measured q (the controller's measure of its loop's delay); None: not reported.
    """

    q: JointVector
    stamp: float
    qdot: JointVector | None = None
    effort: JointVector | None = None
    command_seq: Count | None = None


class CommandMessage(_Message, frozen=True, kw_only=True, omit_defaults=False):
    """`taskctl/<robot>/command`: one controller tick's q target [rad or m], qdot [rad/s, m/s].

    stamp [s, controller's clock]; seq: the tick number, strictly increasing in one run;
    controller: the sender's lease id (absent: none; written only when set); epoch: its goal
    count; epoch_stamp: when that epoch's goal was accepted [s, controller's clock]. Epoch and
    epoch_stamp are always written.
    """

    q: JointVector
    qdot: JointVector
    stamp: float
    seq: Count
    controller: Source | UnsetType | None = UNSET
    epoch: Count = 0
    epoch_stamp: float = 0.0


class EStopMessage(_Message, frozen=True, kw_only=True):
    """`taskctl/<robot>/estop`: exactly one of engage=true or release=true (checked after)."""

    engage: Literal[True] | None = None
    release: Literal[True] | None = None
    reason: Reason | None = None
    source: Source | None = None


class Status(
    Struct,
    frozen=True,
    kw_only=True,
    forbid_unknown_fields=False,
    tag_field="schema",
    tag=SCHEMA_VERSION,
):
    """What a controller reports about one robot, at a lower rate than it ticks.

    An output message: every field is always sent (null when not defined, NaN and infinities
    included), and a reader ignores fields it does not know (they may be added within a schema
    version, see docs/protocol.md, Versioning).

    state: "idle" (no goal yet, holding), "tracking", "converged", "unreachable" (the arm has
    come to rest as near the goal as it gets; position_error is the remaining distance),
    "holding" (see
    hold_reason: no state yet, stale state, solver failure), "estop" (the e-stop is latched:
    zero velocity until a release) or "stopped" (shutting down).
    position_error [m] and orientation_error [rad] are None when not defined (no goal, no
    alignment). tasks: each task's error vector by task name. error: the most recent problem
    (a rejected goal, a hold), None when all is well. rejected_goals / accepted_goals /
    normalised_goals count goals since start; last_rejection is the last rejection's reason,
    last_note the last normalisation's. seq counts status messages, tick counts controller
    ticks; rate_hz is the measured tick rate [Hz]; state_age_s the age of the latest joint
    state [s]; loop_delay_s its lag in the loop, (seq − command_seq)·dt [s] (None: no echo);
    rejected_states counts bad joint states; robot_alive is the robot's liveliness
    token (None: not known yet). goal: the goal in force ({position, quat_xyzw}).
    envelope_rejected_goals counts the rejected goals that were outside the safety envelope
    (included in rejected_goals); superseded_goals counts goals a newer one replaced before
    they were decoded (serve decodes the newest goal at most once a millisecond; they are in
    no other count); rate_limited_goals counts goals dropped by the per-source
    rate limit (not in rejected_goals). estop: True while the e-stop is latched; estop_reason
    says who engaged it and why. commands_sent counts the commands published (one per tick
    once a joint state has arrived: tick == commands_sent + ticks_without_command);
    overruns counts ticks that started more than one period late (the schedule restarted).
    controller_note: the controller's note on the latest tick (e.g. the stall recovery's
    "recovering: joint-space approach to a global IK solution", a solver's fallback), or None.
    realtime_priority: the SCHED_FIFO priority of the control loop, 0 for the normal policy.
    lateness_p50_us / lateness_p99_us / lateness_max_us: how late ticks started since start
    (wake-up minus deadline) [µs], from the loop's own clock; None before the first tick.
    collision: {"enabled": false, ...} or, when on, the closest checked pair ({"pair": [link,
    link or obstacle], "distance" [m], "obstacle"}), the rows of the latest tick, the safety
    distance [m], the obstacle names in force and the accepted/rejected obstacle-set counts.
    qp: the QP backend of the hqp solver ("daqp", "osqp"); None for weighted and pinv.
    task_stack: the task stack in force ({version, source, ramp_s, activation, tasks: [{kind,
    level, name, gain, weight, ..., activation}], outgoing, queued}), the accepted/rejected
    stack counts and the last rejection; see TasksMessage and docs/protocol.md.
    """

    robot: str
    state: StatusState
    seq: int
    tick: int
    stamp: float
    position_error: float | None = None
    orientation_error: float | None = None
    converged: bool = False
    tasks: dict[str, list[float | None]] = msgspec.field(default_factory=dict)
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
    loop_delay_s: float | None = None
    last_note: str | None = None
    rejected_states: int = 0
    robot_alive: bool | None = None
    envelope_rejected_goals: int = 0
    rate_limited_goals: int = 0
    superseded_goals: int = 0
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
    collision: dict[str, Any] | None = None
    qp: str | None = None
    task_stack: dict[str, Any] | None = None


class RobotHealth(
    Struct,
    frozen=True,
    kw_only=True,
    forbid_unknown_fields=False,
    tag_field="schema",
    tag=SCHEMA_VERSION,
):
    """`taskctl/<robot>/health`: the robot process's own report (an output, like Status).

    holder: the lease id of the controller it obeys (None: nobody); contenders: every live
    lease id, oldest first (more than one: a controller ignored the lease). armed: motion is
    allowed; awaiting: why not (None when armed). estop/estop_reason: the latch, persisted
    on the robot's disk. accepted / clamped / dropped / held: commands by outcome since start
    (clamped: over the velocity limit, scaled down; dropped: refused; held: valid but not
    armed); shaped_ticks: ticks whose output the acceleration ramp or the position limits
    changed; stops: disarm events by kind (watchdog, stall, lease, estop, estop_release);
    last_reason: the latest drop, clamp, hold or stop reason. last_seq / epoch: the holder's
    latest. driver / interface: the robot driver; driver_health: its own report. rate_hz:
    the loop's measured rate [Hz]; seq counts health messages; stamp [s, wall clock].
    """

    robot: str
    seq: int
    stamp: float
    driver: str
    interface: str
    holder: str | None = None
    contenders: list[str] = msgspec.field(default_factory=list)
    armed: bool = False
    awaiting: str | None = None
    estop: bool = False
    estop_reason: str | None = None
    accepted: int = 0
    clamped: int = 0
    dropped: int = 0
    held: int = 0
    shaped_ticks: int = 0
    stops: dict[str, int] = msgspec.field(default_factory=dict)
    last_reason: str | None = None
    last_seq: int | None = None
    epoch: int | None = None
    rate_hz: float | None = None
    driver_health: dict[str, Any] = msgspec.field(default_factory=dict)


class ResumeMessage(_Message, frozen=True, kw_only=True):
    """`taskctl/<robot>/resume`: arm the robot after a stop; source: the sender's name."""

    source: Source | None = None


class _Output(Struct, frozen=True, kw_only=True):
    """A part of an output message: every field always written (null when off)."""


class TaskInfo(_Output, frozen=True, kw_only=True):
    """One task of the stack: its name, gain [1/s] and weight."""

    name: str
    gain: float
    weight: float


class BoxInfo(_Output, frozen=True, kw_only=True):
    """An axis-aligned box: its lower and upper corners [m], base frame."""

    lower: list[float]
    upper: list[float]


class SphereInfo(_Output, frozen=True, kw_only=True):
    """A ball: its center [m], base frame, and radius [m]."""

    center: list[float]
    radius: float


class EnvelopeInfo(_Output, frozen=True, kw_only=True):
    """The safety envelope in force (None: that check is off), base frame.

    workspace_box {lower, upper} [m]; workspace_sphere {center [m], radius [m]};
    max_goal_step_m [m]; max_joint_acceleration [rad/s² or m/s²], one number or one per
    joint; max_ee_linear_speed [m/s] and max_ee_angular_speed [rad/s] per world axis.
    """

    workspace_box: BoxInfo | None = None
    workspace_sphere: SphereInfo | None = None
    max_goal_step_m: float | None = None
    max_joint_acceleration: float | list[float] | None = None
    max_ee_linear_speed: float | None = None
    max_ee_angular_speed: float | None = None


class Info(
    Struct,
    frozen=True,
    kw_only=True,
    forbid_unknown_fields=False,
    tag_field="schema",
    tag=SCHEMA_VERSION,
):
    """`taskctl/<robot>/info`: the controller's reply to a `get`, the robot and limits in force.

    urdf: the URDF it uses; joint_names: the order of every q and qdot; lower / upper [rad or
    m] and velocity_limit [rad/s or m/s] per joint; end_effector_frame: the frame goals move;
    tasks: the stack, highest priority first; solver; rate_hz [Hz]; envelope; goal_rate_hz
    [goals/s], goal_burst [goals], goal_total_rate_hz [goals/s]: the goal rate limit;
    estop_key: `taskctl/<robot>/estop`. qp: hqp's QP backend ("daqp", "osqp"; None for
    weighted and pinv).
    """

    robot: str
    urdf: str
    joint_names: list[str]
    lower: list[float]
    upper: list[float]
    velocity_limit: list[float]
    end_effector_frame: str
    tasks: list[TaskInfo]
    solver: str
    rate_hz: float
    envelope: EnvelopeInfo
    goal_rate_hz: float
    goal_burst: float
    goal_total_rate_hz: float
    estop_key: str
    qp: str | None = None


class ObstacleItem(
    Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, omit_defaults=True
):
    """One obstacle in the base frame [m]: sphere, box or capsule.

    sphere: position (centre), radius; box: position (centre), size (full sides), quat_xyzw
    (optional, identity); capsule: a, b (the segment's ends), radius. Which fields a shape
    takes, and their ranges, are checked after decoding (taskctl.control.collision.obstacles).
    """

    name: Annotated[str, Meta(min_length=1, max_length=64)]
    shape: Literal["sphere", "box", "capsule"]
    position: Vector3 | None = None
    radius: float | None = None
    size: Vector3 | None = None
    quat_xyzw: Quaternion | None = None
    a: Vector3 | None = None
    b: Vector3 | None = None


class ObstaclesMessage(_Message, frozen=True, kw_only=True):
    """`taskctl/<robot>/obstacles`: the obstacle set that replaces the one in force.

    obstacles: at most 64, unique names; [] clears the set.
    """

    obstacles: Annotated[list[ObstacleItem], Meta(max_length=64)]


"""The task kinds of a stack (as taskctl.control.task_stack.KINDS)."""

TaskKind = Literal[
    "distance",
    "alignment",
    "posture",
    "posture_target",
    "joint_target",
    "relative",
    "centring",
    "manipulability",
]
Name = Annotated[str, Meta(min_length=1, max_length=64)]
Positive = Annotated[float, Meta(gt=0.0)]


class TaskItem(Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, omit_defaults=True):
    """One task of a stack: kind, priority level (0 = highest), gain [1/s], weight, parameters.

    name: unique in the stack (default: the kind); max_velocity: caps ‖ẋ*‖ (task units/s).
    Parameters by kind: posture_target: target (one value per joint, rad or m); joint_target:
    joints (names), target (one per joint); relative: frame, reference (frame names), target
    (3 numbers, m, in reference's axes); manipulability: frame (optional, default the end
    effector). distance, alignment, posture and centring take none. Checked after decoding.
    """

    kind: TaskKind
    level: Annotated[int, Meta(ge=0, le=7)]
    name: Name | None = None
    gain: Positive = 1.0
    weight: Positive = 1.0
    max_velocity: Positive | None = None
    frame: Name | None = None
    reference: Name | None = None
    target: JointVector | None = None
    joints: Annotated[list[Name], Meta(min_length=1, max_length=MAX_JOINTS)] | None = None


class TasksMessage(_Message, frozen=True, kw_only=True):
    """`taskctl/<robot>/tasks`: the task stack that replaces the one in force.

    tasks: 1 to 32, each at a level 0..7 (no level left empty above a used one); ramp_s: the
    time [s, 0 to 10] over which the new stack's activation ramps from 0 to 1 (0: at once);
    source: the sender's name.
    """

    tasks: Annotated[list[TaskItem], Meta(min_length=1, max_length=32)]
    ramp_s: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.5
    source: Source | None = None


MESSAGES: dict[str, type[Struct]] = {
    "goal": GoalMessage,
    "state": JointStateMessage,
    "command": CommandMessage,
    "estop": EStopMessage,
    "status": Status,
    "health": RobotHealth,
    "resume": ResumeMessage,
    "info": Info,
    "obstacles": ObstaclesMessage,
    "tasks": TasksMessage,
}
"""Every message by the last chunk of its key (`taskctl/<robot>/<name>`)."""


def field_names(message: type[Struct]) -> tuple[str, ...]:
    """The message's JSON fields in wire order: "schema" first, then the Struct's fields."""
    return ("schema", *message.__struct_fields__)


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schema (draft 2020-12) of every message, by key name, as in docs/protocol.md.

    Each is self-contained (the objects it holds under "$defs"); descriptions are the first
    paragraph of the Structs' docstrings. msgspec marks a Struct's tag as required; on the
    wire `schema` is optional on input (absent means SCHEMA_VERSION), so it is given as
    optional with that default here.
    """
    out: dict[str, dict[str, Any]] = {}
    for name, message in MESSAGES.items():
        defs: dict[str, dict[str, Any]] = msgspec.json.schema(message)["$defs"]
        for part in defs.values():
            if "description" in part:
                summary = inspect.cleandoc(part["description"]).split("\n\n")[0]
                part["description"] = " ".join(summary.split())
        schema = defs.pop(message.__name__)
        schema["properties"]["schema"] = {"enum": [SCHEMA_VERSION], "default": SCHEMA_VERSION}
        schema["required"] = [r for r in schema["required"] if r != "schema"]
        if defs:
            schema["$defs"] = defs
        out[name] = schema
    return out
