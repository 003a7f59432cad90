"""Section 7: collision avoidance — step time with self-collision on, and obstacle scenarios.

Step: `Controller.tick` with and without the collision limit (self-collision, every pair of
the robot file checked each tick), on the same closed loop toward random reachable goals as
section 1 (a new goal every `switch_every` steps, dt = 2 ms), interleaved in blocks so a load
spike hits both alike; the stall recovery (global IK) is off in both, so only steps are timed.

Scenario: for each of `n` random reachable goals (the poses of random in-limit q), a sphere is
put between the start and the goal end-effector positions (centre at the midpoint, radius up
to 8 cm, shrunk so that it clears the arm at the start and at the goal configuration by d_s +
1 cm; goals where that leaves less than 2 cm are skipped and counted). The controller (robot
file tasks, collision on, the stall recovery on: it may lead the arm around the sphere in
joint space, under the same rows) runs from the initial configuration for up to `duration` s
of simulated time. Every tick every checked pair's distance is measured independently of the
controller's rows (Pinocchio's computeDistances over all pairs at the simulated robot's q): a
collision is a tick with a pair below d_s − 0.1 mm. Converged: position error < 1e-4 m and
orientation error < 1e-3 rad (as section 3); a run that stalls (no joint moving more than
1e-7 rad over 500 ticks) is stopped.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from benchmarks.goals import load_arm, random_goals
from benchmarks.stats import Summary, ns_to_us, summarize
from taskctl.control.collision import CollisionLimit, build_collision_limit, obstacles_from_list
from taskctl.control.controller import Controller
from taskctl.model.robot_model import RobotModel
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]

STEP_DT = 0.002
PENETRATION_TOLERANCE = 1e-4
"""A tick counts as a collision when a pair is closer than d_s minus this [m]."""
STALL_TICKS = 500
STALL_MOTION = 1e-7


@dataclass(frozen=True)
class CollisionTiming:
    """Step times of one arm with and without self-collision, and how many rows it had."""

    robot: str
    pairs: int
    off: Summary
    on: Summary
    rows_mean: float
    ticks_with_rows: float


@dataclass(frozen=True)
class ScenarioResult:
    """The obstacle scenario of one arm."""

    robot: str
    goals: int
    skipped: int
    converged: int
    collisions: int
    min_distance: float
    steps_median: float
    wall_s: float


def _interleaved(
    robot: RobotModel,
    loops: dict[str, Controller],
    steps: int,
    switch_every: int,
    block: int,
    rows: list[int],
) -> dict[str, list[int]]:
    goals = random_goals(robot, steps // switch_every + 1, salt=17)
    sims = {name: SimulatedRobot(robot, robot.initial_q) for name in loops}
    times: dict[str, list[int]] = {name: [] for name in loops}
    for start in range(0, steps, block):
        for name, controller in loops.items():
            sim = sims[name]
            for i in range(start, min(start + block, steps)):
                goal = goals[i // switch_every].goal
                t0 = time.perf_counter_ns()
                result = controller.tick(sim.q, goal, STEP_DT)
                times[name].append(time.perf_counter_ns() - t0)
                if controller.collision is not None:
                    rows.append(controller.collision.rows_last)
                sim.step(result.qdot, STEP_DT)
    return times


def bench_collision_step(
    arm: str, *, steps: int = 2000, switch_every: int = 500, block: int = 250
) -> CollisionTiming:
    """Tick times with self-collision off and on (same goals, interleaved blocks)."""
    robot, rf = load_arm(arm)
    limit = build_collision_limit(robot, rf)
    rows: list[int] = []
    on = Controller.from_robot_file(rf, robot, collision=limit, dt=STEP_DT, global_ik=False)
    off = Controller.from_robot_file(rf, robot, dt=STEP_DT, global_ik=False)
    try:
        times = _interleaved(robot, {"off": off, "on": on}, steps, switch_every, block, rows)
    finally:
        on.close()
        off.close()
    counts = np.array(rows, dtype=float)
    return CollisionTiming(
        robot=arm,
        pairs=len(limit.collision_model.pairs),
        off=summarize(ns_to_us(times["off"])),
        on=summarize(ns_to_us(times["on"])),
        rows_mean=float(counts.mean()) if counts.size else 0.0,
        ticks_with_rows=float((counts > 0).mean()) if counts.size else 0.0,
    )


def _min_distance(
    limit: CollisionLimit, robot: RobotModel, data: pin.Data, q: FloatArray
) -> float:
    """The smallest signed distance over every checked pair at q [m] (all pairs, in C++)."""
    cm = limit.collision_model
    pin.framesForwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, cm.geometry, cm.data)
    k = int(pin.computeDistances(cm.geometry, cm.data))
    return float(pin.computeDistance(cm.geometry, cm.data, k).min_distance)


def _sphere_clearance(
    limit: CollisionLimit, robot: RobotModel, data: pin.Data, q: FloatArray, centre: FloatArray
) -> float:
    """Distance [m] from `centre` to the robot's geometry at q (a point obstacle)."""
    probe = obstacles_from_list(
        [{"name": "probe", "shape": "sphere", "position": centre.tolist(), "radius": 1e-4}]
    )
    saved = limit.collision_model
    limit.set_obstacles(probe)
    cm = limit.collision_model
    pin.framesForwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, cm.geometry, cm.data)
    best = math.inf
    for k in range(cm.self_pairs, len(cm.pairs)):
        best = min(best, float(pin.computeDistance(cm.geometry, cm.data, k).min_distance))
    limit.use(saved)
    return best + 1e-4


def collision_scenario(arm: str, n: int = 200, *, duration: float = 10.0) -> ScenarioResult:
    """Goals behind a sphere on the straight path (see the module docstring)."""
    t0 = time.perf_counter()
    robot, rf = load_arm(arm)
    limit = build_collision_limit(robot, rf)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.initial_q)
    start = np.array(data.oMf[robot.end_effector_id].translation)
    d_s = limit.safety_distance
    skipped = converged = collisions = 0
    lowest = math.inf
    steps_to_converge: list[int] = []
    ticks = round(duration / STEP_DT)
    for goal in random_goals(robot, n, salt=29):
        target = np.array(goal.pose.translation)
        centre = (start + target) / 2.0
        room = min(
            _sphere_clearance(limit, robot, data, robot.initial_q, centre),
            _sphere_clearance(limit, robot, data, goal.q, centre),
        )
        radius = min(0.08, room - d_s - 0.01)
        if radius < 0.02:
            skipped += 1
            continue
        sphere = {"name": "wall", "shape": "sphere", "position": centre.tolist(), "radius": radius}
        limit.set_obstacles(obstacles_from_list([sphere]))
        controller = Controller.from_robot_file(rf, robot, collision=limit, dt=STEP_DT)
        sim = SimulatedRobot(robot, robot.initial_q)
        still = 0
        hit = False
        for step in range(1, ticks + 1):
            result = controller.tick(sim.q, goal.goal, STEP_DT)
            before = sim.q.copy()
            sim.step(result.qdot, STEP_DT)
            d = _min_distance(limit, robot, data, sim.q)
            lowest = min(lowest, d)
            hit = hit or d < d_s - PENETRATION_TOLERANCE
            if result.converged:
                converged += 1
                steps_to_converge.append(step)
                break
            still = still + 1 if np.abs(sim.q - before).max() < STALL_MOTION else 0
            if still >= STALL_TICKS:
                break
        collisions += hit
        controller.close()
    return ScenarioResult(
        robot=arm,
        goals=n,
        skipped=skipped,
        converged=converged,
        collisions=collisions,
        min_distance=lowest,
        steps_median=float(np.median(steps_to_converge)) if steps_to_converge else math.nan,
        wall_s=time.perf_counter() - t0,
    )


__all__ = ["CollisionTiming", "ScenarioResult", "bench_collision_step", "collision_scenario"]
