"""`taskctl serve`: the controller daemon. One Zenoh session, one controller per robot.

Each robot ticks at `rate_hz` on the latest joint state (absolute-deadline scheduling on
time.perf_counter, so the rate does not drift), publishes a command every tick and a status at
`status_rate_hz`. Goals, joint states, e-stops and robot health arrive in Zenoh rings (no
Python on Zenoh's receive thread for them: goals go through serve.goal_queue's worker, each tick
reads every e-stop message, the newest state and health); the other subscriber callbacks decode
and keep only the latest value: a flood of messages costs CPU time, never memory. A bad goal is
logged once per key and field, counted and reported in status; the last valid goal stays in
force. So is a goal outside
the robot's safety envelope (serve.envelope: workspace, maximum goal step), and goals over the
per-source rate (a token bucket per goal `source`, plus one for all sources) are dropped and
counted.

E-stop: any put on `taskctl/<robot>/estop` other than a valid release ({"release": true})
latches a hold from the next tick on: zero-velocity commands at the measured q, status state
"estop", until a put of {"release": true}. A malformed put engages it too (fail-safe). A
release clears the goal in force: the robot stays still until a new goal arrives (no motion
restarts by itself).

Holding (zero velocity): with no state received yet nothing is commanded (the robot's watchdog
keeps it still); with a state older than `state_timeout_s`, or when a solver fails, the command
is qdot = 0 at the last measured q. SIGINT/SIGTERM stop at a tick boundary: a zero-velocity
command and a "stopped" status are published, the session is closed, the recording is closed
within its bound (record.recording_process.STOP_BOUND_S: what the recorder is behind on by then
is dropped and counted) and the process exits 0. A second SIGINT forces exit (status 130).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from taskctl.control.controller import Controller, TickResult
from taskctl.link.inboxes import (
    ESTOP_RING_CAPACITY,
    HEALTH_RING_CAPACITY,
    STATE_RING_CAPACITY,
    EStopLatch,
    HealthInbox,
    StateInbox,
)
from taskctl.link.lease import acquire_lease
from taskctl.link.messages import (
    ENCODER,
    Command,
    FloatArray,
    Goal,
    JointState,
    Status,
    StatusState,
    encode_command,
    encode_status,
)
from taskctl.link.obstacle_messages import obstacles_key
from taskctl.link.schemas import BoxInfo, EnvelopeInfo, Info, SphereInfo, TaskInfo
from taskctl.link.session import Link, Publisher, RobotKeys, estop_key, robot_keys
from taskctl.link.task_messages import tasks_key
from taskctl.model.robot_model import RobotModel
from taskctl.runtime.problems import ProblemLog
from taskctl.runtime.ticker import TickLateness
from taskctl.serve.collision_intake import CollisionIntake
from taskctl.serve.config import ServeConfig
from taskctl.serve.envelope import Envelope, GoalRateLimiter
from taskctl.serve.goal_inbox import GoalInbox
from taskctl.serve.goal_queue import RING_CAPACITY, GoalQueue
from taskctl.serve.in_flight import InFlight
from taskctl.serve.task_inbox import TaskInbox
from taskctl.serve.workspace_bound import FeedForwardBound

logger = logging.getLogger(__name__)

RECENT_PROBLEM_S = 2.0
"""A rejected goal stays in status `error` this long [s]."""


# --- one robot ---------------------------------------------------------------------------------


@dataclass
class _Report:
    state: StatusState = "holding"
    hold_reason: str | None = "no state received yet"
    result: TickResult | None = None
    error: str | None = None


class RobotService:
    """One robot's controller, inboxes, publishers and status, on a shared Link."""

    def __init__(
        self,
        link: Link,
        robot: RobotModel,
        controller: Controller,
        config: ServeConfig,
        tasks_info: list[dict[str, Any]],
        recorder: Any = None,
        wake: threading.Event | None = None,
        lease_kind: str = "serve",
        control_link: Link | None = None,
    ) -> None:
        self.robot = robot
        self.name = robot.name
        self.keys: RobotKeys = robot_keys(robot.name)
        self.controller = controller
        self.config = config
        self.dt = 1.0 / config.rate_hz
        self.recorder = recorder
        self.problems = ProblemLog()
        self.envelope = config.envelope_for(robot.name)
        limiter = None
        if config.goal_rate_hz > 0.0:
            limiter = GoalRateLimiter(
                config.goal_rate_hz,
                config.goal_burst,
                config.goal_total_rate_hz,
                time.perf_counter(),
            )
        self.goals = GoalInbox(self.keys.goal, self.problems, self.envelope, limiter, wake)
        self.feed_forward = FeedForwardBound(robot, self.envelope, self.dt)
        self.lease_id = acquire_lease(link, robot.name, lease_kind)  # LeaseHeld: exit 3
        self.estop_key = estop_key(robot.name)
        self.estop = EStopLatch(self.estop_key, self.problems)
        self.health = HealthInbox(self.keys.health, self.problems)
        self._releases_seen = 0
        self.states = StateInbox(self.keys.state, robot.nq, self.problems)
        self.link = link
        self.command_pub: Publisher = link.publisher(self.keys.command)
        self.status_pub: Publisher = link.publisher(self.keys.status)
        self.tick_count = 0
        # commands not yet in the robot's state (its command_seq echo): planned over
        self.in_flight = InFlight(robot.lower, robot.upper, self.dt, config.state_timeout_s)
        self.commands_sent = 0
        self.ticks_without_command = 0
        self.overruns = 0
        self.lateness = TickLateness()
        self.realtime_priority = 0
        self.status_seq = 0
        self.report = _Report()
        self.robot_alive: bool | None = None
        self.last_q: FloatArray | None = None
        self._status_period = 1.0 / config.status_rate_hz
        self._next_status = time.perf_counter()
        self._window = (time.perf_counter(), 0)
        self._rate_hz: float | None = None
        self._tick_failure_logged = False
        self._start = time.perf_counter()
        self._recorded_goal: Goal | None = None
        self._solver_recorded = False
        self._last_state: StatusState | None = None
        self.qp: str | None = controller.qp_name if controller.solver_name == "hqp" else None
        """The strict-priority QP backend in use (None for weighted and pinv)."""
        self._info = ENCODER.encode(
            Info(
                robot=robot.name,
                urdf=robot.urdf,
                joint_names=list(robot.joint_names),
                lower=robot.lower.tolist(),
                upper=robot.upper.tolist(),
                velocity_limit=robot.velocity_limit.tolist(),
                end_effector_frame=robot.end_effector_frame,
                tasks=[TaskInfo(**t) for t in tasks_info],
                solver=config.solver,
                qp=self.qp,
                rate_hz=config.rate_hz,
                envelope=_envelope_info(self.envelope),
                goal_rate_hz=config.goal_rate_hz,
                goal_burst=config.goal_burst,
                goal_total_rate_hz=config.goal_total_rate_hz,
                estop_key=self.estop_key,
            )
        )
        control = control_link or link  # e-stop, health, state: their own session if given
        # e-stop, health and states in rings that each tick reads: no Python (no GIL) on Zenoh's
        # receive thread for them, so an e-stop waits for neither the loop nor the goal worker
        # and takes effect at the next tick (link.inboxes)
        self.estop.attach(control.subscribe_latest(self.estop_key, ESTOP_RING_CAPACITY))
        self.health.attach(control.subscribe_latest(self.keys.health, HEALTH_RING_CAPACITY))
        self.states.attach(control.subscribe_latest(self.keys.state, STATE_RING_CAPACITY))
        ring = link.subscribe_latest(self.keys.goal, RING_CAPACITY)  # no callback: see GoalQueue
        self.goal_queue = GoalQueue(self.goals, ring, robot.name)
        self.collision = CollisionIntake(
            link,
            obstacles_key(robot.name),
            self.problems,
            controller.collision,
            lambda: controller.configuration,  # synced to the latest tick's q when read
        )
        self.task_inbox = TaskInbox(link, tasks_key(robot.name), self.problems, controller)
        link.watch_liveliness(self.keys.alive_robot, self._on_robot_liveliness)
        link.serve(self.keys.info, lambda: self._info)
        link.declare_token(self.keys.alive_controller)

    def _on_robot_liveliness(self, key: str, alive: bool) -> None:
        if alive != self.robot_alive:
            logger.info("robot %s %s", self.name, "appeared" if alive else "vanished")
        self.robot_alive = alive

    def tick(self, now: float) -> None:
        """One control tick on the latest state and goal; publish the command."""
        self.tick_count += 1
        self._tick(now)
        state = self.report.state
        moving = {state, self._last_state} <= {"tracking", "converged"}
        if state != self._last_state and not moving:
            reason = self.report.hold_reason
            text = state if reason is None else f"{state}: {reason}"
            self.event(now, "WARN" if state in ("holding", "estop") else "INFO", text)
        self._last_state = state

    def _tick(self, now: float) -> None:
        self.task_inbox.apply()  # a new task stack, between ticks: ramps in, or done if held
        state, received_at = self.states.latest()
        own_latch, _, releases = self.estop.latest()
        if releases != self._releases_seen:  # released since the last tick: no goal in force
            self._releases_seen = releases
            if not own_latch:
                self.goals.clear()
        engaged, estop_reason, _ = self._estop()
        if state is None:
            self.ticks_without_command += 1
            if engaged:
                self.report = _Report("estop", f"e-stop {estop_reason}; holding")
            else:
                self.report = _Report("holding", "no state received yet")
            return
        self.last_q = state.q
        if engaged:
            self.report = _Report("estop", f"e-stop {estop_reason}; holding")
            self._publish_hold(state.q)
            return
        age = now - received_at
        if age > self.config.state_timeout_s:
            reason = (
                f"state is {age:.3f} s old (timeout {self.config.state_timeout_s:g} s); holding"
            )
            self.report = _Report("holding", reason)
            self._publish_hold(state.q)
            return
        goal, epoch = self.goals.latest_with_epoch()
        self.collision.apply()  # a new obstacle set takes effect between ticks
        try:
            q = self.in_flight.predict(state.q, state.command_seq, self.tick_count)
            bounded = self.feed_forward.apply(goal, q)  # never out of the workspace
            result = self.controller.tick(q, bounded, self.dt)
        except Exception as exc:  # a controller bug must not stop the daemon: hold, report
            if not self._tick_failure_logged:
                logger.exception("controller tick failed for %s; holding", self.name)
                self._tick_failure_logged = True
            self.report = _Report("holding", f"controller failed: {exc}; holding")
            self._publish_hold(state.q)
            return
        if goal is None:
            self.report = _Report("idle", None, result)
        elif not result.found:
            self.report = _Report("holding", result.message or "solver failed; holding", result)
        else:
            moving: StatusState = "unreachable" if result.unreachable else "tracking"
            self.report = _Report("converged" if result.converged else moving, None, result)
        command = self._command(result.q_next, result.qdot, epoch)
        self.command_pub.put(encode_command(command))
        self.in_flight.sent(command.seq, command.qdot)
        self.commands_sent += 1
        if self.recorder is not None:
            self._record(now, state, goal, result)

    def _estop(self) -> tuple[bool, str | None, int]:
        """Our latch, or the robot's (persisted on its disk, it outlives our restarts)."""
        engaged, reason, releases = self.estop.latest()
        health = self.health.latest()
        if not engaged and health is not None and health.get("estop") is True:
            return True, f"latched on the robot ({health.get('estop_reason')})", releases
        return engaged, reason, releases

    def _command(
        self, q: FloatArray, qdot: FloatArray, goal_epoch: tuple[int, float] | None = None
    ) -> Command:
        """A command of this tick, with our lease id and goal epoch (docs/protocol.md).

        `goal_epoch`: that of the goal the tick computed with (default: the latest accepted).
        """
        epoch, epoch_stamp = self.goals.epoch if goal_epoch is None else goal_epoch
        return Command(
            q=q,
            qdot=qdot,
            stamp=time.time(),
            seq=self.tick_count,
            controller=self.lease_id,
            epoch=epoch,
            epoch_stamp=epoch_stamp,
        )

    def _record(
        self, now: float, state: JointState, goal: Goal | None, result: TickResult
    ) -> None:
        """Log the tick (and a goal change) to this robot's Recorder (taskctl.record.recording)."""
        t = now - self._start
        try:
            if not self._solver_recorded:  # which solver (and QP backend) made this recording
                backend = "" if self.qp is None else f" on {self.qp}"
                self.recorder.log_event(t, "INFO", f"solver: {self.config.solver}{backend}")
                self._solver_recorded = True
            if goal is not None and goal is not self._recorded_goal:
                self.recorder.log_goal(t, goal)
                self._recorded_goal = goal
            self.recorder.log_tick(t, state.q, result, state.qdot)
        except Exception as exc:
            self._recording_failed(exc)

    def _recording_failed(self, exc: BaseException) -> None:
        if self.recorder is not None:
            logger.error("recording failed; recording stops for %s", self.name, exc_info=exc)
        self.recorder = None

    def event(self, now: float, level: str, text: str) -> None:
        """Log an event (hold, resume, idle) and record it when recording."""
        log_level = logging.WARNING if level == "WARN" else logging.INFO
        logger.log(log_level, "%s: %s", self.name, text)
        if self.recorder is not None:
            try:
                self.recorder.log_event(now - self._start, level, text)
            except Exception as exc:
                self._recording_failed(exc)

    def _publish_hold(self, q: FloatArray, *, reliable: bool = False) -> None:
        """Command q̇ = 0 at q; the controller's next tick accelerates from rest."""
        self.controller.reset_motion()
        self.commands_sent += 1
        command = self._command(q, np.zeros(self.robot.nq))
        if reliable:
            self.link.put(self.keys.command, encode_command(command), reliable=True)
        else:
            self.command_pub.put(encode_command(command))

    def maybe_status(self, now: float) -> None:
        """Publish a status if one is due."""
        if now < self._next_status:
            return
        self._next_status += self._status_period
        if self._next_status < now:
            self._next_status = now + self._status_period
        self.publish_status(now)
        if self.recorder is not None:
            try:
                self.collision.record(self.recorder, now - self._start)
            except Exception as exc:  # recording is best effort, as in _record
                self._recording_failed(exc)

    def publish_status(self, now: float, state: StatusState | None = None) -> None:
        """Publish the status of the latest tick (state overrides the tick's state)."""
        start, count = self._window
        if now - start >= 0.5:
            self._rate_hz = (self.tick_count - count) / (now - start)
            self._window = (now, self.tick_count)
        report = self.report
        result = report.result
        goals = self.goals
        error = report.hold_reason
        if error is None and result is not None and not result.found:
            error = result.message or "solver failed"
        with goals._lock:
            accepted, rejected, normalised = goals.accepted, goals.rejected, goals.normalised
            last_rejection, rejected_at = goals.last_rejection, goals.last_rejection_at
            note, goal = goals.last_note, goals.goal
            envelope_rejected, rate_limited = goals.envelope_rejected, goals.rate_limited
        engaged, estop_reason, _ = self._estop()
        if error is None and last_rejection is not None and now - rejected_at < RECENT_PROBLEM_S:
            error = last_rejection
        obstacle_rejection, obstacle_rejected_at = self.collision.last_rejection
        if error is None and obstacle_rejection is not None:
            if now - obstacle_rejected_at < RECENT_PROBLEM_S:
                error = obstacle_rejection
        stack_rejection, stack_rejected_at = self.task_inbox.last_rejection_and_time()
        if error is None and stack_rejection is not None:
            if now - stack_rejected_at < RECENT_PROBLEM_S:
                error = stack_rejection
        _, received_at = self.states.latest()
        self.status_seq += 1
        status = Status(
            robot=self.name,
            state=state or report.state,
            seq=self.status_seq,
            tick=self.tick_count,
            stamp=time.time(),
            position_error=None if result is None else _finite(result.position_error),
            orientation_error=None if result is None else result.orientation_error,
            converged=bool(result is not None and result.converged and goal is not None),
            tasks={}
            if result is None
            else {k: [float(x) for x in v] for k, v in result.task_errors.items()},
            solve_time_us=None if result is None else float(result.solve_time_us),
            hold_reason=report.hold_reason,
            error=error,
            rejected_goals=rejected,
            accepted_goals=accepted,
            normalised_goals=normalised,
            last_rejection=last_rejection,
            last_note=note,
            goal=None
            if goal is None
            else {
                "position": goal.position.tolist(),
                "quat_xyzw": None if goal.quat_xyzw is None else goal.quat_xyzw.tolist(),
            },
            rate_hz=self._rate_hz,
            state_age_s=None if math.isinf(received_at) else now - received_at,
            loop_delay_s=self.in_flight.delay_s,
            rejected_states=self.states.rejected,
            robot_alive=self.robot_alive,
            robot_health=_robot_health(self.health.latest()),
            envelope_rejected_goals=envelope_rejected,
            rate_limited_goals=rate_limited,
            superseded_goals=self.goal_queue.superseded,
            estop=engaged,
            estop_reason=estop_reason,
            commands_sent=self.commands_sent,
            ticks_without_command=self.ticks_without_command,
            overruns=self.overruns,
            controller_note=(result.message or None) if result is not None else None,
            realtime_priority=self.realtime_priority,
            lateness_p50_us=self.lateness.percentile_us(50.0),
            lateness_p99_us=self.lateness.percentile_us(99.0),
            lateness_max_us=self.lateness.max_s * 1e6 if self.lateness.n else None,
            collision=self.collision.status(),
            qp=self.qp,
            task_stack=self.task_inbox.status(),
        )
        self.status_pub.put(encode_status(status))

    def shutdown(self) -> None:
        """Publish a zero-velocity command (reliably) and a final "stopped" status.

        The final command is a tick of its own (seq = the last tick's + 1), so that seq stays
        strictly increasing and tick == commands_sent + ticks_without_command.
        """
        self.tick_count += 1
        if self.last_q is not None:
            self._publish_hold(self.last_q, reliable=True)
        else:
            self.ticks_without_command += 1
        self.goal_queue.close()
        self.report = _Report("stopped", "shutting down", self.report.result)
        self.publish_status(time.perf_counter(), "stopped")


ROBOT_HEALTH_IN_STATUS = (
    "holder", "armed", "awaiting", "estop", "accepted", "clamped", "dropped", "held",
    "last_reason", "stamp",
)  # fmt: skip
"""The robot health fields repeated in status (the rest: `taskctl/<robot>/health`)."""


def _robot_health(health: dict[str, Any] | None) -> dict[str, Any] | None:
    if health is None:
        return None
    return {k: health.get(k) for k in ROBOT_HEALTH_IN_STATUS}


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _envelope_info(envelope: Envelope) -> EnvelopeInfo:
    """The envelope for the info queryable (None: that check is off)."""
    acc, box, sphere = envelope.max_joint_acceleration, envelope.box, envelope.sphere
    return EnvelopeInfo(
        workspace_box=None
        if box is None
        else BoxInfo(lower=list(box.lower), upper=list(box.upper)),
        workspace_sphere=None
        if sphere is None
        else SphereInfo(center=list(sphere.center), radius=sphere.radius),
        max_goal_step_m=envelope.max_goal_step,
        max_joint_acceleration=list(acc) if isinstance(acc, tuple) else acc,
        max_ee_linear_speed=envelope.max_ee_linear_speed,
        max_ee_angular_speed=envelope.max_ee_angular_speed,
    )
