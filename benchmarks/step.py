"""Section 1: one full controller step, taskctl against Pink, timed in the same run.

Every method runs its own closed loop (the controller, then a kinematic robot) from the robot
file's initial configuration toward the same sequence of random reachable goals, switching goal
every `switch_every` steps, so that joint limits sometimes activate. Methods are interleaved in
blocks of `block` steps, so a load spike on the shared machine hits every method alike.

taskctl's step is `Controller.tick` (FK + Jacobians + task assembly + every QP level +
integration into q_next; the fused tick of taskctl/control/_tick.c, and once more with
`fused=False`, the general tick through the solver seam); the simulated
robot's step is not timed. Pink's step is
`pink.solve_ik` + `Configuration.integrate_inplace` (which recomputes FK + Jacobians).
"""

from __future__ import annotations

import gc
import logging
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from benchmarks.goals import PoseGoal, load_arm, random_goals
from benchmarks.stats import Summary, ns_to_us, summarize
from taskctl.control.controller import Controller
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]

STEP_DT = 0.002
"""Controller period [s] of the step benchmark (the Controller's default, 500 Hz)."""


class Loop(Protocol):
    """One method's closed loop: set a goal, then take timed steps."""

    name: str

    def set_goal(self, goal: PoseGoal) -> None:
        """Aim at `goal`."""

    def step(self) -> int:
        """One step; returns its duration [ns]."""

    def limit_active(self) -> bool:
        """True when the last step had a joint limit active (False if unknown)."""


class OursLoop:
    """taskctl's Controller.tick on a SimulatedRobot."""

    def __init__(
        self,
        robot: RobotModel,
        rf: RobotFile,
        *,
        solver: str = "hqp",
        qp: str = "daqp",
        qp_solver: str | None = None,
        dt: float = STEP_DT,
        name: str | None = None,
        fused: bool = True,
    ) -> None:
        self.name = name or f"taskctl {solver}"
        self.controller = Controller.from_robot_file(
            rf, robot, solver=solver, qp=qp, dt=dt, qp_solver=qp_solver, fused=fused
        )
        self.sim = SimulatedRobot(robot)
        self.dt = dt
        self.q = self.sim.q
        self.goal: Goal | None = None
        self._active = False
        self.found_failures = 0

    def set_goal(self, goal: PoseGoal) -> None:
        """Aim at `goal` (position and orientation)."""
        self.goal = goal.goal

    def step(self) -> int:
        """Controller.tick timed; then the simulated robot integrates q̇ (untimed)."""
        t0 = time.perf_counter_ns()
        result = self.controller.tick(self.q, self.goal, self.dt)
        t1 = time.perf_counter_ns()
        self._active = bool(np.any(result.active_limits))
        if not result.found:
            self.found_failures += 1
        self.q = self.sim.step(result.qdot, self.dt)
        return t1 - t0

    def limit_active(self) -> bool:
        """Whether the last tick reported an active joint limit."""
        return self._active


class PinkLoop:
    """Pink's solve_ik + integrate_inplace (benchmarks.peer_pink.PinkStepper)."""

    def __init__(self, robot: RobotModel, *, solver: str, dt: float = STEP_DT) -> None:
        from benchmarks.peer_pink import PinkStepper

        self.name = f"Pink + {solver}"
        self.stepper = PinkStepper(robot, solver=solver)
        self.robot = robot
        self.dt = dt
        self._margin = 0.02

    def set_goal(self, goal: PoseGoal) -> None:
        """Aim at `goal`'s pose."""
        self.stepper.set_goal(goal.pose)

    def step(self) -> int:
        """One Pink step, timed."""
        t0 = time.perf_counter_ns()
        self.stepper.step(self.dt)
        return time.perf_counter_ns() - t0

    def limit_active(self) -> bool:
        """Whether q is within 0.02 rad of a limit (what taskctl reports as active)."""
        q = np.asarray(self.stepper.configuration.q)
        return bool(np.any((q - self.robot.lower < 0.02) | (self.robot.upper - q < 0.02)))


@contextmanager
def quiet_peer() -> Iterator[None]:
    """Silence Pink's per-step logging (limit warnings) and qpsolvers' sparse warnings."""
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        root.setLevel(level)


@dataclass
class MethodTiming:
    """Step times of one method on one robot."""

    method: str
    robot: str
    samples_us: FloatArray
    limit_fraction: float
    summary: Summary = field(init=False)

    def __post_init__(self) -> None:
        self.summary = summarize(self.samples_us)


def timed_loops(
    loops: list[Loop],
    goals: list[PoseGoal],
    *,
    steps: int,
    switch_every: int,
    block: int = 250,
    warmup: int = 30,
) -> list[MethodTiming]:
    """Run every loop for `steps` timed steps, interleaved in blocks; goals switch together."""
    samples = {lp.name: np.empty(steps, dtype=np.int64) for lp in loops}
    active = {lp.name: 0 for lp in loops}
    counters = {lp.name: 0 for lp in loops}
    with quiet_peer():
        for lp in loops:  # warm up (first OSQP setup, caches), then start the real sequence
            lp.set_goal(goals[-1])
            for _ in range(warmup):
                lp.step()
            lp.set_goal(goals[0])
        gc.collect()
        done = 0
        while done < steps:
            n = min(block, steps - done)
            for lp in loops:
                out = samples[lp.name]
                k = counters[lp.name]
                for i in range(k, k + n):
                    if i % switch_every == 0:
                        lp.set_goal(goals[(i // switch_every) % len(goals)])
                    out[i] = lp.step()
                    active[lp.name] += lp.limit_active()
                counters[lp.name] = k + n
            done += n
    robot_name = ""
    return [
        MethodTiming(
            method=lp.name,
            robot=robot_name,
            samples_us=ns_to_us(samples[lp.name]),
            limit_fraction=active[lp.name] / steps,
        )
        for lp in loops
    ]


MethodFactory = Callable[[RobotModel, RobotFile], Loop]

METHODS: dict[str, MethodFactory] = {
    "taskctl hqp": lambda robot, rf: OursLoop(robot, rf, solver="hqp"),
    "taskctl hqp (osqp)": lambda robot, rf: OursLoop(
        robot, rf, solver="hqp", qp="osqp", name="taskctl hqp (osqp)"
    ),
    "taskctl hqp (kernel)": lambda robot, rf: OursLoop(
        robot, rf, solver="hqp", qp="kernel", name="taskctl hqp (kernel)"
    ),
    "taskctl hqp (kernel, general tick)": lambda robot, rf: OursLoop(
        robot, rf, qp="kernel", name="taskctl hqp (kernel, general tick)", fused=False
    ),
    "taskctl hqp (daqp, general tick)": lambda robot, rf: OursLoop(
        robot, rf, qp="daqp", name="taskctl hqp (daqp, general tick)", fused=False
    ),
    "taskctl hqp (osqp, general tick)": lambda robot, rf: OursLoop(
        robot, rf, qp="osqp", name="taskctl hqp (osqp, general tick)", fused=False
    ),
    "taskctl weighted (daqp)": lambda robot, rf: OursLoop(
        robot, rf, solver="weighted", qp_solver="daqp", name="taskctl weighted (daqp)"
    ),
    "taskctl weighted (osqp)": lambda robot, rf: OursLoop(
        robot, rf, solver="weighted", qp_solver="osqp", name="taskctl weighted (osqp)"
    ),
    "taskctl pinv": lambda robot, rf: OursLoop(robot, rf, solver="pinv"),
    "Pink + daqp": lambda robot, rf: PinkLoop(robot, solver="daqp"),
    "Pink + osqp": lambda robot, rf: PinkLoop(robot, solver="osqp"),
}
"""Every method of the step section; 'taskctl hqp' is ours, the Pink ones are the peer."""


def bench_robot(
    name: str,
    *,
    steps: int,
    switch_every: int = 500,
    n_goals: int = 8,
    methods: list[str] | None = None,
) -> list[MethodTiming]:
    """Time every method on arm `name` (see goals.ARMS)."""
    robot, rf = load_arm(name)
    goals = random_goals(robot, n_goals, salt=1)
    loops = [METHODS[m](robot, rf) for m in (methods or list(METHODS))]
    out = timed_loops(loops, goals, steps=steps, switch_every=switch_every)
    for m in out:
        m.robot = name
    return out
