"""Section 7's obstacle scenario goal by goal, in worker processes (protocol: collision.py).

A goal's run is a GoalRun; `scenario_chunk` runs some goals of one arm (one worker's share);
`run_scenario` deals chunks to a process pool, arms in turn (chunk 1 of every arm, then chunk
2, ...) so a run stopped by its deadline has run about as many goals on every arm, and appends
each finished chunk to a JSON-lines results file (benchmarks.collision_results).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from benchmarks.goals import load_arm, random_goals
from taskctl.control.collision import CollisionLimit, build_collision_limit, obstacles_from_list
from taskctl.control.collision.geometry import CollisionModel
from taskctl.control.controller import Controller
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]

STEP_DT = 0.002
"""Controller tick [s]."""
DURATION = 10.0
"""Simulated time budget per goal [s]."""
GOAL_SALT = 29
"""The scenario's goal set (goal i is the same for every n)."""
PENETRATION_TOLERANCE = 1e-4
"""A tick counts as a collision when a pair is closer than d_s minus this [m]."""
BLOCKED_WITHIN = 1e-3
"""An unconverged run is blocked when it ends with the sphere closer than the damper's aim
(d_s + 1 mm) plus this [m]: pressed against the margin."""
MAX_RADIUS = 0.08
MIN_RADIUS = 0.02
ROOM = 0.01
"""The sphere clears the arm at the start and goal configurations by d_s + ROOM [m]."""
STALL_TICKS = 500
STALL_MOTION = 1e-7


@dataclass(frozen=True)
class GoalRun:
    """One goal of the scenario (distances [m], signed; nan where the goal was skipped).

    radius: the sphere's; path_distance: from the sphere centre to the straight segment from the
    start to the goal end-effector position (the segment passes through the sphere when it is
    below radius); end_clearance: the nearer of the two end points' distances to the sphere's
    surface. min_distance / min_obstacle / min_self: smallest over every tick of every pair /
    the arm-sphere pairs / the self pairs, measured at the simulated robot's q independently of
    the controller's rows; final_obstacle: arm-sphere distance at the last tick;
    obstacle_rows: the sphere came closer than d_i (its rows were active at some tick).
    """

    index: int
    skipped: bool
    radius: float = math.nan
    path_distance: float = math.nan
    end_clearance: float = math.nan
    converged: bool = False
    stalled: bool = False
    blocked: bool = False
    collision: bool = False
    min_distance: float = math.nan
    min_obstacle: float = math.nan
    min_self: float = math.nan
    final_obstacle: float = math.nan
    obstacle_rows: bool = False
    ticks: int = 0
    position_error: float = math.nan
    wall_s: float = math.nan


def segment_distance(point: FloatArray, a: FloatArray, b: FloatArray) -> float:
    """Distance [m] from `point` to the segment a-b."""
    ab = b - a
    s = float(np.clip((point - a) @ ab / (ab @ ab), 0.0, 1.0)) if ab @ ab > 0.0 else 0.0
    return float(np.linalg.norm(point - (a + s * ab)))


class _Probe:
    """Distances of one arm's pairs at a q: all pairs in C++, split into self and obstacle.

    Its own Pinocchio and geometry data: nothing the controller computes is reused.
    """

    def __init__(self, robot: RobotModel, limit: CollisionLimit) -> None:
        self.robot, self.limit = robot, limit
        self.data = robot.model.createData()
        self._gdata: tuple[CollisionModel, pin.GeometryData] | None = None

    def _geometry_data(self, cm: CollisionModel) -> pin.GeometryData:
        if self._gdata is None or self._gdata[0] is not cm:
            gdata = pin.GeometryData(cm.geometry)
            for request in gdata.distanceRequests:
                request.enable_signed_distance = True
            self._gdata = (cm, gdata)
        return self._gdata[1]

    def distances(self, q: FloatArray) -> tuple[float, float]:
        """(smallest self-pair distance, smallest arm-obstacle distance) at q [m]."""
        cm = self.limit.collision_model
        gdata = self._geometry_data(cm)
        pin.framesForwardKinematics(self.robot.model, self.data, q)
        pin.updateGeometryPlacements(self.robot.model, self.data, cm.geometry, gdata)
        pin.computeDistances(cm.geometry, gdata)
        values = [r.min_distance for r in gdata.distanceResults]
        split = cm.self_pairs
        return (
            min(values[:split], default=math.inf),
            min(values[split:], default=math.inf),
        )

    def clearance(self, q: FloatArray, centre: FloatArray) -> float:
        """Distance [m] from `centre` to the arm at q (a point obstacle)."""
        saved = self.limit.collision_model
        probe = [{"name": "probe", "shape": "sphere", "position": centre.tolist(), "radius": 1e-4}]
        self.limit.set_obstacles(obstacles_from_list(probe))
        try:
            return self.distances(q)[1] + 1e-4
        finally:
            self.limit.use(saved)


def run_goal(
    robot: RobotModel,
    controller_for: Callable[[], Controller],
    limit: CollisionLimit,
    probe: _Probe,
    start: FloatArray,
    goal_q: FloatArray,
    goal: Goal,
    index: int,
    duration: float = DURATION,
) -> GoalRun:
    """One goal: place the sphere (or skip), run the controller, measure every tick."""
    t0 = time.perf_counter()
    data = probe.data
    pin.framesForwardKinematics(robot.model, data, goal_q)
    target = np.array(data.oMf[robot.end_effector_id].translation)
    centre = (start + target) / 2.0
    room = min(probe.clearance(robot.initial_q, centre), probe.clearance(goal_q, centre))
    d_s = limit.safety_distance
    radius = min(MAX_RADIUS, room - d_s - ROOM)
    if radius < MIN_RADIUS:
        return GoalRun(index, skipped=True, wall_s=time.perf_counter() - t0)
    path = segment_distance(centre, start, target)
    ends = min(float(np.linalg.norm(p - centre)) for p in (start, target)) - radius
    sphere = {"name": "wall", "shape": "sphere", "position": centre.tolist(), "radius": radius}
    limit.set_obstacles(obstacles_from_list([sphere]))
    controller = controller_for()
    sim = SimulatedRobot(robot, robot.initial_q)
    lowest_self = lowest_obstacle = math.inf
    still = ticks = 0
    budget = round(duration / STEP_DT)
    converged = stalled = False
    position_error = math.nan
    obstacle_d = math.inf
    try:
        while ticks < budget:
            ticks += 1
            result = controller.tick(sim.q, goal, STEP_DT)
            position_error = result.position_error
            before = sim.q.copy()
            sim.step(result.qdot, STEP_DT)
            self_d, obstacle_d = probe.distances(sim.q)
            lowest_self = min(lowest_self, self_d)
            lowest_obstacle = min(lowest_obstacle, obstacle_d)
            if result.converged:
                converged = True
                break
            still = still + 1 if np.abs(sim.q - before).max() < STALL_MOTION else 0
            if still >= STALL_TICKS:
                stalled = True
                break
    finally:
        controller.close()
    lowest = min(lowest_self, lowest_obstacle)
    aim = d_s + 1e-3
    return GoalRun(
        index,
        skipped=False,
        radius=radius,
        path_distance=path,
        end_clearance=ends,
        converged=converged,
        stalled=stalled,
        blocked=not converged and obstacle_d < aim + BLOCKED_WITHIN,
        collision=lowest < d_s - PENETRATION_TOLERANCE,
        min_distance=lowest,
        min_obstacle=lowest_obstacle,
        min_self=lowest_self,
        final_obstacle=obstacle_d,
        obstacle_rows=lowest_obstacle < limit.detection_distance,
        ticks=ticks,
        position_error=position_error,
        wall_s=time.perf_counter() - t0,
    )


def scenario_chunk(
    arm: str,
    indices: Sequence[int],
    n_goals: int,
    deadline: float = math.inf,
    duration: float = DURATION,
) -> list[GoalRun]:
    """Goals `indices` of arm's n_goals set (a worker's share); none starts after `deadline`."""
    robot, rf = load_arm(arm)
    limit = build_collision_limit(robot, rf)
    probe = _Probe(robot, limit)
    pin.framesForwardKinematics(robot.model, probe.data, robot.initial_q)
    start = np.array(probe.data.oMf[robot.end_effector_id].translation)
    goals = random_goals(robot, n_goals, salt=GOAL_SALT)

    def controller_for() -> Controller:
        return Controller.from_robot_file(rf, robot, collision=limit, dt=STEP_DT)

    out: list[GoalRun] = []
    for i in indices:
        if time.time() >= deadline:
            break
        g = goals[i]
        out.append(run_goal(robot, controller_for, limit, probe, start, g.q, g.goal, i, duration))
    return out


def plan_chunks(
    arms: Sequence[str], n_goals: int, chunk: int, done: dict[str, set[int]]
) -> list[tuple[str, list[int]]]:
    """Chunks of goal indices not in `done`, arms in turn."""
    todo = {a: sorted(set(range(n_goals)) - done.get(a, set())) for a in arms}
    jobs: list[tuple[str, list[int]]] = []
    for s in range(0, n_goals, chunk):
        for a in arms:
            if todo[a][s : s + chunk]:
                jobs.append((a, todo[a][s : s + chunk]))
    return jobs


def _log(text: str) -> None:
    print(f"[collision {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def run_scenario(
    arms: Sequence[str],
    n_goals: int,
    *,
    workers: int,
    chunk: int,
    done: dict[str, set[int]],
    finished: Callable[[str, list[GoalRun]], None],
    deadline: float = math.inf,
    duration: float = DURATION,
) -> None:
    """Every arm's goals not in `done`, chunk by chunk; `finished(arm, runs)` per chunk."""
    jobs = plan_chunks(arms, n_goals, chunk, done)
    _log(f"{len(jobs)} chunks of up to {chunk} goals, {workers} workers")
    if workers <= 1:
        for arm, idx in jobs:
            finished(arm, scenario_chunk(arm, idx, n_goals, deadline, duration))
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures: dict[Future[list[GoalRun]], str] = {
            pool.submit(scenario_chunk, arm, idx, n_goals, deadline, duration): arm
            for arm, idx in jobs
        }
        for fut in as_completed(futures):
            finished(futures[fut], fut.result())


__all__ = [
    "GoalRun",
    "plan_chunks",
    "run_goal",
    "run_scenario",
    "scenario_chunk",
    "segment_distance",
]
