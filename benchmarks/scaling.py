"""Section 4: step time against the number of joints and the number of priority levels.

Joints: synthetic standard-DH chains of n revolute joints (alternating ±90° twists, total
reach about 1.3 m), built as RobotFile objects in code and emitted with urdf_gen, with the
arms' task stack (distance, alignment, posture); taskctl hqp's Controller.tick against Pink +
daqp, each in its own closed loop toward the same random reachable goals.

Levels: the robot file format (and so the Controller) knows three tasks: distance, alignment,
posture. Levels 1-3 are those; levels 4-6 add position tasks on intermediate links, built
through taskctl's Stack API (Configuration.update + HqpSolver.solve on the task levels + the
same limits + integration), all on a 20-joint chain so the extra levels have room. Pink gets
the same tasks as costs in one QP (no priorities).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from benchmarks.goals import PoseGoal, random_goals
from benchmarks.stats import Summary
from benchmarks.step import STEP_DT, Loop, MethodTiming, OursLoop, PinkLoop, timed_loops
from taskctl.control.limits import Limit
from taskctl.control.solvers import make_solver
from taskctl.control.solvers.assemble import build_problem
from taskctl.control.spec import build_limits
from taskctl.control.tasks import AlignmentTask, PositionTask, PostureTask, Task
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.robot_file import DhParameters, JointSpec, RobotFile, TaskSpec

FloatArray = NDArray[np.float64]

JOINT_COUNTS = (3, 6, 10, 20, 35, 50)
LEVEL_CHAIN = 20
"""Joints of the chain used for the levels sweep."""

ARM_TASKS = (
    TaskSpec("distance", 1.0),
    TaskSpec("alignment", 1.0),
    TaskSpec("posture", 0.1, weight=0.1),
)


def synthetic_chain(n: int, tasks: tuple[TaskSpec, ...] = ARM_TASKS) -> RobotFile:
    """An n-joint revolute standard-DH chain as a RobotFile (no file on disk)."""
    if n < 1:
        raise ValueError(f"a chain needs at least 1 joint, got {n}")
    seg = 2.0 / n
    joints = []
    for i in range(n):
        joints.append(
            JointSpec(
                name=f"j{i + 1}",
                type="revolute",
                dh=DhParameters(
                    theta=0.35 * (-1.0) ** i + 0.1,
                    d=seg if i % 2 == 0 else 0.0,
                    a=0.15 * seg,
                    alpha=math.pi / 2 if i % 2 == 0 else -math.pi / 2,
                ),
                lower=-2.8,
                upper=2.8,
                velocity_limit=2.0,
            )
        )
    return RobotFile(
        path=Path(f"<synthetic chain{n}>"),
        name=f"chain{n}",
        joints=tuple(joints),
        end_effector=DhParameters(0.0, 0.05, 0.0, 0.0),
        tasks=tasks,
        mode="run",
    )


def chain_model(n: int) -> tuple[RobotModel, RobotFile]:
    """The chain's RobotFile and its model (URDF emitted by urdf_gen, built by Pinocchio)."""
    rf = synthetic_chain(n)
    return RobotModel.from_robot_file(rf), rf


@dataclass
class ScalingPoint:
    """Ours and the peer at one x (joints or levels)."""

    x: int
    ours: Summary
    peer: Summary
    label: str = ""


def joints_sweep(
    counts: tuple[int, ...] = JOINT_COUNTS, *, steps: int, switch_every: int = 250
) -> list[ScalingPoint]:
    """Time taskctl hqp and Pink + daqp on each chain."""
    points: list[ScalingPoint] = []
    for n in counts:
        robot, rf = chain_model(n)
        goals = random_goals(robot, 8, salt=3)
        loops: list[Loop] = [OursLoop(robot, rf, solver="hqp"), PinkLoop(robot, solver="daqp")]
        ours, peer = timed_loops(loops, goals, steps=steps, switch_every=switch_every)
        points.append(ScalingPoint(n, ours.summary, peer.summary, f"{n} joints"))
    return points


# --- levels -------------------------------------------------------------------------------------


def _level_frames(robot: RobotModel) -> list[str]:
    n = robot.nq
    return [f"link{max(1, (3 * n) // 4)}", f"link{max(1, n // 2)}", f"link{max(1, n // 4)}"]


LEVEL_NAMES = (
    "distance",
    "+ alignment",
    "+ posture",
    "+ position of link 3n/4",
    "+ position of link n/2",
    "+ position of link n/4",
)


class StackLoop:
    """taskctl's solver seam with k levels: update, build_problem, solve, integrate (timed)."""

    def __init__(self, robot: RobotModel, levels: int, dt: float = STEP_DT) -> None:
        self.name = f"taskctl hqp, {levels} levels"
        self.robot = robot
        self.dt = dt
        self.cfg = Configuration(robot)
        self.solver = make_solver("hqp")
        self.limits: list[Limit] = build_limits(robot)
        frame = robot.end_effector_frame
        self.distance = PositionTask(frame, gain=1.0)
        self.alignment = AlignmentTask(frame, gain=1.0)
        self.posture = PostureTask(robot.rest_q, gain=0.1, weight=0.1)
        self.extra = [PositionTask(f, name=f"pos_{f}", gain=1.0) for f in _level_frames(robot)]
        self._frame_ids = [robot.frame_id(f) for f in _level_frames(robot)]
        order: list[Task] = [self.distance]
        if levels >= 2:
            order.append(self.alignment)
        order += self.extra[: max(0, levels - 3)]
        if levels >= 3:
            order.append(self.posture)
        self.levels: list[list[Task]] = [[t] for t in order]
        self.sim = SimulatedRobot(robot)
        self.q = self.sim.q

    def set_goal(self, goal: PoseGoal) -> None:
        """Targets: the goal pose, and the goal configuration's link positions."""
        self.distance.set_target(np.array(goal.pose.translation))
        self.alignment.set_target(np.array(goal.pose.rotation))
        data = self.robot.model.createData()
        pin.framesForwardKinematics(self.robot.model, data, goal.q)
        for task, fid in zip(self.extra, self._frame_ids, strict=True):
            task.set_target(np.array(data.oMf[fid].translation))

    def step(self) -> int:
        """FK + Jacobians, assembly + every level, integration: timed."""
        t0 = time.perf_counter_ns()
        self.cfg.update(self.q)
        sol = self.solver.solve(build_problem(self.cfg, self.levels, self.limits, self.dt))
        np.clip(self.q + sol.dq * self.dt, self.robot.lower, self.robot.upper)
        t1 = time.perf_counter_ns()
        self.q = self.sim.step(sol.dq, self.dt)
        return t1 - t0

    def limit_active(self) -> bool:
        """Not tracked here."""
        return False


class PinkTasksLoop:
    """Pink + daqp with the same tasks as StackLoop's k levels, as costs of one QP."""

    def __init__(self, robot: RobotModel, levels: int, dt: float = STEP_DT) -> None:
        import pink
        from pink.tasks import FrameTask
        from pink.tasks import PostureTask as PinkPosture

        self.name = f"Pink + daqp, {levels} tasks"
        self.pink: Any = pink
        self.robot = robot
        self.dt = dt
        frame = robot.end_effector_frame
        self.ee = FrameTask(frame, position_cost=1.0, orientation_cost=1.0 if levels >= 2 else 0.0)
        frames = _level_frames(robot)[: max(0, levels - 3)]
        self.extra = [FrameTask(f, position_cost=1.0, orientation_cost=0.0) for f in frames]
        self._frame_ids = [robot.frame_id(f) for f in frames]
        self.tasks: list[Any] = [self.ee, *self.extra]
        if levels >= 3:
            posture = PinkPosture(cost=1e-3)
            posture.set_target(robot.rest_q)
            self.tasks.append(posture)
        self.data = robot.model.createData()
        self.configuration = pink.Configuration(robot.model, self.data, robot.initial_q.copy())

    def set_goal(self, goal: PoseGoal) -> None:
        """Same targets as StackLoop."""
        self.ee.set_target(goal.pose)
        data = self.robot.model.createData()
        pin.framesForwardKinematics(self.robot.model, data, goal.q)
        for task, fid in zip(self.extra, self._frame_ids, strict=True):
            task.set_target(pin.SE3(np.eye(3), np.array(data.oMf[fid].translation)))

    def step(self) -> int:
        """solve_ik + integrate_inplace, timed."""
        t0 = time.perf_counter_ns()
        v = self.pink.solve_ik(
            self.configuration, self.tasks, self.dt, solver="daqp", safety_break=False
        )
        self.configuration.integrate_inplace(v, self.dt)
        return time.perf_counter_ns() - t0

    def limit_active(self) -> bool:
        """Not tracked here."""
        return False


def levels_sweep(
    *, steps: int, chain: int = LEVEL_CHAIN, switch_every: int = 250
) -> list[ScalingPoint]:
    """Time taskctl hqp (Stack API) and Pink + daqp for 1..6 levels on one chain."""
    robot, _ = chain_model(chain)
    goals = random_goals(robot, 8, salt=4)
    points: list[ScalingPoint] = []
    for k in range(1, 7):
        loops: list[Loop] = [StackLoop(robot, k), PinkTasksLoop(robot, k)]
        timings: list[MethodTiming] = timed_loops(
            loops, goals, steps=steps, switch_every=switch_every
        )
        ours, peer = timings
        points.append(ScalingPoint(k, ours.summary, peer.summary, LEVEL_NAMES[k - 1]))
    return points


SweepFn = Callable[..., list[ScalingPoint]]
