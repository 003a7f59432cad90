"""`taskctl serve`'s daemon: load every robot, open the session and recorders, tick at the rate."""

from __future__ import annotations

import contextlib
import logging
import math
import sys
import threading
import time
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import Any

from taskctl.control.collision import build_collision_limit
from taskctl.control.controller import Controller
from taskctl.errors import ConfigError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.session import Link, robot_keys
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.runtime.heap import freeze_startup_heap
from taskctl.runtime.realtime import (
    GIL_SWITCH_INTERVAL_S,
    ReceiveWorkers,
    realtime_policy,
    set_realtime,
    set_thread_realtime,
    worker_priority,
)
from taskctl.runtime.signals import last_words
from taskctl.runtime.ticker import Ticker
from taskctl.serve.config import ALL_ROBOTS, ServeConfig
from taskctl.serve.default_envelope import default_envelope, describe_default
from taskctl.serve.service import RobotService
from taskctl.serve.stack_config import initial_stack

logger = logging.getLogger(__name__)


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
        from taskctl.record.destination import recording_path_for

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

    taskctl.record.recording_process: Rerun then never holds the control loop's GIL.
    """
    paths = recording_paths(config, [r.name for r in robots])
    viewer = config.viewer_spawn or config.viewer_connect is not None
    if not paths and not viewer:
        return {}
    from taskctl.record.recording_process import RecorderProcess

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
        if robot.name not in config.envelopes and ALL_ROBOTS not in config.envelopes:
            fallback = default_envelope(robot)  # no envelope configured: the arm's reach
            config = replace(config, envelopes={**config.envelopes, robot.name: fallback})
            print(describe_default(robot, fallback), file=sys.stderr, flush=True)
        envelope = config.envelope_for(robot.name)
        acceleration = envelope.max_joint_acceleration
        if isinstance(acceleration, tuple) and len(acceleration) != robot.nq:
            raise ConfigError(
                f"{config.source}: envelope of {robot.name}: max_joint_acceleration has "
                f"{len(acceleration)} values; expected one number or {robot.nq} (one per joint)"
            )
        settings = config.collision_for(robot.name)
        collision = None
        if settings.enabled:
            collision = build_collision_limit(
                robot,
                rf,
                obstacles=settings.obstacles,
                safety_distance=settings.safety_distance,
                detection_distance=settings.detection_distance,
                damper_speed=settings.damper_speed,
            )
        controller = Controller.from_robot_file(
            rf,
            robot,
            collision=collision,
            solver=config.solver,
            qp=config.qp,
            dt=1 / config.rate_hz,
            max_joint_acceleration=acceleration,
            max_ee_linear_speed=envelope.max_ee_linear_speed,
            max_ee_angular_speed=envelope.max_ee_angular_speed,
            ik_in_background=True,  # a stalled goal's search never delays a tick
        )
        spec = config.stacks.get(robot.name)
        if spec is not None:  # serve TOML [stack.<robot>]: in force from the first tick
            stack = initial_stack(
                robot,
                spec,
                config.source,
                max_linear_velocity=controller.max_linear_velocity,
                max_angular_velocity=controller.max_angular_velocity,
            )
            controller.set_stack(stack)
        tasks_info = [{"name": t.name, "gain": t.gain, "weight": t.weight} for t in rf.tasks]
        loaded.append((robot, controller, tasks_info))
    names = [robot.name for robot, _, _ in loaded]
    if len(set(names)) != len(names):
        raise ConfigError(f"{config.source}: two robot files name the same robot: {names}")
    tables = (
        ("envelope", config.envelopes),
        ("collision", config.collisions),
        ("stack", config.stacks),
    )
    for table, named in tables:
        unknown = [n for n in named if n != ALL_ROBOTS and n not in names]
        if unknown:
            raise ConfigError(
                f"{config.source}: {table}.{unknown[0]} names no robot served; robots: "
                f"{', '.join(names)}"
            )
    for name in names:
        robot_keys(name)
    recorders = _open_recorders(config, [robot for robot, _, _ in loaded])
    try:
        with contextlib.ExitStack() as links:
            link = links.enter_context(
                Link.open(config.link, "listen", wait_s=math.inf, stop=stop)
            )
            control = links.enter_context(control_link(config, link, stop))
            wake = None if config.fixed_rate else threading.Event()
            services = [
                RobotService(
                    link,
                    robot,
                    controller,
                    config,
                    info,
                    recorders.get(robot.name),
                    wake,
                    control_link=control,
                )
                for robot, controller, info in loaded
            ]
            where = ", ".join(link.listen) or ", ".join(config.link.connect) or "zenoh"
            logger.info("serving %s at %g Hz on %s", ", ".join(names), config.rate_hz, where)
            # this thread runs the loop; Zenoh's and the recorder's threads already exist.
            # Under SCHED_FIFO the order is: this loop at N; Zenoh's rx-* and app-* workers at
            # N - 1 (ReceiveWorkers: they read the e-stops and states the loop acts on); the
            # goal worker at N - 2 (it drains what they read; its GIL must not be preempted)
            priority = set_realtime(config.realtime_priority, "taskctl serve")
            policy = realtime_policy(priority)
            print(
                f"taskctl serve: {', '.join(names)} at {config.rate_hz:g} Hz, {policy} "
                f"({link.mode}, {'listening on' if link.listen else 'connected to'} {where})",
                file=sys.stderr,
                flush=True,
            )
            for service in services:
                service.realtime_priority = priority
                if priority:  # its GIL, never held by a thread the host's load preempts
                    set_thread_realtime(service.goal_queue.thread_id, worker_priority(priority))

            def stop_now() -> None:  # a second SIGINT: the zero command, then the exit
                for service in services:
                    service.shutdown()
                link.close()  # flushes the command out before the process ends

            with last_words(stop_now):
                freeze_startup_heap()
                _loop(services, config.rate_hz, stop, wake, ReceiveWorkers(priority))
                for service in services:
                    service.shutdown()
    finally:
        for _, controller, _ in loaded:
            controller.close()
        for recorder in recorders.values():  # each has STOP_BOUND_S, all at once
            recorder.begin_close()
        for name, recorder in recorders.items():
            recorder.close()
            if recorder.path is not None:
                print(
                    f"taskctl serve: recording of {name} written to {recorder.path}",
                    file=sys.stderr,
                    flush=True,
                )
    return EXIT_OK


def control_link(
    config: ServeConfig, link: Link, stop: threading.Event
) -> contextlib.AbstractContextManager[Link]:
    """A second client session for e-stop, state and health when serve connects to a router.

    Its own TCP connection: the router queues each session's samples apart, so an e-stop is
    never behind a goal flood in the same stream (QoS priorities are off on the low-latency
    transport). A serve that listens (the hub) has no router to connect to twice: `link`.
    """
    if link.mode != "client":
        return contextlib.nullcontext(link)
    return Link.open(config.link, "listen", wait_s=math.inf, stop=stop)


def _loop(
    services: list[RobotService],
    rate_hz: float,
    stop: threading.Event,
    wake: threading.Event | None = None,
    receive: ReceiveWorkers | None = None,
) -> None:
    """Tick every service at `rate_hz` until `stop`; a set `wake` (new goal) ticks at once.

    `receive`: Zenoh's rx-* and app-* workers, kept under SCHED_FIFO below the loop.
    """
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
        if receive is not None:
            receive.refresh(now)
        now = ticker.wait(wake)
