"""`taskctl run`: drive one robot to one goal, until converged or out of time.

Modes (`--mode`, default: the robot file's mode):

- `run`: the controller and a simulated robot in one process (simulated time, no viewer);
- `sim`: the same, shown in a viewer: the Rerun viewer is spawned when there is a display;
- `real`: the controller in this process, the robot over Zenoh: it reads joint states on
  `taskctl/<robot>/state` and publishes commands on `taskctl/<robot>/command` (docs/protocol.md)
  at 1/dt Hz of wall time, like one robot of `taskctl serve`;
- `all`: `real`, shown in a viewer like `sim`.

`--record FILE.rrd`, `--spawn` and `--connect rerun+http://...` record the session in every
mode; `--connect tcp/...` names the Zenoh endpoint in `real` and `all`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from taskctl.control.controller import Controller, TickResult
from taskctl.errors import LinkError, TaskctlError
from taskctl.link.messages import Goal, encode_goal
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.model.rotations import rpy_to_quat_xyzw
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]

DEFAULT_DT = 0.01
"""Default `--dt` [s]: the simulated tick."""

DEFAULT_DURATION = 30.0
"""Default `--duration` [s] of simulated time: the convergence protocol's budget."""

QUAT_NORM_TOLERANCE = 0.1
"""A --quat whose norm is within 1 ± this is normalised; farther from 1 it is rejected."""

DEFAULT_WAIT = 10.0
"""Default `--wait` [s]: how long `real`/`all` wait for the robot's first joint state."""

VIEWER_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
"""A `--connect` value with one of these prefixes is a Rerun viewer; anything else is Zenoh."""

EXIT_NO_ROBOT = 3
"""`real`/`all`: no Zenoh session, no joint state within --wait, or another controller; or
`--spawn` without a display (could not start, as `taskctl view`)."""

OnTick = Callable[[float, FloatArray, TickResult], None]


class RunArgumentError(TaskctlError):
    """A `taskctl run` argument is invalid (exit 2)."""


class NoViewerError(Exception):
    """`--spawn` asks for a viewer this machine cannot show (exit 3, like `taskctl view`)."""


@dataclass(frozen=True)
class RunResult:
    """Outcome of `run_loop`.

    converged: the last tick met the tolerances; steps: ticks run; position_error [m] and
    orientation_error [rad] (None without alignment) at the final q; q: final joint positions;
    within_limits: q stayed in [lower, upper] at every tick; solve_time_us: median solver time
    per tick; time: simulated seconds; last: the final TickResult.
    """

    converged: bool
    steps: int
    position_error: float
    orientation_error: float | None
    q: FloatArray
    within_limits: bool
    solve_time_us: float
    time: float
    last: TickResult | None


def run_loop(
    controller: Controller,
    sim: SimulatedRobot,
    goal: Goal | None,
    dt: float,
    duration: float,
    on_tick: OnTick | None = None,
) -> RunResult:
    """Tick the controller and step the simulated robot until converged or `duration` [s].

    on_tick(t, q, result) is called after every tick with the simulated time t [s], the q the
    tick saw and its TickResult (for a recorder). The loop stops at the first converged tick
    (that tick's q is the final q); otherwise after ceil(duration/dt) ticks.
    """
    robot = controller.robot
    max_steps = max(1, math.ceil(duration / dt - 1e-9))
    solve_times = np.empty(max_steps)
    within = True
    result: TickResult | None = None
    steps = 0
    t = 0.0
    q = sim.q
    for steps in range(1, max_steps + 1):
        within = within and bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))
        result = controller.tick(q, goal, dt)
        solve_times[steps - 1] = result.solve_time_us
        if on_tick is not None:
            on_tick(t, q, result)
        if result.converged:
            break
        q = sim.step(result.qdot, dt)
        t += dt
    else:
        # the final q has not been evaluated yet: one more (pure) tick for its errors
        within = within and bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))
        result = controller.tick(q, goal, dt)
    if result is None:  # pragma: no cover - max_steps >= 1
        raise TaskctlError("run loop did not tick")
    return RunResult(
        converged=result.converged,
        steps=steps,
        position_error=result.position_error,
        orientation_error=result.orientation_error,
        q=np.array(q),
        within_limits=within,
        solve_time_us=float(np.median(solve_times[:steps])),
        time=t,
        last=result,
    )


def _finite(name: str, values: Sequence[float] | None) -> FloatArray | None:
    if values is None:
        return None
    arr = np.array(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise RunArgumentError(f"{name}: expected finite numbers, got {list(values)}")
    return arr


def goal_from_args(args: argparse.Namespace) -> Goal:
    """Build the Goal of `taskctl run` from --goal, --rpy/--quat and --goal-velocity."""
    position = _finite("--goal", args.goal)
    if position is None:  # pragma: no cover - required by the parser
        raise RunArgumentError("--goal: expected 3 numbers X Y Z [m]")
    quat: FloatArray | None = None
    rpy = _finite("--rpy", args.rpy)
    if rpy is not None:
        quat = rpy_to_quat_xyzw(float(rpy[0]), float(rpy[1]), float(rpy[2]))
    q = _finite("--quat", args.quat)
    if q is not None:
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise RunArgumentError(
                f"--quat: expected a unit quaternion x y z w, got norm {norm:.6g} "
                f"(accepted: 1 ± {QUAT_NORM_TOLERANCE}, then normalised)"
            )
        quat = q / norm
    velocity = _finite("--goal-velocity", args.goal_velocity)
    if velocity is None:
        return Goal(position=position, quat_xyzw=quat)
    return Goal(
        position=position,
        quat_xyzw=quat,
        linear_velocity=velocity[:3].copy(),
        angular_velocity=velocity[3:].copy(),
    )


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise RunArgumentError(f"{name}: expected a positive number of seconds, got {value}")
    return value


def split_connect(values: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """Split `--connect` values into (Zenoh endpoints, Rerun viewer URLs) by their scheme."""
    zenoh_endpoints: list[str] = []
    viewers: list[str] = []
    for value in values or ():
        (viewers if value.startswith(VIEWER_SCHEMES) else zenoh_endpoints).append(value)
    return zenoh_endpoints, viewers


def open_recorder(
    robot: RobotModel, args: argparse.Namespace, mode: str, viewers: Sequence[str]
) -> Any:
    """A record.recording.Recorder for --record/--spawn/--connect URL (and sim/all), or None.

    Modes `sim` and `all` show the session: with no recording flag they spawn the viewer when
    there is a display, and say how to keep the session otherwise.
    """
    from taskctl.record.view import has_display

    if len(viewers) > 1:
        raise RunArgumentError(
            f"--connect: one Rerun viewer URL at most, got {', '.join(viewers)}"
        )
    record = None if args.record is None else Path(args.record)
    spawn = bool(args.spawn)
    if mode in ("sim", "all") and record is None and not spawn and not viewers:
        if has_display():
            spawn = True
        else:
            print(
                f"taskctl run: note: mode {mode!r} shows the session in a viewer, but there is no "
                "display; give --record FILE.rrd or --connect rerun+http://HOST:PORT/proxy "
                "to keep it",
                file=sys.stderr,
            )
            return None
    if record is None and not spawn and not viewers:
        return None
    if spawn and not has_display():
        raise NoViewerError(
            "--spawn: cannot open the viewer: no display (DISPLAY and WAYLAND_DISPLAY are "
            "unset); give --record FILE.rrd and open it elsewhere, or --connect "
            "rerun+http://HOST:PORT/proxy"
        )
    if record is not None and record.suffix == ".rrd":
        try:  # like serve --record: a missing folder is made
            record.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunArgumentError(
                f"--record {record}: cannot create folder {record.parent}: {exc.strerror}"
            ) from exc
    from taskctl.record.recording import Recorder

    try:
        return Recorder(
            robot,
            path=record,
            spawn=spawn,
            connect=viewers[0] if viewers else None,
            recording_name=f"{robot.name} run",
        )
    except TaskctlError:
        raise
    except Exception as exc:  # the viewer could not be spawned, a bad URL
        raise RunArgumentError(f"cannot open the recording: {exc}") from exc


def run_command(args: argparse.Namespace) -> int:
    """Body of `taskctl run`; returns the exit code (0 converged, 1 not, 2 bad input, 3 link)."""
    from taskctl.exit_codes import EXIT_NOT_CONVERGED, EXIT_OK

    dt = _positive("--dt", args.dt)
    duration = _positive("--duration", args.duration)
    wait = _positive("--wait", args.wait)
    goal = goal_from_args(args)
    robot, rf = load_robot(args.robot_file)
    mode = args.mode or rf.mode
    endpoints, viewers = split_connect(args.connect)
    over_zenoh = mode in ("real", "all")
    if not over_zenoh and (endpoints or args.zenoh_config is not None):
        flag = f"--connect {endpoints[0]}" if endpoints else "--zenoh-config"
        raise RunArgumentError(
            f"{flag}: Zenoh settings apply to modes 'real' and 'all', not {mode!r} "
            "(a Rerun viewer URL starts with rerun+http://)"
        )
    options: dict[str, object] = {}
    if args.qp_solver is not None:
        options["qp_solver"] = args.qp_solver
    if getattr(args, "local", False):
        options["global_ik"] = False
    controller = Controller.from_robot_file(
        rf, robot, solver=args.solver, qp=args.qp, dt=dt, **options
    )
    if goal.quat_xyzw is not None and not controller.has_alignment:
        print(
            f"taskctl run: note: {args.robot_file} has no alignment task; the goal orientation "
            "is ignored",
            file=sys.stderr,
        )
    try:
        recorder = open_recorder(robot, args, mode, viewers)
    except NoViewerError as exc:
        print(f"taskctl run: error: {exc}", file=sys.stderr)
        return EXIT_NO_ROBOT
    if recorder is not None:  # which solver (and QP backend) made this recording
        qp_name = f" on {controller.qp_name}" if controller.solver_name == "hqp" else ""
        recorder.log_event(0.0, "INFO", f"solver: {controller.solver_name}{qp_name}")
    try:
        if over_zenoh:
            from taskctl.link.session import LinkSettings

            settings = LinkSettings(
                connect=tuple(endpoints),
                config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
            )
            outcome = run_over_zenoh(
                controller, Path(args.robot_file), goal, dt, duration, wait, settings, recorder
            )
            if isinstance(outcome, str):
                print(f"taskctl run: error: {outcome}", file=sys.stderr)
                return EXIT_NO_ROBOT
            result = outcome
        else:
            on_tick: OnTick | None = None
            if recorder is not None:
                recorder.log_goal(0.0, goal)
                on_tick = recorder.log_tick
            result = run_loop(controller, SimulatedRobot(robot), goal, dt, duration, on_tick)
            if recorder is not None:
                verdict = "converged" if result.converged else "not converged"
                recorder.log_event(result.time, "INFO", f"session ends: {verdict}")
    finally:
        if recorder is not None:
            recorder.close()
    if recorder is not None and recorder.path is not None:
        print(
            f"taskctl run: recording written to {recorder.path} "
            f"(open it with: taskctl view {recorder.path})",
            file=sys.stderr,
        )
    qp = controller.qp_name if controller.solver_name == "hqp" else None
    _print_result(args, robot.name, controller.solver_name, qp, result, wall_clock=over_zenoh)
    return EXIT_OK if result.converged else EXIT_NOT_CONVERGED


def _print_result(
    args: argparse.Namespace,
    robot_name: str,
    solver: str,
    qp: str | None,
    result: RunResult,
    *,
    wall_clock: bool,
) -> None:
    unreachable = result.last is not None and result.last.unreachable
    if args.json:
        print(
            json.dumps(
                {
                    "robot": robot_name,
                    "solver": solver,
                    "qp": qp,
                    "converged": result.converged,
                    "unreachable": unreachable,
                    "steps": result.steps,
                    "time": result.time,
                    "position_error": result.position_error,
                    "orientation_error": result.orientation_error,
                    "q": result.q.tolist(),
                    "within_limits": result.within_limits,
                    "solve_time_us": result.solve_time_us,
                }
            )
        )
        return
    orient = "n/a" if result.orientation_error is None else f"{result.orientation_error:.3g} rad"
    state = "converged" if result.converged else "NOT converged"
    if unreachable:  # at rest as near the goal as the arm gets
        state = f"UNREACHABLE (remaining distance {result.position_error:.3g} m)"
    clock = "wall clock" if wall_clock else "simulated"
    method = solver if qp is None else f"{solver} on {qp}"
    print(
        f"{robot_name}: {state} after {result.steps} steps ({result.time:.3f} s {clock}, "
        f"{method}); position error {result.position_error:.3g} m, "
        f"orientation error {orient}; within limits: {result.within_limits}; "
        f"median solve {result.solve_time_us:.1f} us"
    )
    print("q = " + " ".join(f"{x:.6f}" for x in result.q))


def run_over_zenoh(
    controller: Controller,
    robot_file: Path,
    goal: Goal,
    dt: float,
    duration: float,
    wait: float,
    settings: Any,
    recorder: Any = None,
) -> RunResult | str:
    """Drive the robot over Zenoh to `goal`; return the result, or why it could not start.

    The controller is one robot of `taskctl serve` (taskctl.serve.service.RobotService, ticking at
    1/dt Hz): it declares `taskctl/<robot>/alive/controller`, answers `info`, publishes
    commands and status. It refuses to start when another controller answers `info` for this
    robot. `duration` [s of wall time] counts from the first joint state; `wait` bounds the
    wait for it. At the end (converged, out of time, or SIGINT/SIGTERM) a zero-velocity command
    and a "stopped" status are published.
    """
    from taskctl.link.lease import LeaseHeld, lease_holders
    from taskctl.link.session import Link, robot_keys
    from taskctl.runtime.signals import capture_signals, last_words
    from taskctl.serve.config import ServeConfig
    from taskctl.serve.service import RobotService

    robot = controller.robot
    keys = robot_keys(robot.name)
    rate_hz = 1.0 / dt
    config = ServeConfig(robots=(robot_file,), rate_hz=rate_hz, solver=controller.solver_name)
    stop = threading.Event()
    with capture_signals(stop, "taskctl run"):
        try:
            link = Link.open(settings, "connect", wait_s=wait, stop=stop)
        except LinkError as exc:
            return str(exc)
        with link:
            if link.get(keys.info, timeout_s=min(wait, 2.0)):
                holders = lease_holders(link, robot.name) or ["unknown"]
                return (
                    f"another controller serves {robot.name!r} (it answers {keys.info}; lease "
                    f"holder {holders[0]!r}); stop it before `taskctl run --mode real`"
                )
            tasks_info = [
                {"name": t.name, "gain": t.gain, "weight": t.weight} for t in controller.tasks
            ]
            try:
                service = RobotService(
                    link, robot, controller, config, tasks_info, recorder, lease_kind="run"
                )
            except LeaseHeld as exc:
                return str(exc)
            service.goals.on_payload(encode_goal(goal))

            def stop_now() -> None:  # a second SIGINT: the zero command, then the exit
                service.shutdown()
                link.close()

            with last_words(stop_now):
                return _drive(service, rate_hz, duration, wait, stop, keys.state)


def _drive(
    service: Any, rate_hz: float, duration: float, wait: float, stop: threading.Event, key: str
) -> RunResult | str:
    """Wait for the first joint state, then tick `service` until converged or `duration`."""
    from taskctl.runtime.heap import freeze_startup_heap
    from taskctl.runtime.ticker import Ticker

    robot = service.robot
    deadline = time.perf_counter() + wait
    while service.states.latest()[0] is None:
        if stop.is_set():
            return f"interrupted while waiting for a joint state on {key}"
        if time.perf_counter() > deadline:
            return f"no joint state on {key} within {wait:g} s (is the robot running?)"
        stop.wait(0.01)
    solve_times: list[float] = []
    within = True
    steps = 0
    result: TickResult | None = None
    converged = False
    freeze_startup_heap()
    ticker = Ticker(rate_hz)
    now = started = time.perf_counter()
    try:
        while not stop.is_set():
            service.tick(now)
            service.maybe_status(now)
            report = service.report
            if report.result is not None and report.state in ("tracking", "converged"):
                result = report.result
                q = service.last_q
                steps += 1
                solve_times.append(result.solve_time_us)
                within = within and bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))
                if report.state == "converged":
                    converged = True
                    break
            if now - started >= duration:
                break
            now = ticker.wait()
        verdict = "converged" if converged else "not converged"
        service.event(time.perf_counter(), "INFO", f"session ends: {verdict}")
    finally:
        service.shutdown()
    if result is None or service.last_q is None:
        return f"stopped before a joint state on {key} could be used"
    return RunResult(
        converged=converged,
        steps=steps,
        position_error=result.position_error,
        orientation_error=result.orientation_error,
        q=np.array(service.last_q),
        within_limits=within,
        solve_time_us=float(np.median(solve_times)),
        time=now - started,
        last=result,
    )
