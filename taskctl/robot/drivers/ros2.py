"""The `ros2` driver: a ros2_control arm over rmw_zenoh, with no ROS install on taskctl's side.

taskctl joins the arm's ROS 2 graph as the node `/taskctl` through the arm's `rmw_zenohd`
router (taskctl.link.ros2), subscribes to sensor_msgs/msg/JointState on `joint_states`
(default /joint_states) and publishes std_msgs/msg/Float64MultiArray on `command_topic`
(default /forward_velocity_controller/commands, the input of ros2_control's
forward_command_controller): joint velocities [rad/s or m/s] (interface velocity) or positions
[rad or m] (interface position), in the robot file's joint order, which must be the order of
the controller's `joints` parameter.

Settings, each from (highest first) `--driver-option KEY=VALUE` (the `taskctl robot` ROS 2
flags set these), the TOML `[ros2]` table, the defaults: joint_names, joint_states,
command_topic, interface, domain_id, distro, router, zenoh_config, node_name, stale_ms,
start_timeout_s.

Start-up (ConfigError, exit 2, on a mismatch; LinkError, exit 3, if the arm cannot be
reached; SIGINT/SIGTERM, the context's stop event, ends every wait at once, publishing
nothing: there is no measured state to hold yet): the router must answer within
start_timeout_s; a publisher of another type (or of another distribution's type hash) on
the state topic, or a subscription of another type on the command topic, is refused; the
first JointState must name exactly the robot's joints (`joint_names`, default the robot
file's), else one line lists both sets.

Safety: a JointState older than `stale_ms` (default 100 ms) is stale: read() keeps returning
the last one with its old stamp (the robot process then publishes no state, which holds the
controller) and every command becomes the stop. stop() publishes zero velocities (velocity) or
the last measured position (position); close() publishes the stop before the session closes.
What the arm does when taskctl vanishes without a stop (power loss, SIGKILL) is the robot
side's business: forward_command_controller keeps its last command (docs/real-robots.md).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from taskctl.errors import ConfigError, LinkError, MessageError, TaskDefinitionError
from taskctl.link.ros2.attachment import MINIMUM_RELEASES, Attachment
from taskctl.link.ros2.cdr import Codec, JointStateMsg
from taskctl.link.ros2.names import (
    DEFAULT_DISTRO,
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    distro,
    topic_name,
    type_hash,
)
from taskctl.link.ros2.node import Ros2Node, Ros2Publisher, Ros2Settings
from taskctl.robot.drivers.driver import (
    DriverContext,
    FloatArray,
    Interface,
    MeasuredState,
    RobotDriver,
)
from taskctl.robot.drivers.options import DriverOptions
from urdf_gen.ros2_section import Ros2Section

logger = logging.getLogger(__name__)

DEFAULT_JOINT_STATES = "/joint_states"
DEFAULT_COMMAND_TOPIC = "/forward_velocity_controller/commands"
DEFAULT_STALE_MS = 100.0
DEFAULT_START_TIMEOUT_S = 10.0
STOP_FLUSH_S = 0.05
"""close(): how long the stop command is given to leave before the session closes [s]."""


class _StateInbox:
    """The latest valid JointState, reordered to the robot's joints; Zenoh's thread writes it."""

    def __init__(
        self, codec: Codec, topic: str, joints: tuple[str, ...], clock: Callable[[], float]
    ) -> None:
        self.codec = codec
        self.topic = topic
        self.joints = joints
        self.clock = clock
        self.lock = threading.Lock()
        self.state: MeasuredState | None = None
        self.mismatch: str | None = None
        self.taken = 0
        self.rejected = 0
        self.last_error: str | None = None
        self._names: tuple[str, ...] | None = None
        self._order: list[int] = []

    def on_sample(self, payload: bytes, attachment: Attachment) -> None:
        """Decode one JointState; keep it if valid and naming the robot's joints."""
        try:
            state = self._measured(self.codec.decode_joint_state(payload, self.topic))
        except MessageError as exc:
            with self.lock:
                self.rejected += 1
                self.last_error = str(exc)
            return
        with self.lock:
            self.state = state
            self.taken += 1

    def _measured(self, msg: JointStateMsg) -> MeasuredState:
        if msg.names != self._names:
            if sorted(msg.names) != sorted(self.joints):
                text = (
                    f"joint names do not match: {self.topic} has {sorted(msg.names)}, "
                    f"the robot file has {sorted(self.joints)}"
                )
                with self.lock:
                    if self.mismatch is None:
                        self.mismatch = text
                raise MessageError("name", text, key=self.topic)
            self._names = msg.names
            self._order = [msg.names.index(j) for j in self.joints]
        if msg.position.size == 0:
            raise MessageError("position", "empty: the arm's positions are needed", key=self.topic)
        order = self._order
        qdot = msg.velocity[order] if msg.velocity.size else np.zeros(len(order))
        effort = msg.effort[order] if msg.effort.size else None
        return MeasuredState(msg.position[order], qdot, effort, float(self.clock()))


class Ros2Driver(RobotDriver):
    """A ros2_control arm through its rmw_zenohd router (see the module docstring)."""

    name: ClassVar[str] = "ros2"

    def __init__(self, context: DriverContext) -> None:
        robot = context.robot
        rf = context.robot_file
        section = rf.ros2 if rf is not None and rf.ros2 is not None else Ros2Section()
        opts = DriverOptions(self.name, context.options)
        interface = opts.choice(
            "interface", section.interface or "velocity", ("velocity", "position")
        )
        self.interface: Interface = "position" if interface == "position" else "velocity"
        self.joint_states = topic_name(
            opts.text("joint_states", section.joint_states or DEFAULT_JOINT_STATES),
            "joint_states",
        )
        self.command_topic = topic_name(
            opts.text("command_topic", section.command_topic or DEFAULT_COMMAND_TOPIC),
            "command_topic",
        )
        domain = opts.number("domain_id", float(section.domain_id or 0))
        if domain != int(domain) or domain > 232:
            raise ConfigError(
                f"driver 'ros2': option 'domain_id': expected an integer in [0, 232], "
                f"got {domain:g}"
            )
        self.distro = distro(opts.text("distro", section.distro or DEFAULT_DISTRO))
        router_text = opts.text("router", ",".join(section.router or ()))
        config_text = opts.text("zenoh_config", section.zenoh_config or "")
        node = opts.text("node_name", section.node_name or "taskctl")
        stale_ms = opts.number("stale_ms", section.stale_ms or DEFAULT_STALE_MS, positive=True)
        start_timeout = opts.number("start_timeout_s", DEFAULT_START_TIMEOUT_S, positive=True)
        names_text = opts.text("joint_names", ",".join(section.joint_names or ()))
        opts.finish()
        joints = tuple(n.strip() for n in names_text.split(",") if n.strip()) or tuple(
            robot.joint_names
        )
        if len(joints) != robot.nq or len(set(joints)) != len(joints):
            raise ConfigError(
                f"driver 'ros2': joint_names must be {robot.nq} distinct names (the robot's "
                f"joints in order), got {list(joints)}"
            )
        self.joints = joints
        self.robot = robot
        self.stale_s = stale_ms / 1000.0
        self.max_state_age_s = self.stale_s
        self._clock = context.clock
        self._period = 1.0 / context.rate_hz
        self.settings = Ros2Settings(
            router=tuple(e.strip() for e in router_text.split(",") if e.strip()),
            domain_id=int(domain),
            distro=self.distro.name,
            node_name=node,
            config_file=Path(config_text) if config_text else None,
        ).validate()
        self.codec = Codec(self.distro)
        self._commanded: FloatArray | None = None
        self._stops = 0
        self._closed = False
        self._inbox = _StateInbox(self.codec, self.joint_states, self.joints, self._clock)
        self._stop = context.stop
        self._node = Ros2Node.open(self.settings, wait_s=start_timeout, stop=self._stop)
        try:
            self._counts = self._node.subscribe(
                self.joint_states, JOINT_STATE, self._inbox.on_sample
            )
            self._publisher: Ros2Publisher = self._node.publisher(
                self.command_topic, FLOAT64_MULTI_ARRAY
            )
            self._state = self._first_state(start_timeout)
        except BaseException:
            self._node.close()
            raise

    def _first_state(self, timeout_s: float) -> MeasuredState:
        deadline = time.monotonic() + timeout_s
        next_graph = 0.0
        while True:
            with self._inbox.lock:
                state, mismatch = self._inbox.state, self._inbox.mismatch
            if mismatch is not None:
                raise ConfigError(f"driver 'ros2': {mismatch}")
            if state is not None:
                break
            if self._counts.legacy_attachment:
                raise ConfigError(
                    f"driver 'ros2': {self.joint_states} carries the attachment layout of "
                    f"rmw_zenoh before {MINIMUM_RELEASES}, which cannot read taskctl's "
                    "commands either: update rmw_zenoh on the robot"
                )
            if self._stop.is_set():
                raise LinkError(
                    f"driver 'ros2': stopped while waiting for the first JointState on "
                    f"{self.joint_states}"
                )
            now = time.monotonic()
            if now >= next_graph:
                self._check_graph()
                next_graph = now + 0.5
            if now >= deadline:
                counts = self._counts
                dropped = counts.no_attachment + counts.bad_attachment
                with self._inbox.lock:
                    rejected, error = self._inbox.rejected, self._inbox.last_error
                why = (
                    f"; {dropped} samples dropped for a missing or bad attachment"
                    if dropped
                    else f"; {rejected} rejected, the last: {error}"
                    if rejected
                    else "; is the joint_state_broadcaster active?"
                )
                raise LinkError(
                    f"driver 'ros2': no valid sensor_msgs/msg/JointState on "
                    f"{self.joint_states} within {timeout_s:g} s (domain "
                    f"{self.settings.domain_id}, distro {self.distro.name}){why}"
                )
            self._stop.wait(0.01)
        self._check_graph()
        if any(
            e.kind == "MS" and e.topic == self.command_topic for e in self._node.endpoints(0.5)
        ):
            # the controller subscribes: wait (bounded) for Zenoh's route to it, so the first
            # command is not lost
            while not self._publisher.matched and time.monotonic() < deadline:
                if self._stop.wait(0.01):
                    raise LinkError("driver 'ros2': stopped while waiting for the command route")
        else:
            logger.warning(
                "no subscription on %s yet: is the forward command controller loaded?",
                self.command_topic,
            )
        logger.info(
            "ros2 driver: %s in, %s out (%s), %d joints, distro %s, domain %d",
            self.joint_states,
            self.command_topic,
            self.interface,
            len(self.joints),
            self.distro.name,
            self.settings.domain_id,
        )
        return state

    def _check_graph(self) -> None:
        """Refuse another type, or another distribution's type hash, on either topic."""
        wanted = {
            (self.joint_states, "MP"): JOINT_STATE,
            (self.command_topic, "MS"): FLOAT64_MULTI_ARRAY,
        }
        for e in self._node.endpoints(0.3):
            ros_type = wanted.get((e.topic, e.kind))
            if ros_type is None:
                continue
            side = "published" if e.kind == "MP" else "subscribed"
            if e.ros_type != ros_type:
                raise ConfigError(
                    f"driver 'ros2': {e.topic} is {side} as {e.ros_type} by {e.node}; "
                    f"expected {ros_type}"
                )
            expected = type_hash(ros_type, self.distro)
            if e.type_hash != expected:
                raise ConfigError(
                    f"driver 'ros2': {e.topic} ({side} by {e.node}) carries type hash "
                    f"{e.type_hash}, distro {self.distro.name} expects {expected}; "
                    "set the robot's ROS 2 distribution (--distro)"
                )

    # --- RobotDriver ----------------------------------------------------------------------------

    def _fresh(self) -> tuple[MeasuredState, bool]:
        with self._inbox.lock:
            state = self._inbox.state
        if state is not None:
            self._state = state
        return self._state, float(self._clock()) - self._state.stamp <= self.stale_s

    def read(self) -> MeasuredState:
        """The latest JointState in the robot's joint order; stamp: when it arrived [s]."""
        state, _ = self._fresh()
        effort = None if state.effort is None else state.effort.copy()
        return MeasuredState(state.q.copy(), state.qdot.copy(), effort, state.stamp)

    def _check(self, what: str, x: FloatArray) -> FloatArray:
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.joints),) or not np.all(np.isfinite(x)):
            raise TaskDefinitionError(
                f"{what} must be {len(self.joints)} finite numbers, got {x.tolist()}"
            )
        return x

    def _send(self, values: FloatArray) -> None:
        self._publisher.put(self.codec.encode_multi_array(values))

    def command_velocity(self, qdot: FloatArray) -> None:
        """Velocity interface: publish q̇; position interface: the last target + q̇·period.

        (`taskctl robot` sends a position driver its own integrated target,
        taskctl.robot.setpoint, through command_position.)
        """
        qdot = self._check("qdot", qdot)
        state, fresh = self._fresh()
        if not fresh:
            self.stop()
        elif self.interface == "velocity":
            self._send(qdot)
        else:
            base = state.q if self._commanded is None else self._commanded
            self._commanded = base + qdot * self._period
            self._send(self._commanded)

    def command_position(self, q: FloatArray) -> None:
        """Position interface: publish q; velocity interface: q̇ toward q, within the limit."""
        q = self._check("q", q)
        state, fresh = self._fresh()
        if not fresh:
            self.stop()
        elif self.interface == "position":
            self._commanded = q.copy()
            self._send(q)
        else:
            limit = self.robot.velocity_limit
            self._send(np.clip((q - state.q) / self._period, -limit, limit))

    def stop(self) -> None:
        """Zero velocities (velocity) or the last measured position (position)."""
        state, _ = self._fresh()
        self._stops += 1
        self._commanded = None
        if self.interface == "velocity":
            self._send(np.zeros(len(self.joints)))
        else:
            self._send(state.q)

    def step(self, dt: float) -> None:
        """Hardware: time passes by itself; only dt is checked."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise TaskDefinitionError(f"dt must be a positive number of seconds, got {dt}")

    def health(self) -> dict[str, Any]:
        """State age and freshness, states taken/rejected/dropped, commands sent, the peer."""
        state, fresh = self._fresh()
        with self._inbox.lock:
            taken, rejected = self._inbox.taken, self._inbox.rejected
            error = self._inbox.last_error
        dropped = self._counts.no_attachment + self._counts.bad_attachment
        return {
            "joint_states": self.joint_states,
            "command_topic": self.command_topic,
            "state_age_s": round(float(self._clock()) - state.stamp, 6),
            "stale": not fresh,
            "states_taken": taken,
            "states_rejected": rejected,
            "states_dropped_no_attachment": dropped,
            "last_state_error": error,
            "commands_sent": self._publisher.sent,
            "stops_sent": self._stops,
            "command_subscribed": self._publisher.matched,
        }

    def close(self) -> None:
        """Publish the stop, give it STOP_FLUSH_S to leave, close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.stop()
            time.sleep(STOP_FLUSH_S)
        finally:
            self._node.close()

    def __repr__(self) -> str:
        return (
            f"Ros2Driver(joint_states={self.joint_states!r}, command_topic="
            f"{self.command_topic!r}, interface={self.interface!r}, distro={self.distro.name!r})"
        )
