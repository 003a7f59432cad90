"""`taskctl robot ROBOT_FILE`: one arm (simulated or real) behind its guard, on Zenoh.

At `rate_hz` the loop reads the driver, asks the guard (taskctl.robot.guard) for the joint
velocity to apply, sends it to the driver (a velocity driver gets q̇; a position driver the
guarded q̇ integrated from the measured q where motion starts, taskctl.robot.setpoint, and
`stop()`, which holds the measured q, once the guard has brought the arm to rest and
disarmed; an engaged e-stop `stop()`), steps the driver (simulators advance, hardware
does nothing) and publishes the measured joint state on `taskctl/<robot>/state`; its health
(taskctl.link.robot_health) goes on `taskctl/<robot>/health` at HEALTH_RATE_HZ.

Commands (`taskctl/<robot>/command`) are obeyed only from the controller that holds the
robot's lease (the oldest live token on `taskctl/<robot>/lease/*`, taskctl.link.lease), and
only when fresh, in order and within the limits (the guard clamps or drops the rest). After
start-up, a watchdog stop, a stall, a change of controller or an e-stop release, motion waits
for a new goal epoch or `taskctl resume` (`taskctl/<robot>/resume`). The e-stop
(`taskctl/<robot>/estop`) is latched on disk under the state directory
(taskctl.robot.latch_file), so it survives restarts until `estop --release`.

A stale measurement (a driver's `max_state_age_s`, e.g. a silent /joint_states on a ROS 2
arm): the driver is told to stop, the guard holds (Guard.hold: disarmed, from rest, a new goal
or resume to move again) and no state is published, so the controller holds too.

It declares the liveliness token `taskctl/<robot>/alive/robot`. SIGINT/SIGTERM: stop the
driver, close the session, exit 0.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from taskctl.errors import ConfigError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.inboxes import ESTOP_RING_CAPACITY
from taskctl.link.messages import FloatArray, JointState, encode_joint_state
from taskctl.link.robot_health import HEALTH_RATE_HZ, RobotHealth, encode_health
from taskctl.link.session import Link, LinkSettings, Role, estop_key, robot_keys
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.drivers.driver import DriverContext, RobotDriver, load_driver
from taskctl.robot.drivers.options import parse_option_pairs
from taskctl.robot.guard import (
    DEFAULT_MAX_AGE_S,
    DEFAULT_WATCHDOG_S,
    Guard,
    GuardLimits,
    GuardSettings,
)
from taskctl.robot.intake import RobotIntake
from taskctl.robot.latch_file import LatchFile, default_state_dir
from taskctl.robot.setpoint import PositionSetpoint
from taskctl.runtime.heap import freeze_startup_heap
from taskctl.runtime.realtime import (
    GIL_SWITCH_INTERVAL_S,
    ReceiveWorkers,
    check_realtime_priority,
    realtime_policy,
    set_realtime,
)
from taskctl.runtime.signals import run_with_signals
from taskctl.runtime.ticker import Ticker
from urdf_gen.emit import inertial_note
from urdf_gen.robot_file import RobotFile

logger = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 500.0
DEFAULT_ACCELERATION_LIMIT = 20.0
"""|q̈| cap [rad/s² or m/s²] where the robot file gives none (the serve envelope's default)."""


@dataclass(frozen=True)
class RobotProcessConfig:
    """Settings of `taskctl robot`.

    rate_hz [Hz]; watchdog_s and max_age_s [s] (see GuardSettings); driver and
    driver_options (taskctl.robot.drivers); state_dir: where the e-stop latch file lives
    (None: latch_file.default_state_dir()); realtime_priority: SCHED_FIFO priority of the
    loop (0: normal).
    """

    robot_file: Path
    rate_hz: float = DEFAULT_RATE_HZ
    watchdog_s: float = DEFAULT_WATCHDOG_S
    max_age_s: float = DEFAULT_MAX_AGE_S
    driver: str = "kinematic"
    driver_options: dict[str, str] = field(default_factory=dict)
    state_dir: Path | None = None
    link: LinkSettings = field(default_factory=LinkSettings)
    realtime_priority: int = 0

    def validate(self) -> RobotProcessConfig:
        """Return self or raise ConfigError."""
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10_000.0):
            raise ConfigError(f"--rate must be in [1, 10000] Hz, got {self.rate_hz}")
        for flag, value in (("--watchdog", self.watchdog_s), ("--max-age", self.max_age_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{flag} must be a positive number of seconds, got {value}")
        check_realtime_priority(self.realtime_priority, "--realtime-priority")
        return self


def guard_limits(robot: RobotModel, robot_file: RobotFile | None) -> GuardLimits:
    """The guard's limits: the model's position and velocity limits, and acceleration.

    Acceleration: the robot file's per-joint `acceleration`, DEFAULT_ACCELERATION_LIMIT where
    it gives none.
    """
    acceleration = np.full(robot.nq, DEFAULT_ACCELERATION_LIMIT)
    if robot_file is not None and robot_file.urdf is None:
        for i, joint in enumerate(robot_file.joints):
            if joint.acceleration_limit is not None:
                acceleration[i] = joint.acceleration_limit
    return GuardLimits(
        lower=robot.lower,
        upper=robot.upper,
        velocity=robot.velocity_limit,
        acceleration=acceleration,
    )


class _Rate:
    """The loop's measured rate over windows of at least half a second [Hz]."""

    def __init__(self, now: float) -> None:
        self.start, self.count = now, 0
        self.hz: float | None = None

    def add(self, now: float) -> float | None:
        self.count += 1
        if now - self.start >= 0.5:
            self.hz = self.count / (now - self.start)
            self.start, self.count = now, 0
        return self.hz


def run_robot(config: RobotProcessConfig, stop: threading.Event) -> int:
    """Run the robot until `stop` is set; return the exit status."""
    robot, robot_file = load_robot(config.robot_file)
    keys = robot_keys(robot.name)
    driver_cls = load_driver(config.driver)
    guard = Guard(
        guard_limits(robot, robot_file),
        GuardSettings(max_age_s=config.max_age_s, watchdog_s=config.watchdog_s),
        started_wall=time.time(),
    )
    state_dir = config.state_dir if config.state_dir is not None else default_state_dir()
    intake = RobotIntake(
        guard,
        LatchFile(state_dir, robot.name),
        robot.nq,
        command_key=keys.command,
        estop_key=estop_key(robot.name),
        resume_key=keys.resume,
    )
    context = DriverContext(
        robot=robot,
        robot_file=robot_file,
        rate_hz=config.rate_hz,
        options=config.driver_options,
        stop=stop,
    )
    role: Role = "listen" if config.link.listen else "connect"
    with (
        driver_cls(context) as driver,
        Link.open(config.link, role, wait_s=math.inf, stop=stop) as link,
    ):
        state_pub = link.publisher(keys.state)
        health_pub = link.publisher(keys.health)
        # e-stops in a ring that each tick reads (no Python on Zenoh's thread: RobotIntake)
        intake.attach_estop(link.subscribe_latest(intake.estop_key, ESTOP_RING_CAPACITY))
        link.subscribe(keys.resume, intake.on_resume)
        link.watch_liveliness(keys.lease, intake.on_lease)
        link.subscribe(keys.command, intake.on_command)
        link.declare_token(keys.alive_robot)
        where = ", ".join(link.listen or config.link.connect) or "the Zenoh config's endpoints"
        priority = set_realtime(config.realtime_priority, "taskctl robot")
        policy = realtime_policy(priority)
        print(
            f"taskctl robot: {robot.name} ({driver.name} driver, {driver.interface} interface, "
            f"{robot.nq} joints) at {config.rate_hz:g} Hz, {policy}, watchdog "
            f"{config.watchdog_s:g} s, e-stop latch {intake.latch.path}, {link.mode} "
            f"{'listening on' if link.listen else 'connected to'} {where}",
            file=sys.stderr,
            flush=True,
        )
        note = inertial_note(robot_file) if driver.dynamics else None
        if note is not None:
            print(f"taskctl robot: note: {note}", file=sys.stderr, flush=True)
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)  # see taskctl.serve.service
        setpoint = PositionSetpoint(robot)
        # the loop at N, Zenoh's rx-* and app-* workers (the e-stops' and commands' readers)
        # at N - 1: never preempted by the host's normal load, never preempting the loop
        receive = ReceiveWorkers(priority)
        loop_parts = (driver, intake, setpoint, state_pub.put, health_pub.put)
        freeze_startup_heap()
        _loop(config, *loop_parts, robot.name, stop, receive)
        driver.stop()
        driver.step(1.0 / config.rate_hz)
    return EXIT_OK


def _loop(
    config: RobotProcessConfig,
    driver: RobotDriver,
    intake: RobotIntake,
    setpoint: PositionSetpoint,
    put_state: Any,
    put_health: Any,
    name: str,
    stop: threading.Event,
    receive: ReceiveWorkers | None = None,
) -> None:
    """The loop: read, guard, command, step, publish; at config.rate_hz until `stop`.

    `receive`: Zenoh's rx-* and app-* workers, kept under SCHED_FIFO below the loop.
    """
    ticker = Ticker(config.rate_hz)
    last = time.perf_counter()
    rate = _Rate(last)
    health_period = 1.0 / HEALTH_RATE_HZ
    next_health = last
    health_seq = 0
    was_stale = False
    while not stop.is_set():
        now = ticker.wait()
        dt = min(now - last, 5.0 * ticker.period)
        last = now
        measured = driver.read()
        age = time.time() - measured.stamp  # DriverContext's default clock
        stale = driver.max_state_age_s is not None and age > driver.max_state_age_s
        if stale:
            # no trustworthy measurement: stop, hold the guard, publish no state (the
            # controller's state timeout then holds it too)
            if not was_stale:
                logger.warning(
                    "%s driver: measurement %.3f s old (over %g s): arm stopped, no state "
                    "published until fresh ones arrive",
                    driver.name,
                    age,
                    driver.max_state_age_s,
                )
            intake.read_estops()  # latched (and persisted below) while stale too
            intake.hold("stale", f"{driver.name} driver: stale measurement ({age:.3g} s old)")
            setpoint.reset()
            driver.stop()
            driver.step(dt)
        else:
            if was_stale:
                logger.warning("%s driver: fresh measurements again", driver.name)
            taken = intake.last_seq  # read first: a later command is not in this step
            qdot, estop = intake.tick(measured.q, now, dt)
            if estop:
                setpoint.reset()
                driver.stop()
            elif driver.interface == "velocity":
                driver.command_velocity(qdot)
            elif not intake.armed and not np.any(qdot):
                setpoint.reset()  # at rest and disarmed (watchdog, start-up): hold measured q
                driver.stop()
            else:
                driver.command_position(setpoint.advance(measured.q, qdot, dt))
            driver.step(dt)
            after = driver.read()
            q: FloatArray = np.asarray(after.q)
            state = JointState(
                q=q,
                stamp=time.time(),
                qdot=after.qdot,
                effort=after.effort,
                command_seq=taken,  # the command this state reflects: the loop's delay
            )
            put_state(encode_joint_state(state))
        was_stale = stale
        intake.persist_latch()  # an e-stop change of this tick, now that the driver has it
        if receive is not None:
            receive.refresh(now)
        hz = rate.add(now)
        if now >= next_health:
            next_health = max(next_health + health_period, now)
            health_seq += 1
            put_health(encode_health(_health(intake, driver, name, health_seq, hz)))


def _health(
    intake: RobotIntake, driver: RobotDriver, name: str, seq: int, hz: float | None
) -> RobotHealth:
    with intake.lock:
        g = intake.guard.health()
        contenders = intake.lease.contenders
    try:
        driver_health = driver.health()
    except Exception as exc:  # a driver's report must not stop the loop
        driver_health = {"error": f"health() failed: {exc}"}
    return RobotHealth(
        robot=name,
        seq=seq,
        stamp=time.time(),
        driver=driver.name,
        interface=driver.interface,
        holder=g["holder"],
        contenders=contenders,
        armed=g["armed"],
        awaiting=g["awaiting"],
        estop=g["estop"],
        estop_reason=g["estop_reason"],
        accepted=g["accepted"],
        clamped=g["clamped"],
        dropped=g["dropped"],
        held=g["held"],
        shaped_ticks=g["shaped_ticks"],
        stops=g["stops"],
        last_reason=g["last_reason"],
        last_seq=g["last_seq"],
        epoch=g["epoch"],
        rate_hz=hz,
        driver_health=driver_health,
    )


def robot_command(args: Any) -> int:
    """The `taskctl robot` handler."""
    sim: str | None = args.sim
    if sim is not None and args.driver is not None and sim != args.driver:
        raise ConfigError(f"--sim {sim} and --driver {args.driver} name two different drivers")
    driver = args.driver or sim or "kinematic"
    config = RobotProcessConfig(
        robot_file=Path(args.robot_file),
        rate_hz=args.rate,
        watchdog_s=args.watchdog,
        max_age_s=args.max_age,
        driver=driver,
        driver_options=parse_option_pairs(args.driver_option or ()),
        state_dir=None if args.state_dir is None else Path(args.state_dir),
        realtime_priority=args.realtime_priority,
        link=LinkSettings(
            listen=tuple(args.listen or ()),
            connect=tuple(args.connect or ()),
            config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
        ),
    ).validate()
    return run_with_signals(lambda stop: run_robot(config, stop), "taskctl robot")
