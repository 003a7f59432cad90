"""Section 3: convergence on the same random reachable full-pose goals, taskctl against Pink.

Protocol: from the robot file's initial configuration, for each goal (the end-effector pose of
a random in-limit configuration, fixed seed), run up to `duration` s of simulated time at `dt`;
converged = position error < 1e-4 m and orientation error < 1e-3 rad. Steps count ticks up to
and including the first tick that sees the goal met (as `taskctl run` counts them).

taskctl: Controller.tick + SimulatedRobot (taskctl.cli.run.run_loop), the robot file's tasks.
Pink: solve_ik with daqp (frame task, cost 1 on position and orientation, gain 1, + posture
cost 1e-3) and its default configuration and velocity limits, integrated in place.
A run that stalls (no joint moved more than STALL_MOTION over STALL_STEPS ticks: a fixed point
of the deterministic loop, typically pinned at joint limits or a local minimum) is stopped
and counted as not converged: at that creep rate the remaining simulated time moves the arm by
less than 1e-8 rad, so the outcome cannot change (the runs that keep moving use all 30 s).
Note the gains differ in meaning: taskctl's task gain is [1/s] (time constant 1 s), Pink's
gain 1 corrects the whole error in one step (bounded by the velocity limits); steps to
converge therefore reflect the gain conventions as much as the methods.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np
from numpy.typing import NDArray

from benchmarks.goals import PoseGoal, load_arm, random_goals
from benchmarks.step import quiet_peer
from taskctl.control.controller import Controller
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]

CONV_DT = 0.01
"""Simulated tick [s] of the convergence protocol."""
CONV_DURATION = 30.0
"""Simulated time budget [s] per goal."""
POSITION_TOL = 1e-4
ORIENTATION_TOL = 1e-3
METHODS = ("taskctl hqp", "Pink + daqp")
STALL_STEPS = 200
"""Ticks (2 s at dt 0.01) over which a run must move to count as still going."""
STALL_MOTION = 1e-9
"""[rad or m]: the largest joint motion over STALL_STEPS ticks that counts as stalled."""
GOAL_SALT = 0
"""The convergence goal set (the step section uses salt 1: a different set)."""


@dataclass(frozen=True)
class GoalOutcome:
    """One goal's outcome: converged, steps taken, final position [m] / orientation [rad] error."""

    index: int
    converged: bool
    steps: int
    position_error: float
    orientation_error: float
    stalled: bool = False


@dataclass
class ConvergenceResult:
    """Outcomes of one method on one arm's goal set."""

    arm: str
    method: str
    outcomes: list[GoalOutcome]
    wall_s: float
    rate: float = field(init=False)
    steps_median: float = field(init=False)
    steps_p90: float = field(init=False)

    def __post_init__(self) -> None:
        n = len(self.outcomes)
        conv = [o.steps for o in self.outcomes if o.converged]
        self.rate = len(conv) / n if n else math.nan
        self.steps_median = float(np.median(conv)) if conv else math.nan
        self.steps_p90 = float(np.percentile(conv, 90)) if conv else math.nan

    @property
    def failed(self) -> list[int]:
        """Indices of the goals not converged."""
        return [o.index for o in self.outcomes if not o.converged]


class _Stall:
    """Detects a run whose q has stopped changing (see STALL_STEPS, STALL_MOTION)."""

    def __init__(self, q: FloatArray) -> None:
        self.ref = np.array(q)

    def check(self, step: int, q: FloatArray) -> bool:
        if step % STALL_STEPS:
            return False
        stalled = float(np.max(np.abs(np.asarray(q) - self.ref))) < STALL_MOTION
        self.ref = np.array(q)
        return stalled


def _ours(
    arm: str, goals: list[tuple[int, PoseGoal]], dt: float, duration: float
) -> list[GoalOutcome]:
    robot, rf = load_arm(arm)
    sim = SimulatedRobot(robot)
    max_steps = max(1, math.ceil(duration / dt - 1e-9))
    out: list[GoalOutcome] = []
    for index, pg in goals:
        controller = Controller.from_robot_file(rf, robot, solver="hqp", dt=dt)
        goal = pg.goal
        sim.reset(robot.initial_q)
        q = sim.q
        stall = _Stall(q)
        stalled = False
        steps = 0
        result = None
        for steps in range(1, max_steps + 1):  # as taskctl.cli.run.run_loop, plus the stall stop
            result = controller.tick(q, goal, dt)
            if result.converged:
                break
            q = sim.step(result.qdot, dt)
            if stall.check(steps, q):
                stalled = True
                break
        else:
            result = controller.tick(q, goal, dt)  # the errors at the final q
        if result is None:  # pragma: no cover - max_steps >= 1
            raise RuntimeError("no tick ran")
        if stalled:
            result = controller.tick(q, goal, dt)
        oe = math.nan if result.orientation_error is None else result.orientation_error
        out.append(GoalOutcome(index, result.converged, steps, result.position_error, oe, stalled))
    return out


def _pink(
    arm: str, goals: list[tuple[int, PoseGoal]], dt: float, duration: float
) -> list[GoalOutcome]:
    from benchmarks.peer_pink import PinkStepper

    robot, _ = load_arm(arm)
    stepper = PinkStepper(robot, solver="daqp")
    max_steps = max(1, math.ceil(duration / dt - 1e-9))
    out: list[GoalOutcome] = []
    with quiet_peer():
        for index, pg in goals:
            stepper.reset(robot.initial_q)
            stepper.set_goal(pg.pose)
            stall = _Stall(robot.initial_q)
            converged = stalled = False
            pe = oe = math.nan
            steps = 0
            for steps in range(1, max_steps + 1):
                pe, oe = stepper.errors(pg.pose)
                if pe < POSITION_TOL and oe < ORIENTATION_TOL:
                    converged = True
                    break
                if steps < max_steps:
                    q = stepper.step(dt)
                    if stall.check(steps, q):
                        stalled = True
                        pe, oe = stepper.errors(pg.pose)
                        break
            out.append(GoalOutcome(index, converged, steps, pe, oe, stalled))
    return out


def run_chunk(
    arm: str, method: str, indices: list[int], n_goals: int, dt: float, duration: float
) -> list[GoalOutcome]:
    """Run `method` on goals `indices` of arm's n_goals set (a worker's share)."""
    robot, _ = load_arm(arm)
    all_goals = random_goals(robot, n_goals, salt=GOAL_SALT)
    goals = [(i, all_goals[i]) for i in indices]
    if method == "taskctl hqp":
        return _ours(arm, goals, dt, duration)
    if method == "Pink + daqp":
        return _pink(arm, goals, dt, duration)
    raise ValueError(f"unknown convergence method {method!r}; methods: {list(METHODS)}")


def convergence(
    arms: list[str],
    n_goals: int,
    *,
    workers: int = 2,
    dt: float = CONV_DT,
    duration: float = CONV_DURATION,
    chunk: int = 10,
    methods: tuple[str, ...] = METHODS,
) -> list[ConvergenceResult]:
    """Every method on every arm's n_goals goals, spread over `workers` processes (untimed)."""
    jobs = [
        (arm, method, list(range(s, min(n_goals, s + chunk))))
        for arm in arms
        for method in methods
        for s in range(0, n_goals, chunk)
    ]
    outcomes: dict[tuple[str, str], list[GoalOutcome]] = {
        (a, m): [] for a in arms for m in methods
    }
    wall: dict[tuple[str, str], float] = {k: 0.0 for k in outcomes}
    if workers <= 1:
        for arm, method, idx in jobs:
            t0 = time.perf_counter()
            outcomes[arm, method] += run_chunk(arm, method, idx, n_goals, dt, duration)
            wall[arm, method] += time.perf_counter() - t0
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [
                (arm, method, pool.submit(run_chunk, arm, method, idx, n_goals, dt, duration))
                for arm, method, idx in jobs
            ]
            for arm, method, fut in futures:
                outcomes[arm, method] += fut.result()
    return [
        ConvergenceResult(
            arm=a,
            method=m,
            outcomes=sorted(outcomes[a, m], key=lambda o: o.index),
            wall_s=wall[a, m],
        )
        for a in arms
        for m in methods
    ]


def main() -> None:
    """`python -m benchmarks.convergence`: the section alone, one line per arm and method."""
    import argparse

    from benchmarks.goals import CONVERGENCE_ARMS

    p = argparse.ArgumentParser(prog="python -m benchmarks.convergence", description=__doc__)
    p.add_argument("--arms", nargs="+", choices=list(CONVERGENCE_ARMS), default=None)
    p.add_argument("--goals", type=int, default=200, help="goals per arm (default 200)")
    p.add_argument("--workers", type=int, default=2, choices=(1, 2))
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    args = p.parse_args()
    arms = args.arms or list(CONVERGENCE_ARMS)
    for r in convergence(arms, args.goals, workers=args.workers, methods=tuple(args.methods)):
        print(
            f"{r.arm:9s} {r.method:12s} converged {r.rate:6.1%} of {len(r.outcomes)}"
            f"  steps median {r.steps_median:.0f} p90 {r.steps_p90:.0f}  failed {r.failed}",
            flush=True,
        )


if __name__ == "__main__":
    main()
