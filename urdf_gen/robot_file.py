"""Robot files: the seed's line format (.dh) and the richer TOML format, parsed to RobotFile.

The data model comes first, then `load_robot_file` and the .dh parser; the TOML parser is in
urdf_gen.robot_toml. docs/robot-files.md describes both formats.
Conventions (stated in the README): standard DH is Rz(θ)·Tz(d)·Tx(a)·Rx(α); modified (Craig)
DH is Rx(α)·Tx(a)·Rz(θ)·Tz(d). Units are metres and radians. Joint i's position q_i IS θ_i
(revolute) or d_i (prismatic); the value in the file is the joint's initial position.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from urdf_gen.errors import RobotFileError
from urdf_gen.inertia import Inertial
from urdf_gen.ros2_section import Ros2Section

JointType = Literal["revolute", "prismatic"]
Convention = Literal["standard", "modified"]
Mode = Literal["run", "sim", "real", "all"]

MODES: tuple[Mode, ...] = ("run", "sim", "real", "all")
KNOWN_TASKS: tuple[str, ...] = (
    "distance",
    "alignment",
    "posture",
    "posture_target",
    "joint_target",
    "relative",
    "centring",
    "manipulability",
)
"""Task kinds a robot file may name (as taskctl.control.stack_spec.KINDS)."""

TASK_PARAMETERS: tuple[str, ...] = ("joints", "target", "frame", "reference", "max_velocity")
"""Kind-specific task keys of a TOML robot file (which kind takes which: docs/robot-files.md)."""

Matrix4 = tuple[tuple[float, float, float, float], ...]
"""A homogeneous transform as 4 rows of 4 floats."""


@dataclass(frozen=True)
class DhParameters:
    """One row of a DH table: θ [rad], d [m], a [m], α [rad]."""

    theta: float
    d: float
    a: float
    alpha: float


@dataclass(frozen=True)
class JointSpec:
    """A movable joint: its DH row (the joint variable's value is the initial position)."""

    name: str
    type: JointType
    dh: DhParameters
    lower: float
    upper: float
    velocity_limit: float | None = None
    """Maximum |q̇| in rad/s or m/s; None means the controller's default."""
    acceleration_limit: float | None = None
    """Maximum |q̈| in rad/s² or m/s², enforced by the robot's guard; None: the default."""
    inertial: Inertial | None = None
    """Mass, centre of mass and inertia of DH link i (frame i); None: estimated."""
    effort_limit: float | None = None
    """Maximum |torque| [N·m] (or force [N], prismatic) of the joint's actuator, the URDF's
    <limit effort>; None: estimated from the gravity load (urdf_gen.emit.effort_limits)."""

    @property
    def initial_position(self) -> float:
        """The joint variable's value in the file: θ (revolute) or d (prismatic)."""
        return self.dh.theta if self.type == "revolute" else self.dh.d


@dataclass(frozen=True)
class TaskSpec:
    """A task line: its name (the task kind), its gain [1/s], and where it was written.

    level: its priority level (0 = highest; None: the seed's order, one level per task, posture
    last); params: kind-specific (key, value) pairs of TASK_PARAMETERS (TOML only).
    """

    name: str
    gain: float
    line: int = 0
    weight: float = 1.0
    level: int | None = None
    params: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class CollisionSpec:
    """Collision geometry settings of a robot file (TOML `[collision]`; defaults for `.dh`).

    radius: capsule radius [m] of every link without an entry in `radii` (None: the radius of
    the drawn segments, see urdf_gen.emit.segment_radius). radii: (link name, radius [m])
    pairs. exclude: link-name pairs never checked against each other (adjacent links are
    always excluded). line, radii_line, exclude_line: where the table and those keys are
    (0: not in the file), for error messages about link names.
    """

    radius: float | None = None
    radii: tuple[tuple[str, float], ...] = ()
    exclude: tuple[tuple[str, str], ...] = ()
    line: int = 0
    radii_line: int = 0
    exclude_line: int = 0


@dataclass(frozen=True)
class RobotFile:
    """A parsed robot file. Either DH joints, or a URDF path (`urdf`) with named frames."""

    path: Path
    name: str
    joints: tuple[JointSpec, ...]
    end_effector: DhParameters
    tasks: tuple[TaskSpec, ...]
    mode: Mode
    convention: Convention = "standard"
    base: Matrix4 | None = None
    """World (URDF root) to DH frame 0; None is the identity."""
    tool: Matrix4 | None = None
    """Appended after the end-effector DH transform; None is the identity."""
    urdf: Path | None = None
    """For URDF input: the URDF file; joints is then empty and limits come from the URDF."""
    end_effector_frame: str = "ee_link"
    initial_q: tuple[float, ...] | None = None
    """For URDF input: initial joint positions (None: zeros clipped into the limits)."""
    rest_q: tuple[float, ...] | None = None
    """Rest configuration for the posture task (None: the initial configuration)."""
    ros2: Ros2Section | None = None
    """TOML `[ros2]`: how the ros2 robot driver reaches the arm (urdf_gen.ros2_section)."""
    extras: dict[str, object] = field(default_factory=dict, compare=False)
    collision: CollisionSpec = field(default_factory=CollisionSpec)
    """Collision geometry settings (capsule radii, excluded link pairs)."""

    @property
    def n_joints(self) -> int:
        """Number of movable joints in the DH table (0 for URDF input)."""
        return len(self.joints)


# --- parsing ---------------------------------------------------------------------------------

MAX_JOINTS = 64
"""More joints than this is taken for a corrupt file, not a robot."""

MAX_TASKS = 32

NAME_PATTERN = re.compile(r"[A-Za-z0-9_-]+")
"""Robot, joint and frame names: one Zenoh key segment (`taskctl/<name>/...`), URDF-safe."""

_JOINT_TYPE_CODES: dict[str, JointType] = {"0": "revolute", "1": "prismatic"}
_DH_FIELDS = ("theta", "d", "a", "alpha")
_DH_UNITS = {"theta": "radians", "d": "metres", "a": "metres", "alpha": "radians"}


def read_text(path: Path) -> str:
    """Read `path` as UTF-8 text without NUL bytes, or raise RobotFileError."""
    if path.is_dir():
        raise RobotFileError(
            path,
            0,
            "is a directory; expected a robot file (.toml, .urdf or the seed's line format)",
        )
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise RobotFileError(
            path, 0, "no such file; expected a robot file (.toml, .urdf or the seed's line format)"
        ) from exc
    except OSError as exc:
        raise RobotFileError(path, 0, f"cannot read: {exc.strerror or exc}") from exc
    nul = data.find(b"\0")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise RobotFileError(path, line, "NUL byte: expected a text file, got binary data")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise RobotFileError(
            path, line, f"byte 0x{data[exc.start]:02x} is not UTF-8: expected a text file"
        ) from exc


def check_name(path: Path, line: int, what: str, name: str) -> str:
    """Return `name` if it is a valid key segment ([A-Za-z0-9_-]+), else raise."""
    if not NAME_PATTERN.fullmatch(name):
        raise RobotFileError(
            path, line, f"{what} must match [A-Za-z0-9_-]+ (a zenoh key segment), got {name!r}"
        )
    return name


def parse_number(path: Path, line: int, what: str, unit: str, token: str) -> float:
    """Parse a finite float from `token`, or raise naming `what` and its unit."""
    try:
        value = float(token)
    except ValueError:
        raise RobotFileError(
            path, line, f"{what} must be a number in {unit}, got {token!r}"
        ) from None
    if not math.isfinite(value):
        raise RobotFileError(
            path, line, f"{what} must be a finite number in {unit}, got {token!r}"
        )
    return value


def check_task(path: Path, line: int, name: str, gain: float, seen: set[str]) -> None:
    """Raise unless `name` is a known, not yet seen task and `gain` is finite and positive."""
    if name not in KNOWN_TASKS:
        raise RobotFileError(
            path, line, f"unknown task {name!r}; expected one of {', '.join(KNOWN_TASKS)}"
        )
    if name in seen:
        raise RobotFileError(path, line, f"task {name!r} is given twice")
    if not gain > 0.0:
        raise RobotFileError(path, line, f"task {name!r}: gain must be > 0, got {gain!r}")
    seen.add(name)


def check_mode(path: Path, line: int, mode: str) -> Mode:
    """Return `mode` if it is one of MODES, else raise."""
    for known in MODES:
        if mode == known:
            return known
    raise RobotFileError(path, line, f"unknown mode {mode!r}; expected one of {', '.join(MODES)}")


def check_limits(path: Path, line: int, index: int, lower: float, upper: float) -> None:
    """Raise if lower > upper for joint `index` (1-based)."""
    if lower > upper:
        raise RobotFileError(
            path, line, f"joint {index}: lower limit {lower!r} is above upper limit {upper!r}"
        )


def check_initial(path: Path, line: int, joint: JointSpec, index: int) -> None:
    """Raise unless the joint's initial position (its DH variable) lies within its limits."""
    q0 = joint.initial_position
    if not joint.lower <= q0 <= joint.upper:
        var = "theta" if joint.type == "revolute" else "d"
        raise RobotFileError(
            path,
            line,
            f"joint {index}: initial position {var} = {q0!r} is outside its limits "
            f"[{joint.lower!r}, {joint.upper!r}]",
        )


def physical_lines(text: str) -> list[str]:
    """The lines an editor shows: split at LF, CRLF or CR only (not at form feeds etc.)."""
    lines = re.split(r"\r\n|\r|\n", text)
    if lines and lines[-1] == "":
        lines.pop()
    return lines


class _Lines:
    """The significant lines of a .dh file: tokens with their physical line numbers."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.items: list[tuple[int, list[str]]] = []
        physical = physical_lines(text)
        for number, raw in enumerate(physical, start=1):
            tokens = raw.split("#", 1)[0].split()
            if tokens:
                self.items.append((number, tokens))
        self.end_line = len(physical) + 1 if physical else 1
        self.pos = 0

    def next(self, expected: str) -> tuple[int, list[str]]:
        """Return the next significant line, or raise naming what was expected there."""
        if self.pos >= len(self.items):
            if not self.items:
                raise RobotFileError(self.path, 1, f"empty file: expected {expected}")
            raise RobotFileError(self.path, self.end_line, f"missing line: expected {expected}")
        item = self.items[self.pos]
        self.pos += 1
        return item

    def peek(self) -> tuple[int, list[str]] | None:
        """Return the next significant line without consuming it."""
        return self.items[self.pos] if self.pos < len(self.items) else None

    def take(self, count: int, expected: str) -> tuple[int, list[str]]:
        """Return the next line, which must hold exactly `count` values."""
        line, tokens = self.next(expected)
        if len(tokens) != count:
            raise RobotFileError(
                self.path, line, f"expected {expected}, got {len(tokens)} value(s)"
            )
        return line, tokens


def _parse_int(path: Path, line: int, what: str, token: str, low: int, high: int) -> int:
    try:
        value = int(token)
    except ValueError:
        raise RobotFileError(
            path, line, f"{what} must be an integer from {low} to {high}, got {token!r}"
        ) from None
    if not low <= value <= high:
        raise RobotFileError(path, line, f"{what} must be from {low} to {high}, got {value}")
    return value


def parse_dh(path: Path, text: str) -> RobotFile:
    """Parse the seed's line format (see the module docstring of docs/robot-files.md)."""
    lines = _Lines(path, text)
    line, tokens = lines.take(1, "the number of joints n (one integer)")
    n = _parse_int(path, line, "number of joints", tokens[0], 1, MAX_JOINTS)

    line, tokens = lines.take(n, f"{n} joint types (0 revolute, 1 prismatic)")
    types: list[JointType] = []
    for i, token in enumerate(tokens, start=1):
        kind = _JOINT_TYPE_CODES.get(token)
        if kind is None:
            raise RobotFileError(
                path, line, f"joint {i}: type must be 0 (revolute) or 1 (prismatic), got {token!r}"
            )
        types.append(kind)

    expected = f"{4 * n} dh values (theta d a alpha for each joint), on one line or 4 per line"
    dh_line, tokens = lines.next(expected)
    row_lines = [dh_line] * n
    if len(tokens) == 4 * n:
        row_tokens = [tokens[4 * i : 4 * i + 4] for i in range(n)]
    elif len(tokens) == 4:
        row_tokens = [tokens]
        for i in range(1, n):
            row_lines[i], more = lines.take(4, f"4 dh values for joint {i + 1} (theta d a alpha)")
            row_tokens.append(more)
    else:
        raise RobotFileError(path, dh_line, f"expected {expected}, got {len(tokens)} value(s)")
    rows = [_dh_row(path, row_lines[i], f"joint {i + 1}", row_tokens[i]) for i in range(n)]
    line, tokens = lines.take(4, "4 end-effector dh values (theta d a alpha)")
    end_effector = _dh_row(path, line, "end effector", tokens)

    _check_no_extra_dh_row(lines, n, line)
    limits: list[list[float]] = []
    for side in ("lower", "upper"):
        line, tokens = lines.take(n, f"{n} {side} joint limits")
        values = []
        for i, token in enumerate(tokens):
            unit = "radians" if types[i] == "revolute" else "metres"
            values.append(parse_number(path, line, f"joint {i + 1}: {side} limit", unit, token))
        limits.append(values)
        if side == "upper":
            for i in range(n):
                check_limits(path, line, i + 1, limits[0][i], limits[1][i])

    joints = tuple(
        JointSpec(f"joint{i + 1}", types[i], rows[i], limits[0][i], limits[1][i]) for i in range(n)
    )
    for i, joint in enumerate(joints, start=1):
        check_initial(path, row_lines[i - 1], joint, i)

    line, tokens = lines.take(1, "the number of tasks m (one integer)")
    m = _parse_int(path, line, "number of tasks", tokens[0], 0, MAX_TASKS)
    tasks = _parse_dh_tasks(path, lines, m)

    line, tokens = lines.take(1, f"the mode ({' | '.join(MODES)})")
    mode = check_mode(path, line, tokens[0])
    line, tokens = lines.take(1, "the robot name")
    name = check_name(path, line, "robot name", tokens[0])

    extra = lines.peek()
    if extra is not None:
        raise RobotFileError(
            path, extra[0], f"extra line after the robot name: {' '.join(extra[1])!r}"
        )
    return RobotFile(
        path=path, name=name, joints=joints, end_effector=end_effector, tasks=tasks, mode=mode
    )


def _check_no_extra_dh_row(lines: _Lines, n: int, ee_line: int) -> None:
    """Raise at `ee_line` when the file holds one dh row too many before the limits.

    Read in order, an extra row of 4 dh values is taken for the end-effector row and the real
    end-effector row for the lower limits, which would be reported one line late, as a count of
    limits. Seen from here: the next line holds 4 values where n != 4 limits belong, and the
    one after it holds the n lower limits.
    """
    ahead = lines.items[lines.pos : lines.pos + 2]
    if n == 4 or len(ahead) < 2 or len(ahead[0][1]) != 4 or len(ahead[1][1]) != n:
        return
    raise RobotFileError(
        lines.path,
        ee_line,
        f"one dh row too many: expected {n} joint rows, then the end-effector row, then the "
        f"{n} lower limits (line {ahead[0][0]} holds 4 values, line {ahead[1][0]} holds {n})",
    )


def _dh_row(path: Path, line: int, what: str, tokens: list[str]) -> DhParameters:
    values = [
        parse_number(path, line, f"{what}: {field_}", _DH_UNITS[field_], token)
        for field_, token in zip(_DH_FIELDS, tokens, strict=True)
    ]
    return DhParameters(*values)


def _parse_dh_tasks(path: Path, lines: _Lines, m: int) -> tuple[TaskSpec, ...]:
    """Read m `name gain` pairs: all on one line, or one pair per line."""
    if m == 0:
        return ()
    expected = f"{m} task(s) as 'name gain' pairs, on one line or one per line"
    line, tokens = lines.next(expected)
    groups: list[tuple[int, list[str]]]
    if len(tokens) == 2 * m:
        groups = [(line, tokens[2 * k : 2 * k + 2]) for k in range(m)]
    elif len(tokens) == 2:
        groups = [(line, tokens)]
        for k in range(1, m):
            groups.append(lines.take(2, f"task {k + 1} of {m} as 'name gain'"))
    else:
        raise RobotFileError(path, line, f"expected {expected}, got {len(tokens)} value(s)")
    tasks: list[TaskSpec] = []
    seen: set[str] = set()
    for task_line, (name, token) in groups:
        gain = parse_number(path, task_line, f"task {name!r}: gain", "1/s", token)
        check_task(path, task_line, name, gain, seen)
        tasks.append(TaskSpec(name, gain, task_line))
    return tuple(tasks)
