"""RobotModel: a Pinocchio model of one serial chain, built from URDF text or a robot file."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.errors import ModelError
from urdf_gen.emit import emit_urdf
from urdf_gen.loader import load_robot_file
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]

DEFAULT_VELOCITY_LIMIT = 2.0
"""Joint speed cap [rad/s or m/s] where neither the robot file nor the URDF gives one."""


@dataclass(frozen=True)
class RobotModel:
    """A Pinocchio model with its end-effector frame, limits and initial configuration.

    All vectors have length nq (= nv: only revolute and prismatic joints are accepted).
    lower/upper are position limits [rad or m]; velocity_limit is max |q̇| [rad/s or m/s].
    revolute[i] is True for a revolute joint.
    """

    name: str
    urdf: str
    model: pin.Model
    end_effector_frame: str
    end_effector_id: int
    joint_names: tuple[str, ...]
    revolute: NDArray[np.bool_]
    lower: FloatArray
    upper: FloatArray
    velocity_limit: FloatArray
    initial_q: FloatArray
    rest_q: FloatArray

    @property
    def nq(self) -> int:
        """Number of joint coordinates."""
        return int(self.model.nq)

    def frame_id(self, frame: str) -> int:
        """Return the Pinocchio id of `frame`, or raise ModelError listing the frames."""
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ModelError(f"frame {frame!r} is not in the model; frames: {names}")
        return int(self.model.getFrameId(frame))

    @classmethod
    def from_urdf(
        cls,
        urdf: str,
        *,
        end_effector_frame: str,
        name: str | None = None,
        initial_q: FloatArray | None = None,
        rest_q: FloatArray | None = None,
        velocity_limit: FloatArray | None = None,
        source: str = "<urdf>",
    ) -> RobotModel:
        """Build from URDF text; `source` names the file in error messages."""
        try:
            model = pin.buildModelFromXML(urdf)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"{source}: cannot build a Pinocchio model: {exc}") from exc
        joint_names: list[str] = []
        revolute: list[bool] = []
        for joint in list(model.joints)[1:]:
            kind = joint.shortname()
            jname = model.names[joint.id]
            if joint.nq != 1 or joint.nv != 1:
                raise ModelError(
                    f"{source}: joint {jname!r} ({kind}) is not supported; "
                    "expected revolute or prismatic joints with limits (no continuous, "
                    "floating or planar joints)"
                )
            joint_names.append(jname)
            revolute.append(kind.removeprefix("JointModel").startswith("R"))
        if model.nq == 0:
            raise ModelError(f"{source}: the model has no movable joint")
        if not model.existFrame(end_effector_frame):
            names = [f.name for f in model.frames]
            raise ModelError(
                f"{source}: end-effector frame {end_effector_frame!r} is not in the model; "
                f"frames: {names}"
            )
        lower = np.array(model.lowerPositionLimit, dtype=float)
        upper = np.array(model.upperPositionLimit, dtype=float)
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ModelError(f"{source}: every joint needs finite position limits")
        if velocity_limit is None:
            vel = np.array(model.velocityLimit, dtype=float)
            vel = np.where(np.isfinite(vel) & (vel > 0.0), vel, DEFAULT_VELOCITY_LIMIT)
        else:
            vel = np.asarray(velocity_limit, dtype=float)
        q0 = np.clip(np.zeros(model.nq), lower, upper) if initial_q is None else initial_q
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (model.nq,):
            raise ModelError(f"{source}: initial q has {q0.size} values, expected {model.nq}")
        rest = q0.copy() if rest_q is None else np.asarray(rest_q, dtype=float)
        return cls(
            name=name or model.name,
            urdf=urdf,
            model=model,
            end_effector_frame=end_effector_frame,
            end_effector_id=int(model.getFrameId(end_effector_frame)),
            joint_names=tuple(joint_names),
            revolute=np.array(revolute, dtype=bool),
            lower=lower,
            upper=upper,
            velocity_limit=vel,
            initial_q=q0,
            rest_q=rest,
        )

    @classmethod
    def from_robot_file(cls, rf: RobotFile) -> RobotModel:
        """Build from a parsed urdf_gen RobotFile (DH table or URDF input)."""
        if rf.urdf is not None:
            try:
                text = Path(rf.urdf).read_text(encoding="utf-8")
            except OSError as exc:
                raise ModelError(f"{rf.path}: cannot read URDF {rf.urdf}: {exc}") from exc
            source = str(rf.urdf)
            initial = None if rf.initial_q is None else np.array(rf.initial_q, dtype=float)
            vel = None
        else:
            text = emit_urdf(rf)
            source = str(rf.path)
            initial = np.array([j.initial_position for j in rf.joints], dtype=float)
            defaults = [
                DEFAULT_VELOCITY_LIMIT if j.velocity_limit is None else j.velocity_limit
                for j in rf.joints
            ]
            vel = np.array(defaults, dtype=float)
        rest = None if rf.rest_q is None else np.array(rf.rest_q, dtype=float)
        return cls.from_urdf(
            text,
            end_effector_frame=rf.end_effector_frame,
            name=rf.name,
            initial_q=initial,
            rest_q=rest,
            velocity_limit=vel,
            source=source,
        )


def load_robot(path: str | Path) -> tuple[RobotModel, RobotFile]:
    """Parse a robot file and build its model; returns (model, RobotFile)."""
    robot_file = load_robot_file(path)
    return RobotModel.from_robot_file(robot_file), robot_file


TWO_PI = 2.0 * math.pi


def joint_window(robot: RobotModel) -> tuple[FloatArray, FloatArray]:
    """The range each joint of the simulated robot actually takes: [lo, hi] [rad or m].

    A revolute joint spanning more than one turn is wrapped into a 2π-wide window
    (see SimulatedRobot); every other joint keeps its limits.
    """
    lower = np.array(robot.lower, dtype=float)
    upper = np.array(robot.upper, dtype=float)
    wrapped = np.asarray(robot.revolute, dtype=bool) & (upper - lower > TWO_PI + 1e-9)
    center = np.clip(0.0, lower + math.pi, upper - math.pi)
    lo = np.where(wrapped, center - math.pi, lower)
    hi = np.where(wrapped, center + math.pi, upper)
    return lo, hi
