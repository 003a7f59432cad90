"""`taskctl run`: the controller and a simulated robot in one process, until converged."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from taskctl.controller import Controller, TickResult
from taskctl.errors import TaskctlError
from taskctl.messages import Goal
from taskctl.model import load_robot
from taskctl.rotations import rpy_to_quat_xyzw
from taskctl.sim import SimulatedRobot

FloatArray = NDArray[np.float64]

DEFAULT_DT = 0.01
"""Default `--dt` [s]: the simulated tick."""

DEFAULT_DURATION = 30.0
"""Default `--duration` [s] of simulated time: the convergence protocol's budget."""

QUAT_NORM_TOLERANCE = 0.1
"""A --quat whose norm is within 1 ± this is normalised; farther from 1 it is rejected."""

OnTick = Callable[[float, FloatArray, TickResult], None]


class RunArgumentError(TaskctlError):
    """A `taskctl run` argument is invalid (exit 2)."""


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


def run_command(args: argparse.Namespace) -> int:
    """Body of `taskctl run`; returns the exit code (0 converged, 1 not, 2 bad input)."""
    from taskctl.cli import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK

    dt = _positive("--dt", args.dt)
    duration = _positive("--duration", args.duration)
    goal = goal_from_args(args)
    robot, rf = load_robot(args.robot_file)
    mode = args.mode or rf.mode
    source = "--mode" if args.mode else args.robot_file
    if mode in ("real", "all"):
        if args.mode:
            print(
                f"taskctl: error: mode {mode!r} needs the Zenoh link (and the Rerun recorder "
                "for 'all'), which is not available in `taskctl run` yet; use --mode run",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
        print(
            f"taskctl: note: mode {mode!r} (from {source}) is not available in `taskctl run` "
            "yet; running in-process ('run')",
            file=sys.stderr,
        )
    elif mode == "sim":
        print(
            f"taskctl: note: mode 'sim' (from {source}) needs the Rerun recorder, not "
            "available yet; running in-process without a recording ('run')",
            file=sys.stderr,
        )
    options: dict[str, object] = {}
    if args.qp_solver is not None:
        options["qp_solver"] = args.qp_solver
    controller = Controller.from_robot_file(rf, robot, solver=args.solver, dt=dt, **options)
    if goal.quat_xyzw is not None and not controller.has_alignment:
        print(
            f"taskctl: note: {args.robot_file} has no alignment task; the goal orientation "
            "is ignored",
            file=sys.stderr,
        )
    sim = SimulatedRobot(robot)
    result = run_loop(controller, sim, goal, dt, duration)
    if args.json:
        print(
            json.dumps(
                {
                    "robot": robot.name,
                    "solver": controller.solver_name,
                    "converged": result.converged,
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
    else:
        orient = (
            "n/a" if result.orientation_error is None else f"{result.orientation_error:.3g} rad"
        )
        state = "converged" if result.converged else "NOT converged"
        print(
            f"{robot.name}: {state} after {result.steps} steps ({result.time:.3f} s simulated, "
            f"{controller.solver_name}); position error {result.position_error:.3g} m, "
            f"orientation error {orient}; within limits: {result.within_limits}; "
            f"median solve {result.solve_time_us:.1f} us"
        )
        print("q = " + " ".join(f"{x:.6f}" for x in result.q))
    return EXIT_OK if result.converged else EXIT_NOT_CONVERGED
