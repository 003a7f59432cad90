"""`taskctl robot ROBOT_FILE --sim`: a simulated robot behind Zenoh.

At `rate_hz` it integrates the latest command's joint velocities (velocity control: the
command's `qdot` is applied to the simulator's own q; the command's `q` target is for
position-controlled hardware and is not used here), then publishes its joint state on
`taskctl/<robot>/state`. It declares the liveliness token `taskctl/<robot>/alive/robot`.

Watchdog: when no valid command has arrived for `watchdog_s` (default 0.1 s), the joints stop
(qdot = 0) until commands come back. E-stop: it also subscribes to `taskctl/<robot>/estop`
(taskctl.link.inboxes.EStopLatch, the same rules as the controller's): while the e-stop is engaged
it ignores commands and keeps its joints still, whatever the controller sends, until a release.
SIGINT/SIGTERM: stop, close the session, exit 0.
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

from taskctl.errors import ConfigError, MessageError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.inboxes import EStopLatch
from taskctl.link.messages import (
    Command,
    FloatArray,
    JointState,
    decode_command,
    encode_joint_state,
)
from taskctl.link.session import Link, LinkSettings, Role, estop_key, robot_keys
from taskctl.model.robot_model import load_robot
from taskctl.runtime.problems import ProblemLog
from taskctl.runtime.realtime import GIL_SWITCH_INTERVAL_S, check_realtime_priority, set_realtime
from taskctl.runtime.signals import run_with_signals
from taskctl.runtime.ticker import Ticker

logger = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 500.0
DEFAULT_WATCHDOG_S = 0.1


@dataclass(frozen=True)
class RobotProcessConfig:
    """Settings of `taskctl robot`: the robot file, rate [Hz], watchdog [s], Zenoh link.

    realtime_priority: run the loop thread under SCHED_FIFO at this priority (0: normal).
    """

    robot_file: Path
    rate_hz: float = DEFAULT_RATE_HZ
    watchdog_s: float = DEFAULT_WATCHDOG_S
    link: LinkSettings = field(default_factory=LinkSettings)
    realtime_priority: int = 0

    def validate(self) -> RobotProcessConfig:
        """Return self or raise ConfigError."""
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10_000.0):
            raise ConfigError(f"--rate must be in [1, 10000] Hz, got {self.rate_hz}")
        if not (math.isfinite(self.watchdog_s) and self.watchdog_s > 0.0):
            raise ConfigError(
                f"--watchdog must be a positive number of seconds, got {self.watchdog_s}"
            )
        check_realtime_priority(self.realtime_priority, "--realtime-priority")
        return self


class CommandInbox:
    """The latest valid command and when it arrived (perf_counter); Zenoh threads write it."""

    def __init__(self, key: str, nq: int) -> None:
        self.key = key
        self.nq = nq
        self._problems = ProblemLog()
        self._lock = threading.Lock()
        self.command: Command | None = None
        self.received_at = -math.inf
        self.rejected = 0

    def on_payload(self, payload: bytes) -> None:
        """Decode one command; keep it if valid."""
        try:
            command = decode_command(payload, self.key, self.nq)
        except MessageError as exc:
            with self._lock:
                self.rejected += 1
            self._problems.report(self.key, exc.field, f"command rejected: {exc}")
            return
        now = time.perf_counter()
        with self._lock:
            self.command = command
            self.received_at = now

    def latest(self) -> tuple[Command | None, float]:
        """(command, arrival time) of the latest valid command."""
        with self._lock:
            return self.command, self.received_at


def run_robot(config: RobotProcessConfig, stop: threading.Event) -> int:
    """Run the simulated robot until `stop` is set; return the exit status."""
    from taskctl.robot.sim import SimulatedRobot

    robot, _ = load_robot(config.robot_file)
    keys = robot_keys(robot.name)
    sim = SimulatedRobot(robot)
    zeros: FloatArray = np.zeros(robot.nq)
    inbox = CommandInbox(keys.command, robot.nq)
    estop = EStopLatch(estop_key(robot.name), ProblemLog())
    role: Role = "listen" if config.link.listen else "connect"
    with Link.open(config.link, role, wait_s=math.inf, stop=stop) as link:
        state_pub = link.publisher(keys.state)
        link.subscribe(estop.key, estop.on_payload)
        link.subscribe(keys.command, inbox.on_payload)
        link.declare_token(keys.alive_robot)
        where = ", ".join(link.listen or config.link.connect) or "the Zenoh config's endpoints"
        priority = set_realtime(config.realtime_priority, "taskctl robot")
        policy = f"SCHED_FIFO priority {priority}" if priority else "normal priority"
        print(
            f"taskctl robot: {robot.name} (simulated, {robot.nq} joints) at "
            f"{config.rate_hz:g} Hz, {policy}, watchdog {config.watchdog_s:g} s, {link.mode} "
            f"{'listening on' if link.listen else 'connected to'} {where}",
            file=sys.stderr,
            flush=True,
        )
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)  # see taskctl.serve.service
        ticker = Ticker(config.rate_hz)
        last = time.perf_counter()
        stopped_by_watchdog = True
        while not stop.is_set():
            now = ticker.wait()
            dt = min(now - last, 5.0 * ticker.period)
            last = now
            command, received_at = inbox.latest()
            fresh = command is not None and now - received_at <= config.watchdog_s
            engaged, _, _ = estop.latest()
            if engaged:
                qdot = zeros
            elif fresh and command is not None:
                qdot = command.qdot
                if stopped_by_watchdog:
                    logger.info("commands arrive: moving")
                stopped_by_watchdog = False
            else:
                qdot = zeros
                if not stopped_by_watchdog:
                    logger.warning(
                        "no command for %.3f s (watchdog %g s): joints stopped",
                        now - received_at,
                        config.watchdog_s,
                    )
                stopped_by_watchdog = True
            q = sim.step(qdot, dt)
            state_pub.put(encode_joint_state(JointState(q=np.asarray(q), stamp=time.time())))
    return EXIT_OK


def robot_command(args: Any) -> int:
    """The `taskctl robot` handler."""
    if not args.sim:
        raise ConfigError(
            "taskctl robot drives the simulator only: give --sim (a real arm needs its own "
            "bridge speaking docs/protocol.md)"
        )
    config = RobotProcessConfig(
        robot_file=Path(args.robot_file),
        rate_hz=args.rate,
        watchdog_s=args.watchdog,
        realtime_priority=args.realtime_priority,
        link=LinkSettings(
            listen=tuple(args.listen or ()),
            connect=tuple(args.connect or ()),
            config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
        ),
    ).validate()
    return run_with_signals(lambda stop: run_robot(config, stop), "taskctl robot")
