"""Robot files: the seed's line format (.dh) and the richer TOML format, parsed to RobotFile.

Only the data model lives here for now; the parser (load_robot_file) is added below it.
Conventions (stated in the README): standard DH is Rz(θ)·Tz(d)·Tx(a)·Rx(α); modified (Craig)
DH is Rx(α)·Tx(a)·Rz(θ)·Tz(d). Units are metres and radians. Joint i's position q_i IS θ_i
(revolute) or d_i (prismatic); the value in the file is the joint's initial position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

JointType = Literal["revolute", "prismatic"]
Convention = Literal["standard", "modified"]
Mode = Literal["run", "sim", "real", "all"]

MODES: tuple[Mode, ...] = ("run", "sim", "real", "all")
KNOWN_TASKS: tuple[str, ...] = ("distance", "alignment", "posture")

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

    @property
    def initial_position(self) -> float:
        """The joint variable's value in the file: θ (revolute) or d (prismatic)."""
        return self.dh.theta if self.type == "revolute" else self.dh.d


@dataclass(frozen=True)
class TaskSpec:
    """A task line: its name, its gain [1/s], and where it was written (for error messages)."""

    name: str
    gain: float
    line: int = 0
    weight: float = 1.0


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
    extras: dict[str, object] = field(default_factory=dict, compare=False)

    @property
    def n_joints(self) -> int:
        """Number of movable joints in the DH table (0 for URDF input)."""
        return len(self.joints)
