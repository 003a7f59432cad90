"""The fused C tick with collision on: pair distances in C (capsule_scene.py, _capsules.h).

Against coal's computeDistances over the same geometry, and the general tick through the
solver seam with coal's rows.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray

from taskctl.control import _tick
from taskctl.control.collision import (
    CollisionLimit,
    CollisionModel,
    Part,
    build_collision_limit,
    obstacles_from_list,
)
from taskctl.control.controller import Controller
from taskctl.control.fused_tick import FRAME_JOINT
from taskctl.control.limits.limit import Rows
from taskctl.link.messages import Goal
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _arm(name: str) -> tuple[RobotModel, RobotFile]:
    robot, rf = load_robot(ROBOTS / name)
    assert isinstance(rf, RobotFile)
    return robot, rf


def _plan(controller: Controller) -> FloatArray:
    fused = controller._fused_for(controller.ramp.current)
    assert fused is not None, "the robot file's stack should take the fused tick"
    return fused.plan


def _coal(robot: RobotModel, cm: CollisionModel, q: FloatArray) -> tuple[FloatArray, int]:
    """Every pair's signed distance [m] from coal at q, and the closest pair's index."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, cm.geometry, cm.data)
    k = int(pin.computeDistances(cm.geometry, cm.data))
    return np.array([r.min_distance for r in cm.results]), k


def _random_obstacles(rng: np.random.Generator) -> list[dict[str, Any]]:
    """Two spheres and two capsules in the arms' reach [m], base frame."""
    out: list[dict[str, Any]] = []
    for i in range(2):
        centre = rng.uniform([-0.7, -0.7, 0.0], [0.7, 0.7, 1.1])
        radius = float(rng.uniform(0.03, 0.25))
        out.append(
            {"name": f"s{i}", "shape": "sphere", "position": centre.tolist(), "radius": radius}
        )
        a = rng.uniform([-0.7, -0.7, 0.0], [0.7, 0.7, 1.1])
        u = rng.normal(size=3)
        b = a + u / np.linalg.norm(u) * rng.uniform(0.05, 0.6)
        radius = float(rng.uniform(0.02, 0.15))
        out.append(
            {
                "name": f"c{i}",
                "shape": "capsule",
                "a": a.tolist(),
                "b": b.tolist(),
                "radius": radius,
            }
        )
    return out


def _count_calls(limit: CollisionLimit) -> list[int]:
    """Count limit.compute_rows calls (the coal path) in the returned one-item list."""
    calls = [0]
    compute_rows = limit.compute_rows

    def counted(configuration: Configuration, dt: float) -> Rows | None:
        calls[0] += 1
        return compute_rows(configuration, dt)

    limit.compute_rows = counted  # type: ignore[method-assign]
    return calls


@pytest.mark.parametrize("arm", ["iiwa14.toml", "panda.toml", "ur5.dh"])
def test_c_pair_distances_equal_coal(arm: str) -> None:
    """Each pair's signed distance from _tick.distances is coal's to 1e-9, penetrating too.

    Random q in [-π, π] (beyond the limits: the iiwa's own links never meet within them) and
    random sphere and capsule obstacles; the closest pair is coal's or tied with it. Half the
    time with the plan's frame on joint 1: the joints beyond it are still placed.
    """
    robot, rf = _arm(arm)
    plan = _plan(Controller(robot, rf.tasks))
    short = plan.copy()
    short[FRAME_JOINT] = 1.0
    rng = np.random.default_rng(5)
    inside = np.zeros(2, dtype=int)  # penetrating self pairs, obstacle pairs
    for _ in range(6):
        limit = build_collision_limit(
            robot, rf, obstacles=obstacles_from_list(_random_obstacles(rng))
        )
        cm, scene = limit.collision_model, limit.fused_scene()
        assert scene is not None and scene.model is cm
        out = np.empty(len(cm.pairs))
        for i in range(40):
            q = rng.uniform(-np.pi, np.pi, robot.nq)  # beyond the limits too: geometry only
            k = _tick.distances(plan if i % 2 else short, scene.array, q, out)
            expected, k_coal = _coal(robot, cm, q)
            np.testing.assert_allclose(out, expected, atol=1e-9, rtol=0.0)
            assert k == k_coal or abs(out[k] - out[k_coal]) < 1e-9
            inside += [
                (expected[: cm.self_pairs] < 0).sum(),
                (expected[cm.self_pairs :] < 0).sum(),
            ]
    assert (inside > 0).all(), inside


@pytest.mark.parametrize("arm", ["iiwa14.toml", "panda.toml"])
def test_fused_ticks_with_collision_equal_the_general_tick(arm: str) -> None:
    """Collision on, goal behind a sphere: fused and general ticks agree, closest pair too.

    Errors to 1e-9, q̇ to 1e-8, the rows, and collision.closest(): the same pair (or one tied
    with it to 1e-9) at the same distance (1e-9). The ticks without a near pair are the C
    tick's, without a coal call; those with one are the general tick's.
    """
    robot, rf = _arm(arm)
    start = Configuration(robot, robot.initial_q).end_effector_transform.translation.copy()
    obstacles = obstacles_from_list(
        [
            {
                "name": "wall",
                "shape": "sphere",
                "position": (start + np.array([0.0, 0.0, -0.25])).tolist(),
                "radius": 0.07,
            },
            {
                "name": "bar",
                "shape": "capsule",
                "a": (start + np.array([0.2, -0.2, -0.3])).tolist(),
                "b": (start + np.array([0.2, 0.2, -0.3])).tolist(),
                "radius": 0.03,
            },
        ]
    )
    limits = [build_collision_limit(robot, rf, obstacles=obstacles) for _ in range(2)]
    calls = _count_calls(limits[0])
    fused = Controller(robot, rf.tasks, collision=limits[0], global_ik=False)
    general = Controller(robot, rf.tasks, collision=limits[1], global_ik=False, fused=False)
    goal = Goal(position=start + np.array([0.0, 0.0, -0.45]))
    q = np.array(robot.initial_q, dtype=float)
    with_rows = 0
    for tick in range(500):
        before, called = fused.fused_ticks, calls[0]
        a, b = fused.tick(q, goal), general.tick(q, goal)
        assert limits[0].rows_last == limits[1].rows_last, tick
        assert limits[0].row_pairs == limits[1].row_pairs
        if limits[1].rows_last:
            with_rows += 1
            assert fused.fused_ticks == before and calls[0] == called + 1, tick
        else:
            assert fused.fused_ticks == before + 1 and calls[0] == called, tick
        for name, error in b.task_errors.items():
            np.testing.assert_allclose(a.task_errors[name], error, atol=1e-9)
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-8, rtol=0.0)
        np.testing.assert_allclose(a.q_next, b.q_next, atol=1e-10, rtol=0.0)
        mine, theirs = limits[0].closest(), limits[1].closest()
        assert mine is not None and theirs is not None
        assert mine.distance == pytest.approx(theirs.distance, abs=1e-9)
        assert mine.obstacle == (mine.second in {o.name for o in obstacles})
        cm = limits[1].collision_model
        tied = {
            cm.pair_names(j)
            for j, r in enumerate(cm.results)
            if r.min_distance <= theirs.distance + 1e-9
        }
        assert (mine.first, mine.second) in tied, (tick, mine, theirs)
        q = b.q_next
    assert with_rows > 20 and fused.fused_ticks > 100, (with_rows, fused.fused_ticks)


def _sphere_at(
    robot: RobotModel, rf: RobotFile, q: FloatArray, low: float, high: float
) -> dict[str, Any]:
    """A sphere below the end effector whose closest pair is in (low, high) [m] at q."""
    start = Configuration(robot, q).end_effector_transform.translation
    for drop in np.linspace(0.05, 0.5, 451):
        sphere = {
            "name": "ball",
            "shape": "sphere",
            "position": (start + np.array([0.0, 0.0, -drop])).tolist(),
            "radius": 0.04,
        }
        limit = build_collision_limit(robot, rf, obstacles=obstacles_from_list([sphere]))
        expected, k = _coal(robot, limit.collision_model, q)
        if low < expected[k] < high and limit.collision_model.pair_names(k)[1] == "ball":
            return sphere
    raise AssertionError("no sphere placement found")


def test_a_near_pair_takes_the_general_tick_with_coal_rows() -> None:
    """A pair within d_i: the C tick stops before solving; the general tick's rows are coal's."""
    robot, rf = _arm("iiwa14.toml")
    q = np.array(robot.initial_q, dtype=float)
    sphere = _sphere_at(robot, rf, q, 0.02, 0.04)
    limits = [
        build_collision_limit(robot, rf, obstacles=obstacles_from_list([sphere])) for _ in range(2)
    ]
    calls = _count_calls(limits[0])
    fused = Controller(robot, rf.tasks, collision=limits[0], global_ik=False)
    general = Controller(robot, rf.tasks, collision=limits[1], global_ik=False, fused=False)
    goal = Goal(position=np.array([0.4, 0.1, 0.6]))
    a, b = fused.tick(q, goal), general.tick(q, goal)
    assert fused.fused_ticks == 0 and calls[0] == 1
    assert limits[0].rows_last > 0 and limits[0].row_pairs == limits[1].row_pairs
    np.testing.assert_array_equal(a.qdot, b.qdot)
    mine, theirs = limits[0].closest(), limits[1].closest()
    assert mine == theirs and mine is not None and mine.second == "ball"


def test_an_obstacle_swap_is_used_at_the_next_tick() -> None:
    """set_obstacles between ticks: the next tick measures the new set (C or coal path)."""
    robot, rf = _arm("panda.toml")
    q = np.array(robot.initial_q, dtype=float)
    near = _sphere_at(robot, rf, q, 0.015, 0.045)
    far = _sphere_at(robot, rf, q, 0.06, 0.08)
    box = {"name": "table", "shape": "box", "position": [0.0, 0.0, -0.3], "size": [1, 1, 0.1]}
    limit = build_collision_limit(robot, rf)
    calls = _count_calls(limit)
    controller = Controller(robot, rf.tasks, collision=limit, global_ik=False)
    goal = Goal(position=np.array([0.3, 0.2, 0.5]))
    # obstacles, whether coal measures the pairs, whether the C tick solves
    steps: list[tuple[list[dict[str, Any]], bool, bool]] = [
        ([], False, True),
        ([near], True, False),
        ([far], False, True),
        ([box], True, True),
        ([], False, True),
    ]
    for obstacles, by_coal, solved_in_c in steps:
        limit.set_obstacles(obstacles_from_list(obstacles))
        before, called = controller.fused_ticks, calls[0]
        controller.tick(q, goal)
        assert controller.fused_ticks == before + solved_in_c, obstacles
        assert calls[0] == called + by_coal, obstacles
        assert (limit.rows_last > 0) == (obstacles == [near])
        reference = build_collision_limit(robot, rf, obstacles=obstacles_from_list(obstacles))
        mine, theirs = limit.closest(), reference.closest(Configuration(robot, q))
        assert mine is not None and theirs is not None
        assert (mine.first, mine.second, mine.obstacle) == (
            theirs.first,
            theirs.second,
            theirs.obstacle,
        )
        assert mine.distance == pytest.approx(theirs.distance, abs=1e-9)
        scene = limit.fused_scene()
        assert (scene is None) == (obstacles == [box])
        assert scene is None or scene.model is limit.collision_model


def _with_cylinder(robot: RobotModel, rf: RobotFile) -> CollisionLimit:
    """The robot file's limit with its last capsule replaced by a coal cylinder."""
    limit = build_collision_limit(robot, rf)
    *parts, last = limit.parts
    shape = last.shape
    cylinder = coal.Cylinder(float(shape.radius), 2.0 * float(shape.halfLength))
    parts.append(Part(last.link, last.body, cylinder, last.placement))
    return CollisionLimit(robot, parts, exclude=limit.exclude)


@pytest.mark.parametrize(
    "make",
    [
        lambda robot, rf: build_collision_limit(
            robot,
            rf,
            obstacles=obstacles_from_list(
                [{"name": "table", "shape": "box", "position": [0.3, 0, 0.1], "size": [0.3] * 3}]
            ),
        ),
        _with_cylinder,
    ],
    ids=["box obstacle", "cylinder part"],
)
def test_other_shapes_keep_the_coal_path(
    make: Callable[[RobotModel, RobotFile], CollisionLimit],
) -> None:
    """A box obstacle or a non-capsule part: no scene, every tick through coal, as general."""
    robot, rf = _arm("iiwa14.toml")
    limits = [make(robot, rf) for _ in range(2)]
    assert limits[0].fused_scene() is None
    calls = _count_calls(limits[0])
    fused = Controller(robot, rf.tasks, collision=limits[0], global_ik=False)
    general = Controller(robot, rf.tasks, collision=limits[1], global_ik=False, fused=False)
    goal = Goal(position=np.array([0.4, 0.1, 0.6]))
    q = np.array(robot.initial_q, dtype=float)
    for tick in range(100):
        a, b = fused.tick(q, goal), general.tick(q, goal)
        assert calls[0] == tick + 1
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-8, rtol=0.0)
        assert limits[0].closest() == limits[1].closest()
        q = b.q_next
    assert fused.fused_ticks > 0


def test_the_c_entry_points_refuse_scenes_that_do_not_fit() -> None:
    """A short scene, a body beyond the chain, a pair beyond the geometries: a ValueError."""
    robot, rf = _arm("ur5.dh")
    controller = Controller(robot, rf.tasks)
    plan, n = _plan(controller), robot.nq
    limit = build_collision_limit(robot, rf)
    scene = limit.fused_scene()
    assert scene is not None
    q, out = np.zeros(n), np.empty(len(limit.collision_model.pairs))
    assert _tick.distances(plan, scene.array, q, out) >= 0
    bad_body, bad_pair = scene.array.copy(), scene.array.copy()
    bad_body[8] = n + 1
    bad_pair[-1] = scene.array[0]
    for bad, match in ((scene.array[:-1], "too short"), (bad_body, "body"), (bad_pair, "pair")):
        with pytest.raises(ValueError, match=f"scene: .*{match}"):
            _tick.distances(plan, bad, q, out)
    with pytest.raises(ValueError, match="out"):
        _tick.distances(plan, scene.array, q, out[:-1])
    step_out, active = np.empty(3 * n + 25), np.empty(n, dtype=bool)
    with pytest.raises(ValueError, match="nearest"):
        _tick.step(plan, q, 0.002, False, True, step_out, active, scene.array, np.empty(1))
