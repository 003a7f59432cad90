"""The `mujoco` driver: the robot's URDF as a MuJoCo model, driven by joint servos.

The model is the URDF taskctl builds (the robot file's inertials or their estimate, see
urdf_gen.inertia), loaded with MjSpec (fixed frames kept, visuals and collision geometry
dropped: the arm has no contacts), gravity on, one torque motor per joint, implicit-fast
integration at `timestep` (≤ 1 ms). Each physics step runs a joint servo like a real
arm's, in the robot file's joint order::

    velocity mode:  q_ref ← q_ref + q̇_cmd·h  (kept within the limits and within τ_max/kp of q)
                    τ = kp·(q_ref − q) + kd·(q̇_cmd − q̇)        (ros2_control velocity, UR speedj)
    position mode:  τ = kp·(q_cmd − q) − kd·q̇                    (ros2_control position)
    stopping:       τ = −kd·q̇ until every |q̇| < STOPPED_SPEED, then position mode at q
    τ_motor = clip(τ + g(q), ±τ_max)                              (gravity compensation on)

kp = M_ii·ω², kd = 2ζ·M_ii·ω with M the joint-space inertia (armature included) at the
initial configuration, ω = `bandwidth`, ζ = `damping_ratio`, unless `kp`/`kd` are given.
τ_max defaults to the URDF's <limit effort>. stop() holds the measured position.

Options (``--driver-option KEY=VALUE``; a vector option takes one number or one per joint):
interface (velocity|position), timestep [s], gravity (on|off), gravity_compensation
(on|off), bandwidth [rad/s], damping_ratio, kp [N·m/rad], kd [N·m·s/rad], torque_limit
[N·m], damping [N·m·s/rad], friction [N·m], armature [kg·m²].
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Any, ClassVar, Literal

import mujoco
import numpy as np

from taskctl.errors import ConfigError, ModelError, TaskDefinitionError
from taskctl.robot.drivers.driver import (
    DriverContext,
    FloatArray,
    Interface,
    MeasuredState,
    RobotDriver,
)
from taskctl.robot.drivers.options import DriverOptions

MAX_TIMESTEP = 1e-3
"""The coarsest physics step [s] accepted."""
DEFAULT_BANDWIDTH = 50.0
"""Servo bandwidth ω [rad/s] (8 Hz, an industrial arm's joint position loop)."""
DEFAULT_DAMPING_RATIO = 1.0
DEFAULT_DAMPING = 1.0
"""Viscous joint damping [N·m·s/rad] (gearbox losses)."""
DEFAULT_FRICTION = 0.2
"""Coulomb joint friction [N·m] (MuJoCo frictionloss)."""
DEFAULT_ARMATURE = 0.1
"""Reflected rotor inertia [kg·m²] per joint (a 1e-5 kg·m² rotor behind a 100:1 gear)."""
STOPPED_SPEED = 0.005
"""|q̇| [rad/s or m/s] under which a stopping arm is taken as still and held in position."""
GRAVITY = 9.81
"""Gravity [m/s²] along −z of the URDF root."""


def strip_geometry(urdf: str) -> str:
    """The URDF without <visual> and <collision> elements (kinematics and inertials only)."""
    root = ET.fromstring(urdf)
    for link in root.iter("link"):
        for child in [c for c in link if c.tag in ("visual", "collision")]:
            link.remove(child)
    return ET.tostring(root, encoding="unicode")


class MujocoDriver(RobotDriver):
    """A MuJoCo arm behind joint servos; health reports torque saturation and tracking error."""

    name: ClassVar[str] = "mujoco"

    def __init__(self, context: DriverContext) -> None:
        robot = context.robot
        self.robot = robot
        self._clock = context.clock
        nq = robot.nq
        opts = DriverOptions(self.name, context.options)
        interface = opts.choice("interface", "velocity", ("velocity", "position"))
        self.interface: Interface = "position" if interface == "position" else "velocity"
        self.timestep = opts.number("timestep", MAX_TIMESTEP, positive=True)
        if self.timestep > MAX_TIMESTEP:
            raise ConfigError(
                f"driver 'mujoco': option 'timestep': expected at most {MAX_TIMESTEP:g} s, "
                f"got {self.timestep:g}"
            )
        gravity = opts.flag("gravity", True)
        self.gravity_compensation = opts.flag("gravity_compensation", True)
        bandwidth = opts.number("bandwidth", DEFAULT_BANDWIDTH, positive=True)
        ratio = opts.number("damping_ratio", DEFAULT_DAMPING_RATIO, positive=True)
        effort = np.array(robot.model.effortLimit, dtype=float)
        effort = np.where(np.isfinite(effort) & (effort > 0.0), effort, 100.0)
        self.torque_limit = opts.vector("torque_limit", effort, positive=True)
        damping = opts.vector("damping", np.full(nq, DEFAULT_DAMPING))
        friction = opts.vector("friction", np.full(nq, DEFAULT_FRICTION))
        armature = opts.vector("armature", np.full(nq, DEFAULT_ARMATURE))
        kp_given = opts.optional_vector("kp", nq, positive=True)
        kd_given = opts.optional_vector("kd", nq)
        opts.finish()

        self.model, self.data = self._build(gravity, damping, friction, armature)
        ids = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names
        ]
        self._qadr = np.array([self.model.jnt_qposadr[i] for i in ids], dtype=int)
        self._dadr = np.array([self.model.jnt_dofadr[i] for i in ids], dtype=int)
        self._lower = np.array(robot.lower, dtype=float)
        self._upper = np.array(robot.upper, dtype=float)
        self.data.qpos[self._qadr] = robot.initial_q
        mujoco.mj_forward(self.model, self.data)

        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        inertia = np.diag(M)[self._dadr]
        self.kp = inertia * bandwidth**2 if kp_given is None else kp_given
        self.kd = 2.0 * ratio * inertia * bandwidth if kd_given is None else kd_given
        self._wind = self.torque_limit / self.kp  # the largest useful |q_ref − q|

        self._mode: Interface | Literal["stopping"] = self.interface
        self._q_ref = self._q().copy()
        self._v_ref = np.zeros(nq)
        self._pending = 0.0
        self._steps = 0
        self._window_steps = 0
        self._saturated = np.zeros(nq, dtype=bool)
        self._saturated_steps = np.zeros(nq, dtype=int)
        self._max_error_q = np.zeros(nq)
        self._max_error_qdot = np.zeros(nq)

    def _build(
        self, gravity: bool, damping: FloatArray, friction: FloatArray, armature: FloatArray
    ) -> tuple[Any, Any]:
        try:
            spec = mujoco.MjSpec.from_string(strip_geometry(self.robot.urdf))
        except (ValueError, ET.ParseError) as exc:
            raise ModelError(
                f"robot {self.robot.name!r}: MuJoCo cannot read its URDF: {exc}"
            ) from exc
        spec.compiler.fusestatic = False  # keep the tool and DH frames as bodies
        spec.option.timestep = self.timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.gravity = [0.0, 0.0, -GRAVITY if gravity else 0.0]
        joints = {j.name: j for j in spec.joints}
        gravcomp = 1.0 if self.gravity_compensation else 0.0
        for body in spec.bodies:
            body.gravcomp = gravcomp
        for i, name in enumerate(self.robot.joint_names):
            joint = joints[name]
            joint.damping = [float(damping[i]), 0.0, 0.0]  # linear term only
            joint.frictionloss = float(friction[i])
            joint.armature = float(armature[i])
            joint.actgravcomp = self.gravity_compensation
            joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.actfrcrange = [-float(self.torque_limit[i]), float(self.torque_limit[i])]
            motor = spec.add_actuator(name=f"{name}_motor", target=name)
            motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
            motor.set_to_motor()
            motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            motor.ctrlrange = [-float(self.torque_limit[i]), float(self.torque_limit[i])]
        try:
            model = spec.compile()
        except ValueError as exc:
            cause = " ".join(str(exc).split()).removeprefix("Error: ")
            raise ModelError(
                f"robot {self.robot.name!r}: MuJoCo cannot compile its model: {cause} "
                "(every moving link needs mass and inertia)"
            ) from exc
        return model, mujoco.MjData(model)

    def _q(self) -> FloatArray:
        return np.asarray(self.data.qpos[self._qadr], dtype=float)

    def _check(self, what: str, x: FloatArray) -> FloatArray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.robot.nq,) or not np.all(np.isfinite(x)):
            raise TaskDefinitionError(
                f"{what} must be {self.robot.nq} finite numbers, got {x.tolist()}"
            )
        return x

    def read(self) -> MeasuredState:
        """Measured q [rad or m], q̇ [rad/s or m/s] and motor effort [N·m or N]."""
        d = self.data
        return MeasuredState(
            self._q().copy(),
            np.array(d.qvel[self._dadr], dtype=float),
            np.array(d.qfrc_actuator[self._dadr], dtype=float),
            self._clock(),
        )

    def command_velocity(self, qdot: FloatArray) -> None:
        """Servo the velocity q̇ [rad/s or m/s] (the reference position integrates it)."""
        qdot = self._check("qdot", qdot)
        if self._mode != "velocity":
            self._q_ref = self._q().copy()
        self._mode = "velocity"
        self._v_ref = qdot.copy()

    def command_position(self, q: FloatArray) -> None:
        """Servo to q [rad or m], with zero velocity reference."""
        q = self._check("q", q)
        self._mode = "position"
        self._q_ref = np.clip(q, self._lower, self._upper)
        self._v_ref = np.zeros(self.robot.nq)

    def stop(self) -> None:
        """Brake (damping only, no spring back), then hold the position where the arm rests."""
        if self._mode != "stopping":
            self._mode = "stopping"
            self._v_ref = np.zeros(self.robot.nq)

    def step(self, dt: float) -> None:
        """Advance the physics by dt [s] in steps of `timestep` (the remainder carries over)."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
        self._pending += dt
        n = int(self._pending / self.timestep + 1e-9)
        self._pending -= n * self.timestep
        m, d = self.model, self.data
        h = self.timestep
        qadr, dadr = self._qadr, self._dadr
        for _ in range(n):
            q = d.qpos[qadr]
            v = d.qvel[dadr]
            if self._mode == "velocity":
                ref = np.clip(self._q_ref + self._v_ref * h, self._lower, self._upper)
                self._q_ref = np.clip(ref, q - self._wind, q + self._wind)
            elif self._mode == "stopping":
                self._q_ref = q.copy()
                if float(np.max(np.abs(v))) < STOPPED_SPEED:
                    self._mode = "position"
            error = self._q_ref - q
            rate_error = self._v_ref - v
            tau = self.kp * error + self.kd * rate_error
            total = tau + d.qfrc_gravcomp[dadr] if self.gravity_compensation else tau
            saturated = np.abs(total) >= self.torque_limit
            d.ctrl[:] = np.clip(tau, -self.torque_limit, self.torque_limit)
            mujoco.mj_step(m, d)
            self._saturated = saturated
            self._saturated_steps += saturated
            np.maximum(self._max_error_q, np.abs(error), out=self._max_error_q)
            np.maximum(self._max_error_qdot, np.abs(rate_error), out=self._max_error_qdot)
        self._steps += n
        self._window_steps += n

    def health(self) -> dict[str, Any]:
        """Report torque saturation and tracking error since the previous call.

        saturated: joints at their torque limit in the last step; saturation: share of
        physics steps each joint spent at its limit; tracking_error_q / _qdot: the largest
        |reference − measured| per joint [rad, rad/s]; sim_time [s]; steps (total).
        """
        window = max(self._window_steps, 1)
        report = {
            "driver": self.name,
            "mode": self._mode,
            "saturated": [self.robot.joint_names[i] for i in np.flatnonzero(self._saturated)],
            "saturation": (self._saturated_steps / window).round(4).tolist(),
            "tracking_error_q": self._max_error_q.round(6).tolist(),
            "tracking_error_qdot": self._max_error_qdot.round(6).tolist(),
            "sim_time": float(self.data.time),
            "steps": self._steps,
        }
        self._window_steps = 0
        self._saturated_steps[:] = 0
        self._max_error_q[:] = 0.0
        self._max_error_qdot[:] = 0.0
        return report

    def __repr__(self) -> str:
        return (
            f"MujocoDriver(robot={self.robot.name!r}, interface={self.interface!r}, "
            f"timestep={self.timestep:g})"
        )
