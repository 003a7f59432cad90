"""`taskctl serve`: the controller daemon. One Zenoh session, one controller per robot.

Each robot ticks at `rate_hz` on the latest joint state (absolute-deadline scheduling on
time.perf_counter, so the rate does not drift), publishes a command every tick and a status at
`status_rate_hz`. Subscriber callbacks decode and keep only the latest value: a flood of
messages costs CPU time on Zenoh's threads, never memory. A bad goal is logged once per key and
field, counted and reported in status; the last valid goal stays in force. So is a goal outside
the robot's safety envelope (taskctl.envelope: workspace, maximum goal step), and goals over the
per-source rate (a token bucket per goal `source`, plus one for all sources) are dropped and
counted.

E-stop: any put on `taskctl/<robot>/estop` other than a valid release ({"release": true})
latches a hold: zero-velocity commands at the measured q, status state "estop", until a put of
{"release": true}. A malformed put engages it too (fail-safe). A release clears the goal in
force: the robot stays still until a new goal arrives (no motion restarts by itself).

Holding (zero velocity): with no state received yet nothing is commanded (the robot's watchdog
keeps it still); with a state older than `state_timeout_s`, or when a solver fails, the command
is qdot = 0 at the last measured q. SIGINT/SIGTERM stop at a tick boundary: a zero-velocity
command and a "stopped" status are published, the recording is closed, the session is closed
and the process exits 0. A second SIGINT forces exit (status 130).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from taskctl.config import ServeConfig
from taskctl.controller import Controller, TickResult
from taskctl.envelope import Envelope, GoalRateLimiter
from taskctl.errors import ConfigError, LinkError, MessageError
from taskctl.link import KEY_PREFIX, Link, Publisher, RobotKeys, robot_keys
from taskctl.messages import (
    SCHEMA_VERSION,
    Command,
    FloatArray,
    Goal,
    JointState,
    Status,
    StatusState,
    decode_estop,
    decode_goal,
    decode_joint_state,
    encode_command,
    encode_status,
)
from taskctl.model import RobotModel, load_robot

logger = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_STARTUP_FAILURE = 3
EXIT_FORCED = 130
RECENT_PROBLEM_S = 2.0
"""A rejected goal stays in status `error` this long [s]."""
MAX_LOGGED_PROBLEMS = 256
"""Distinct (key, field) pairs logged; later new pairs are counted but not logged."""


def estop_key(robot: str) -> str:
    """The e-stop key of `robot`: `taskctl/<robot>/estop` (see EStopLatch)."""
    return f"{KEY_PREFIX}/{robot_keys(robot).robot}/estop"


# --- signals -----------------------------------------------------------------------------------


@contextlib.contextmanager
def capture_signals(stop: threading.Event, name: str = "taskctl") -> Iterator[None]:
    """Set `stop` on the first SIGINT/SIGTERM; a second SIGINT exits at once (status 130)."""
    received: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        received.append(signum)
        if len(received) > 1 and signum == signal.SIGINT:
            os.write(2, f"{name}: second interrupt, exiting now\n".encode())
            os._exit(EXIT_FORCED)
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def set_realtime(priority: int, name: str) -> int:
    """Run the calling thread (the control loop) under SCHED_FIFO at `priority`; 0: leave it.

    Only this thread: threads it starts later (e.g. the global IK worker) start at normal
    priority (SCHED_RESET_ON_FORK), and threads started before (Zenoh's, the recorder's
    writer) keep theirs. When the call is not permitted (no CAP_SYS_NICE or RLIMIT_RTPRIO, or
    not Linux), print one warning line and go on at normal priority. Return the SCHED_FIFO
    priority in force, 0 for the normal policy.
    """
    if priority <= 0:
        return 0
    try:
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        why = getattr(exc, "strerror", None) or "not supported on this platform"
        print(
            f"{name}: warning: cannot run the control loop at SCHED_FIFO priority {priority} "
            f"({why}); running at normal priority",
            file=sys.stderr,
            flush=True,
        )
        return 0
    return priority


class TickLateness:
    """How late ticks start: wake-up time minus deadline, in a histogram of 5 µs bins.

    `add` costs one array increment (cheap enough for every tick at 1 kHz); percentiles are
    read from the histogram (to within a bin, the upper edge), the maximum exactly.
    """

    BIN_S = 5e-6
    BINS = 4000
    """Bins cover 0 to 20 ms; anything later counts in the last bin."""

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, late_s: float) -> None:
        """Count one tick that started `late_s` seconds after its deadline (clamped at 0)."""
        late_s = max(late_s, 0.0)
        self.counts[min(int(late_s / self.BIN_S), self.BINS - 1)] += 1
        self.n += 1
        self.max_s = max(self.max_s, late_s)

    def percentile_us(self, p: float) -> float | None:
        """The p-th percentile [µs]: its bin's upper edge, at most the maximum; None if empty."""
        if self.n == 0:
            return None
        rank = math.ceil(p / 100.0 * self.n)
        index = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1)))
        return min((index + 1) * self.BIN_S, self.max_s) * 1e6


class Ticker:
    """Absolute-deadline scheduling: tick k is due at start + k·period (perf_counter).

    When a tick overruns by more than a whole period, the schedule restarts from now rather
    than bursting to catch up. `lateness` records how late each tick starts (wake-up time
    minus deadline; 0 after a restart). With a wake event (taskctl serve's default), a new
    goal starts a tick at once and the schedule from it (see `wait`).
    """

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self.next = time.perf_counter()
        self.overruns = 0
        self.early = 0
        self.lateness = TickLateness()

    def wait(self, wake: threading.Event | None = None) -> float:
        """Sleep until the next deadline or until `wake` is set; return the time then.

        A set `wake` (a goal was accepted) ends the sleep at once: that tick runs early, is
        counted in `early`, and the next deadline is one period after it. Times are
        perf_counter seconds.
        """
        self.next += self.period
        now = time.perf_counter()
        delay = self.next - now
        if delay > 0.0:
            if wake is None:
                time.sleep(delay)  # clock_nanosleep to an absolute CLOCK_MONOTONIC deadline
            elif wake.wait(delay):  # a new goal: tick now, the schedule restarts from here
                wake.clear()
                now = time.perf_counter()
                self.next = now
                self.early += 1
                return now
            now = time.perf_counter()
        elif delay < -self.period:
            self.overruns += 1
            self.next = now
        self.lateness.add(now - self.next)
        return now


class ProblemLog:
    """Log a bad message once per (key, field); count every one."""

    def __init__(self) -> None:
        self._seen: set[tuple[str, str]] = set()
        self._lock = threading.Lock()

    def report(self, key: str, field_name: str, text: str, level: int = logging.WARNING) -> None:
        """Log `text` if (key, field_name) was not logged before."""
        with self._lock:
            if (key, field_name) in self._seen or len(self._seen) >= MAX_LOGGED_PROBLEMS:
                return
            self._seen.add((key, field_name))
        logger.log(level, "%s (logged once per key and field)", text)


# --- inboxes: what Zenoh callbacks write, what the loop reads -----------------------------------


class GoalInbox:
    """The latest valid goal on one key, plus counts; written on Zenoh threads.

    A decoded goal passes the rate limiter (when given), then the envelope, then replaces the
    goal in force and sets `wake` (when given: the control loop ticks at once). The envelope's
    goal step is measured from the last accepted goal, also after `clear()`.
    """

    def __init__(
        self,
        key: str,
        problems: ProblemLog,
        envelope: Envelope | None = None,
        limiter: GoalRateLimiter | None = None,
        wake: threading.Event | None = None,
    ) -> None:
        self.key = key
        self._problems = problems
        self._wake = wake
        self._envelope = envelope if envelope is not None and envelope.checks_goals else None
        self._limiter = limiter
        self._lock = threading.Lock()
        self.goal: Goal | None = None
        self._reference: Goal | None = None
        self.accepted = 0
        self.rejected = 0
        self.envelope_rejected = 0
        self.rate_limited = 0
        self.normalised = 0
        self.last_rejection: str | None = None
        self.last_rejection_at = -math.inf
        self.last_note: str | None = None

    def _reject(self, text: str, field_name: str, *, envelope: bool = False) -> None:
        with self._lock:
            self.rejected += 1
            self.envelope_rejected += envelope
            self.last_rejection = text
            self.last_rejection_at = time.perf_counter()
        self._problems.report(self.key, field_name, text)

    def on_payload(self, payload: bytes) -> None:
        """Decode one goal; keep it if valid, else count and report the reason."""
        notes: list[str] = []
        try:
            goal = decode_goal(payload, self.key, notes)
        except MessageError as exc:
            self._reject(f"goal rejected: {exc}", exc.field)
            return
        if self._limiter is not None:
            with self._lock:
                allowed = self._limiter.allow(goal.source, time.perf_counter())
                self.rate_limited += not allowed
            if not allowed:
                source = goal.source or "anonymous"
                self._problems.report(
                    self.key,
                    f"<rate>/{source}",
                    f"goals on {self.key!r} from source {source!r} over the rate limit: dropped",
                )
                return
        with self._lock:
            envelope = self._envelope
            reason = None if envelope is None else envelope.check_goal(goal, self._reference)
            if reason is None:
                self.goal = goal
                self._reference = goal
                self.accepted += 1
                if self._wake is not None:
                    self._wake.set()
                if notes:
                    self.normalised += 1
                    self.last_note = notes[0]
        if reason is not None:
            text = f"goal rejected: on {self.key!r}: outside the safety envelope: {reason}"
            self._reject(text, "<envelope>", envelope=True)
            return
        if notes:
            self._problems.report(self.key, "quat_xyzw/normalised", notes[0], logging.INFO)

    def latest(self) -> Goal | None:
        """The goal in force (None before the first valid one)."""
        with self._lock:
            return self.goal

    def clear(self) -> None:
        """Drop the goal in force (after an e-stop release): idle until a new goal."""
        with self._lock:
            self.goal = None


class EStopLatch:
    """The e-stop of one robot, written on Zenoh threads: engaged until a valid release.

    Payloads (messages.decode_estop): {"engage": true} engages, {"release": true} releases,
    both with optional "reason" and "source". Anything else (bad JSON, unknown fields,
    {"engage": false}) engages it too: a garbled stop request still stops.
    """

    def __init__(self, key: str, problems: ProblemLog) -> None:
        self.key = key
        self._problems = problems
        self._lock = threading.Lock()
        self.engaged = False
        self.reason: str | None = None
        self.releases = 0

    def on_payload(self, payload: bytes) -> None:
        """Engage or release on one message."""
        try:
            message = decode_estop(payload, self.key)
        except MessageError as exc:
            self._problems.report(self.key, exc.field, f"bad e-stop message engages it: {exc}")
            self._engage(f"engaged by a malformed message ({exc.detail})")
            return
        who = f" by {message.source!r}" if message.source else ""
        why = f": {message.reason}" if message.reason else ""
        if message.engage:
            self._engage(f"engaged{who}{why}")
        else:
            with self._lock:
                was, self.engaged, self.reason = self.engaged, False, None
                self.releases += was
            if was:
                logger.warning("e-stop on %s released%s%s", self.key, who, why)

    def _engage(self, reason: str) -> None:
        with self._lock:
            was, self.engaged = self.engaged, True
            if not was:
                self.reason = reason
        if not was:
            logger.warning("e-stop on %s %s", self.key, reason)

    def latest(self) -> tuple[bool, str | None, int]:
        """(engaged, reason, releases so far)."""
        with self._lock:
            return self.engaged, self.reason, self.releases


class StateInbox:
    """The latest valid joint state and when it arrived (perf_counter)."""

    def __init__(self, key: str, nq: int, problems: ProblemLog) -> None:
        self.key = key
        self.nq = nq
        self._problems = problems
        self._lock = threading.Lock()
        self.state: JointState | None = None
        self.received_at = -math.inf
        self.rejected = 0

    def on_payload(self, payload: bytes) -> None:
        """Decode one joint state; keep it if valid (q of length nq)."""
        try:
            state = decode_joint_state(payload, self.key, self.nq)
        except MessageError as exc:
            with self._lock:
                self.rejected += 1
            self._problems.report(self.key, exc.field, f"state rejected: {exc}")
            return
        now = time.perf_counter()
        with self._lock:
            self.state = state
            self.received_at = now

    def latest(self) -> tuple[JointState | None, float]:
        """(state, arrival time) of the latest valid state."""
        with self._lock:
            return self.state, self.received_at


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
        self.estop_key = estop_key(robot.name)
        self.estop = EStopLatch(self.estop_key, self.problems)
        self._releases_seen = 0
        self.states = StateInbox(self.keys.state, robot.nq, self.problems)
        self.link = link
        self.command_pub: Publisher = link.publisher(self.keys.command)
        self.status_pub: Publisher = link.publisher(self.keys.status)
        self.tick_count = 0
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
        self._last_state: StatusState | None = None
        self._info = json.dumps(
            {
                "schema": SCHEMA_VERSION,
                "robot": robot.name,
                "urdf": robot.urdf,
                "joint_names": list(robot.joint_names),
                "lower": robot.lower.tolist(),
                "upper": robot.upper.tolist(),
                "velocity_limit": robot.velocity_limit.tolist(),
                "end_effector_frame": robot.end_effector_frame,
                "tasks": tasks_info,
                "solver": config.solver,
                "rate_hz": config.rate_hz,
                "envelope": _envelope_info(self.envelope),
                "goal_rate_hz": config.goal_rate_hz,
                "goal_burst": config.goal_burst,
                "goal_total_rate_hz": config.goal_total_rate_hz,
                "estop_key": self.estop_key,
            }
        ).encode()
        link.subscribe(self.estop_key, self.estop.on_payload)
        link.subscribe(self.keys.goal, self.goals.on_payload)
        link.subscribe(self.keys.state, self.states.on_payload)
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
        state, received_at = self.states.latest()
        engaged, estop_reason, releases = self.estop.latest()
        if releases != self._releases_seen:  # released since the last tick: no goal in force
            self._releases_seen = releases
            if not engaged:
                self.goals.clear()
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
        goal = self.goals.latest()
        try:
            result = self.controller.tick(state.q, goal, self.dt)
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
            self.report = _Report("converged" if result.converged else "tracking", None, result)
        command = Command(
            q=result.q_next, qdot=result.qdot, stamp=time.time(), seq=self.tick_count
        )
        self.command_pub.put(encode_command(command))
        self.commands_sent += 1
        if self.recorder is not None:
            self._record(now, state, goal, result)

    def _record(
        self, now: float, state: JointState, goal: Goal | None, result: TickResult
    ) -> None:
        """Log the tick (and a goal change) to this robot's Recorder (taskctl.recording)."""
        t = now - self._start
        try:
            if goal is not None and goal is not self._recorded_goal:
                self.recorder.log_goal(t, goal)
                self._recorded_goal = goal
            self.recorder.log_tick(t, state.q, result)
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
        command = Command(
            q=q, qdot=np.zeros(self.robot.nq), stamp=time.time(), seq=self.tick_count
        )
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
        engaged, estop_reason, _ = self.estop.latest()
        if error is None and last_rejection is not None and now - rejected_at < RECENT_PROBLEM_S:
            error = last_rejection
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
            rejected_states=self.states.rejected,
            robot_alive=self.robot_alive,
            envelope_rejected_goals=envelope_rejected,
            rate_limited_goals=rate_limited,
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
        self.report = _Report("stopped", "shutting down", self.report.result)
        self.publish_status(time.perf_counter(), "stopped")


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _envelope_info(envelope: Envelope) -> dict[str, Any]:
    """The envelope as JSON for the info queryable (None: that check is off)."""
    acc = envelope.max_joint_acceleration
    return {
        "workspace_box": None
        if envelope.box is None
        else {"lower": list(envelope.box.lower), "upper": list(envelope.box.upper)},
        "workspace_sphere": None
        if envelope.sphere is None
        else {"center": list(envelope.sphere.center), "radius": envelope.sphere.radius},
        "max_goal_step_m": envelope.max_goal_step,
        "max_joint_acceleration": list(acc) if isinstance(acc, tuple) else acc,
        "max_ee_linear_speed": envelope.max_ee_linear_speed,
        "max_ee_angular_speed": envelope.max_ee_angular_speed,
    }


# --- the daemon --------------------------------------------------------------------------------


def recording_paths(config: ServeConfig, names: list[str]) -> dict[str, Path]:
    """One .rrd file per robot.

    `record` itself for one robot, `<stem>-<robot>.rrd` beside it for several; with
    `recording_dir`, `<dir>/<robot>_<time>.rrd`.
    """
    if config.record is not None:
        if len(names) == 1:
            return {names[0]: config.record}
        rec = config.record
        return {n: rec.with_name(f"{rec.stem}-{n}{rec.suffix}") for n in names}
    if config.recording_dir is not None:
        from taskctl.recording import recording_path_for

        start = datetime.now()
        return {n: recording_path_for(config.recording_dir, n, start) for n in names}
    return {}


RECORDER_BATCH_S = 0.1
"""Ticks go to the recording process in batches this long (killed, serve loses one batch)."""


def recorder_batch(rate_hz: float) -> int:
    """Ticks per Recorder batch at `rate_hz`: RECORDER_BATCH_S worth, at least 50.

    Each batch is pickled into the recording process's pipe by a sender thread (a memory copy
    under the GIL, tens of µs at 1 kHz); Rerun's own work happens in that process.
    """
    return max(50, round(rate_hz * RECORDER_BATCH_S))


def _open_recorders(config: ServeConfig, robots: list[RobotModel]) -> dict[str, Any]:
    """A Recorder per robot when recording is asked for, each in a child process.

    taskctl.recording_process: Rerun then never holds the control loop's GIL.
    """
    paths = recording_paths(config, [r.name for r in robots])
    viewer = config.viewer_spawn or config.viewer_connect is not None
    if not paths and not viewer:
        return {}
    from taskctl.recording_process import RecorderProcess

    recorders: dict[str, Any] = {}
    try:
        for robot in robots:
            path = paths.get(robot.name)
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
            recorders[robot.name] = RecorderProcess(
                robot,
                path=path,
                spawn=config.viewer_spawn,
                connect=config.viewer_connect,
                recording_name=f"serve {robot.name}",
                flush_every=recorder_batch(config.rate_hz),
            )
    except BaseException:
        for recorder in recorders.values():
            recorder.close()
        raise
    return recorders


def run_serve(config: ServeConfig, stop: threading.Event) -> int:
    """Build every robot's controller, open the session, tick until `stop` is set.

    Raise TaskctlError/UrdfGenError for bad robot files (exit 2), LinkError when the session
    cannot be opened (exit 3).
    """
    loaded = []
    for path in config.robots:
        robot, rf = load_robot(path)
        envelope = config.envelope_for(robot.name)
        acceleration = envelope.max_joint_acceleration
        if isinstance(acceleration, tuple) and len(acceleration) != robot.nq:
            raise ConfigError(
                f"{config.source}: envelope of {robot.name}: max_joint_acceleration has "
                f"{len(acceleration)} values; expected one number or {robot.nq} (one per joint)"
            )
        controller = Controller.from_robot_file(
            rf,
            robot,
            solver=config.solver,
            dt=1 / config.rate_hz,
            max_joint_acceleration=acceleration,
            max_ee_linear_speed=envelope.max_ee_linear_speed,
            max_ee_angular_speed=envelope.max_ee_angular_speed,
            ik_in_background=True,  # a stalled goal's search never delays a tick
        )
        tasks_info = [{"name": t.name, "gain": t.gain, "weight": t.weight} for t in rf.tasks]
        loaded.append((robot, controller, tasks_info))
    names = [robot.name for robot, _, _ in loaded]
    from taskctl.config import ALL_ROBOTS

    if len(set(names)) != len(names):
        raise ConfigError(f"{config.source}: two robot files name the same robot: {names}")
    unknown = [n for n in config.envelopes if n != ALL_ROBOTS and n not in names]
    if unknown:
        raise ConfigError(
            f"{config.source}: envelope.{unknown[0]} names no robot served; robots: "
            f"{', '.join(names)}"
        )
    for name in names:
        robot_keys(name)
    recorders = _open_recorders(config, [robot for robot, _, _ in loaded])
    try:
        with Link.open(config.link, "listen", wait_s=math.inf, stop=stop) as link:
            wake = None if config.fixed_rate else threading.Event()
            services = [
                RobotService(
                    link, robot, controller, config, info, recorders.get(robot.name), wake
                )
                for robot, controller, info in loaded
            ]
            where = ", ".join(link.listen) or ", ".join(config.link.connect) or "zenoh"
            logger.info("serving %s at %g Hz on %s", ", ".join(names), config.rate_hz, where)
            # this thread runs the loop; Zenoh's and the recorder's threads already exist
            priority = set_realtime(config.realtime_priority, "taskctl serve")
            policy = f"SCHED_FIFO priority {priority}" if priority else "normal priority"
            print(
                f"taskctl serve: {', '.join(names)} at {config.rate_hz:g} Hz, {policy} "
                f"({link.mode}, {'listening on' if link.listen else 'connected to'} {where})",
                file=sys.stderr,
                flush=True,
            )
            for service in services:
                service.realtime_priority = priority
            _loop(services, config.rate_hz, stop, wake)
            for service in services:
                service.shutdown()
    finally:
        for _, controller, _ in loaded:
            controller.close()
        for name, recorder in recorders.items():
            recorder.close()
            logger.info("recording of %s closed: %s", name, recorder.path)
    return EXIT_OK


GIL_SWITCH_INTERVAL_S = 2e-4
"""How long another Python thread (Zenoh callbacks, the recorder's writer) may hold the GIL
before the control loop can take it back: Python's default, 5 ms, would make every tick that
wakes during such a slice up to 5 ms late."""


def _loop(
    services: list[RobotService],
    rate_hz: float,
    stop: threading.Event,
    wake: threading.Event | None = None,
) -> None:
    """Tick every service at `rate_hz` until `stop`; a set `wake` (new goal) ticks at once."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    ticker = Ticker(rate_hz)
    for service in services:
        service.lateness = ticker.lateness
    now = time.perf_counter()
    while not stop.is_set():
        for service in services:
            service.overruns = ticker.overruns
            service.tick(now)
            service.maybe_status(now)
        now = ticker.wait(wake)


def serve_command(args: Any) -> int:
    """The `taskctl serve` handler: config from file and flags, signals, exit status."""
    from taskctl.config import load_serve_config
    from taskctl.run import split_connect

    endpoints, viewers = split_connect(args.connect)
    if len(viewers) > 1:
        raise ConfigError(f"--connect: one viewer URL at most, got {', '.join(viewers)}")
    config = load_serve_config(
        args.config,
        robots=args.robot_files,
        rate_hz=args.rate,
        solver=args.solver,
        state_timeout_s=args.state_timeout,
        status_rate_hz=args.status_rate,
        realtime_priority=args.realtime_priority,
        fixed_rate=args.fixed_rate,
        record=args.record,
        listen=args.listen,
        connect=endpoints or None,
        zenoh_config=args.zenoh_config,
    )
    if args.spawn or viewers:
        config = dataclasses.replace(
            config, viewer_spawn=bool(args.spawn), viewer_connect=viewers[0] if viewers else None
        )
    return run_with_signals(lambda stop: run_serve(config, stop), "taskctl serve")


def run_with_signals(body: Callable[[threading.Event], int], name: str) -> int:
    """Run `body(stop)` with SIGINT/SIGTERM captured; LinkError → one line, exit 3."""
    stop = threading.Event()
    with capture_signals(stop, name):
        try:
            return body(stop)
        except LinkError as exc:
            if stop.is_set():
                return EXIT_OK
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_STARTUP_FAILURE
