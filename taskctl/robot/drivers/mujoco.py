"""The `mujoco` driver: the robot's URDF as a MuJoCo model, driven by joint servos.

The model is the URDF taskctl builds (the robot file's inertials or their estimate, see
urdf_gen.inertia), loaded with MjSpec (fixed frames kept, visuals and collision geometry
dropped: the arm has no contacts), gravity on, implicit-fast integration at `timestep`
(≤ 1 ms). Each joint has a servo like a real arm's, built from MuJoCo actuators so that it
runs inside mj_step at every physics step (robot file joint order)::

    velocity mode:  q_ref' = q̇_cmd  (an integrator actuator state, kept within the limits,
                    and within τ_max/kp of q once per step() call)
                    τ = kp·(q_ref − q) + kd·(q̇_cmd − q̇)        (ros2_control velocity, UR speedj)
    position mode:  τ = kp·(q_cmd − q) − kd·q̇                    (ros2_control position)
    stopping:       τ = −kd·q̇ until every |q̇| < STOPPED_SPEED, then position mode at q
    τ_joint = clip(τ + g(q), ±τ_max)        (gravity compensation through the actuators)

kp = M_ii·ω², kd = 2ζ·M_ii·ω with M the joint-space inertia (armature included) at the
initial configuration, ω = `bandwidth`, ζ = `damping_ratio`, unless `kp`/`kd` are given.
τ_max defaults to the URDF's <limit effort>.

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
    dynamics: ClassVar[bool] = True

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
        self._lower = np.array(robot.lower, dtype=float)
        self._upper = np.array(robot.upper, dtype=float)
        self._bind_views()
        self._qpos[:] = robot.initial_q
        mujoco.mj_forward(self.model, self.data)

        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        inertia = np.diag(M)[: self.model.nv][self._dofs]
        self.kp = inertia * bandwidth**2 if kp_given is None else kp_given
        self.kd = 2.0 * ratio * inertia * bandwidth if kd_given is None else kd_given
        self._wind = self.torque_limit / self.kp  # the largest useful |q_ref − q|
        self._saturation_level = self.torque_limit * (1.0 - 1e-9)
        for i in range(nq):
            self.model.actuator_gainprm[2 * i, 0] = self.kp[i]
            self.model.actuator_biasprm[2 * i, :3] = [0.0, -self.kp[i], -self.kd[i]]
            self.model.actuator_gainprm[2 * i + 1, 0] = self.kd[i]

        self._mode: Interface | Literal["stopping"] = self.interface
        self._q_ref[:] = self._qpos
        self._v_ref = np.zeros(nq)
        self._pending = 0.0
        self._steps = 0
        self._window_steps = 0
        self._saturated = np.zeros(nq, dtype=bool)
        self._saturated_steps = np.zeros(nq, dtype=int)
        self._max_error_q = np.zeros(nq)
        self._max_error_qdot = np.zeros(nq)

    def _bind_views(self) -> None:
        """Views into MjData in the robot file's joint order (a serial chain: contiguous)."""
        m, d, names = self.model, self.data, self.robot.joint_names
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        qadr = [int(m.jnt_qposadr[i]) for i in ids]
        dadr = [int(m.jnt_dofadr[i]) for i in ids]
        n = len(names)
        if qadr != list(range(qadr[0], qadr[0] + n)) or dadr != list(range(dadr[0], dadr[0] + n)):
            raise ModelError(
                f"robot {self.robot.name!r}: MuJoCo orders the joints unlike the robot file"
            )
        q, v = slice(qadr[0], qadr[0] + n), slice(dadr[0], dadr[0] + n)
        self._dofs = v
        self._qpos = d.qpos[q]  # views: they see every mj_step
        self._qvel = d.qvel[v]
        self._effort = d.qfrc_actuator[v]
        self._q_ref = d.act[0:n]  # the servos' integrator states (actuators 0, 2, 4, ...)
        self._ctrl_servo = d.ctrl[0::2]
        self._ctrl_feed = d.ctrl[1::2]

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
            servo = spec.add_actuator(name=f"{name}_servo", target=name)
            servo.trntype = mujoco.mjtTrn.mjTRN_JOINT
            servo.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR  # act = q_ref, ctrl = q̇_cmd
            servo.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            servo.biastype = mujoco.mjtBias.mjBIAS_AFFINE  # gains are set after compiling
            servo.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
            servo.actrange = [float(self.robot.lower[i]), float(self.robot.upper[i])]
            servo.actearly = True
            servo.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE  # the joint clamps the sum
            feed = spec.add_actuator(name=f"{name}_feedforward", target=name)
            feed.trntype = mujoco.mjtTrn.mjTRN_JOINT  # kd·q̇_cmd
            feed.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
        try:
            model = spec.compile()
        except ValueError as exc:
            cause = " ".join(str(exc).split()).removeprefix("Error: ")
            raise ModelError(
                f"robot {self.robot.name!r}: MuJoCo cannot compile its model: {cause} "
                "(every moving link needs mass and inertia)"
            ) from exc
        return model, mujoco.MjData(model)

    def _check(self, what: str, x: FloatArray) -> FloatArray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.robot.nq,) or not np.all(np.isfinite(x)):
            raise TaskDefinitionError(
                f"{what} must be {self.robot.nq} finite numbers, got {x.tolist()}"
            )
        return x

    def read(self) -> MeasuredState:
        """Measured q [rad or m], q̇ [rad/s or m/s] and joint actuator effort [N·m or N]."""
        return MeasuredState(
            self._qpos.copy(), self._qvel.copy(), self._effort.copy(), self._clock()
        )

    def _set_reference(self, q_ref: FloatArray, v_ref: FloatArray) -> None:
        np.clip(q_ref, self._lower, self._upper, out=self._q_ref)
        self._v_ref = v_ref
        self._ctrl_servo[:] = v_ref
        self._ctrl_feed[:] = v_ref

    def command_velocity(self, qdot: FloatArray) -> None:
        """Servo the velocity q̇ [rad/s or m/s] (the reference position integrates it)."""
        qdot = self._check("qdot", qdot).copy()
        q_ref = self._qpos if self._mode != "velocity" else self._q_ref
        self._mode = "velocity"
        self._set_reference(q_ref, qdot)

    def command_position(self, q: FloatArray) -> None:
        """Servo to q [rad or m], with zero velocity reference."""
        q = self._check("q", q)
        self._mode = "position"
        self._set_reference(q, np.zeros(self.robot.nq))

    def stop(self) -> None:
        """Brake (damping only, no spring back), then hold the position where the arm rests."""
        if self._mode != "stopping":
            self._mode = "stopping"
            self._set_reference(self._qpos, np.zeros(self.robot.nq))

    def step(self, dt: float) -> None:
        """Advance the physics by dt [s] in steps of `timestep` (the remainder carries over)."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")
        self._pending += dt
        n = int(self._pending / self.timestep + 1e-9)
        self._pending -= n * self.timestep
        if n == 0:
            return
        m, d = self.model, self.data
        q_ref, qpos, qvel = self._q_ref, self._qpos, self._qvel
        if self._mode == "velocity":  # anti-windup: q_ref no further than τ_max/kp from q
            np.clip(q_ref, qpos - self._wind, qpos + self._wind, out=q_ref)
        left = n
        while self._mode == "stopping" and left > 0:  # q_ref follows q: only damping brakes
            q_ref[:] = qpos
            mujoco.mj_step(m, d)
            left -= 1
            if float(np.max(np.abs(qvel))) < STOPPED_SPEED:
                self._mode = "position"
                q_ref[:] = qpos
        if left > 0:
            mujoco.mj_step(m, d, left)
        self._saturated = np.abs(self._effort) >= self._saturation_level
        self._saturated_steps += self._saturated
        np.maximum(self._max_error_q, np.abs(q_ref - qpos), out=self._max_error_q)
        np.maximum(self._max_error_qdot, np.abs(self._v_ref - qvel), out=self._max_error_qdot)
        self._steps += n
        self._window_steps += 1

    def health(self) -> dict[str, Any]:
        """Report torque saturation and tracking error since the previous call.

        saturated: joints at their torque limit after the last step() call; saturation: the
        share of step() calls after which each joint was at its limit; tracking_error_q and
        tracking_error_qdot: the largest |reference − measured| per joint [rad, rad/s];
        sim_time [s]; physics_steps (total).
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
            "physics_steps": self._steps,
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
