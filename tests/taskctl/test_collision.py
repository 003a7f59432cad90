"""Collision geometry and the velocity-damper rows (taskctl.control.collision)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from taskctl.control.collision import (
    CollisionLimit,
    build_collision_limit,
    obstacles_from_list,
)
from taskctl.control.controller import Controller
from taskctl.control.goal import Goal
from taskctl.errors import ModelError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"

OBSTACLES = [
    {"name": "ball", "shape": "sphere", "position": [0.4, 0.0, 0.5], "radius": 0.1},
    {
        "name": "crate",
        "shape": "box",
        "position": [0.3, 0.3, 0.3],
        "size": [0.2, 0.1, 0.3],
        "quat_xyzw": [0.0, 0.0, 0.3826834, 0.9238795],
    },
    {
        "name": "bar",
        "shape": "capsule",
        "a": [0.2, -0.3, 0.2],
        "b": [0.5, -0.2, 0.6],
        "radius": 0.05,
    },
]


def _arm(name: str) -> tuple[RobotModel, RobotFile]:
    return load_robot(ROBOTS / name)


def _distances(limit: CollisionLimit, robot: RobotModel, q: FloatArray) -> FloatArray:
    """Every checked pair's signed distance at q [m], from coal directly (own FK data)."""
    cm = limit.collision_model
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, cm.geometry, cm.data)
    return np.array(
        [pin.computeDistance(cm.geometry, cm.data, k).min_distance for k in range(len(cm.pairs))]
    )


def test_dh_capsules_follow_the_segments_and_skip_adjacent_links() -> None:
    """iiwa14: one capsule per non-zero DH segment, adjacent capsules never paired."""
    robot, rf = _arm("iiwa14.toml")
    limit = build_collision_limit(robot, rf)
    cm = limit.collision_model
    assert [p.link for p in cm.parts] == ["link1", "link3", "link5", "link7"]
    assert [cm.pair_names(k) for k in range(len(cm.pairs))] == [
        ("link1", "link5"),
        ("link1", "link7"),
        ("link3", "link7"),
    ]
    # the capsule of link3 spans d3 = 0.42 m along the joint axis
    assert cm.parts[1].shape.halfLength == pytest.approx(0.21)


def test_toml_radii_and_exclusions_apply(tmp_path: Path) -> None:
    """[collision] radius, radii and exclude reach the geometry."""
    text = (ROBOTS / "iiwa14.toml").read_text()
    text += (
        '\n[collision]\nradius = 0.05\nradii = { link7 = 0.02 }\nexclude = [["link1", "link7"]]\n'
    )
    path = tmp_path / "arm.toml"
    path.write_text(text)
    robot, rf = load_robot(path)
    cm = build_collision_limit(robot, rf).collision_model
    assert [p.shape.radius for p in cm.parts] == [0.05, 0.05, 0.05, 0.02]
    assert ("link1", "link7") not in [cm.pair_names(k) for k in range(len(cm.pairs))]


def test_unknown_link_in_exclusions_names_file_and_line(tmp_path: Path) -> None:
    """A link name that is not in the model fails with file:line."""
    text = (ROBOTS / "iiwa14.toml").read_text() + '\n[collision]\nexclude = [["link1", "nope"]]\n'
    path = tmp_path / "arm.toml"
    path.write_text(text)
    robot, rf = load_robot(path)
    line = text.splitlines().index('exclude = [["link1", "nope"]]') + 1
    with pytest.raises(ModelError, match=rf"arm\.toml:{line}: \[collision\] exclude: 'nope'"):
        build_collision_limit(robot, rf)


@pytest.mark.parametrize("arm", ["panda.toml", "iiwa14.toml", "ur5.dh"])
def test_rows_match_finite_differences(arm: str) -> None:
    """Each row equals the central difference of its pair's distance where d(q) is smooth."""
    robot, rf = _arm(arm)
    limit = build_collision_limit(
        robot, rf, obstacles=obstacles_from_list(OBSTACLES), detection_distance=10.0
    )
    cfg = Configuration(robot)
    rng = np.random.default_rng(7)
    checked = smooth = 0
    for _ in range(8):
        q = rng.uniform(robot.lower, robot.upper)
        cfg.update(q)
        rows = limit.compute_rows(cfg, 0.002)
        assert rows is not None
        C = np.zeros((len(limit.collision_model.pairs), robot.nq))
        C[list(limit.row_pairs)] = rows.C
        fd = {}
        for h in (1e-5, 1e-6):
            fd[h] = np.array(
                [
                    (_distances(limit, robot, q + h * e) - _distances(limit, robot, q - h * e))
                    / (2 * h)
                    for e in np.eye(robot.nq)
                ]
            ).T
        for k in range(C.shape[0]):
            checked += 1
            if np.abs(fd[1e-5][k] - fd[1e-6][k]).max() > 1e-6:
                continue  # a kink of d(q) (closest features switch): no derivative to match
            smooth += 1
            np.testing.assert_allclose(C[k], fd[1e-6][k], atol=1e-6)
    assert smooth >= 0.9 * checked


@pytest.mark.parametrize("arm", ["panda.toml", "iiwa14.toml"])
def test_rows_are_the_pairs_within_detection_nearest_first(arm: str) -> None:
    """Rows go to exactly the pairs closer than d_i (coal per pair, own data), nearest first."""
    robot, rf = _arm(arm)
    limit = build_collision_limit(
        robot, rf, obstacles=obstacles_from_list(OBSTACLES), detection_distance=0.15
    )
    cfg = Configuration(robot)
    rng = np.random.default_rng(11)
    sizes = set()
    for _ in range(20):
        q = rng.uniform(robot.lower, robot.upper)
        cfg.update(q)
        rows = limit.compute_rows(cfg, 0.002)
        d = _distances(limit, robot, q)
        near = [int(k) for k in np.argsort(d, kind="stable") if d[k] < 0.15]
        assert list(limit.row_pairs) == near
        np.testing.assert_allclose(limit.row_distances, d[near], atol=1e-12)
        assert (rows is None) == (not near)
        if rows is not None:
            assert rows.C.shape == (len(near), robot.nq)
            np.testing.assert_allclose(
                rows.lower, [limit.bound(float(x), 0.002) for x in d[near]], atol=1e-12
            )
        closest = limit.closest()
        assert closest is not None
        assert closest.distance == pytest.approx(float(d.min()), abs=1e-12)
        sizes.add(len(near))
    assert 0 in sizes and max(sizes) >= 2  # both the no-row tick and several rows are seen


def test_bound_is_the_velocity_damper() -> None:
    """ḋ >= −ξ(d − d_a)/(d_i − d_a), capped by (d − d_a)/dt, 0 within d_a = d_s + 1 mm."""
    robot, rf = _arm("iiwa14.toml")
    limit = build_collision_limit(
        robot, rf, safety_distance=0.009, detection_distance=0.05, damper_speed=0.4
    )
    assert limit.bound(0.03, 0.002) == pytest.approx(-0.4 * 0.02 / 0.04)
    assert limit.bound(0.03, 1.0) == pytest.approx(-0.02)  # one long step: the cap wins
    assert limit.bound(0.0095, 0.002) == 0.0  # beyond d_s, within d_a
    assert limit.bound(0.009, 0.002) == 0.0  # at d_s
    assert limit.bound(-0.02, 0.002) == 0.0


def _all_distances(robot: RobotModel, limit: CollisionLimit, q: FloatArray) -> FloatArray:
    return _distances(limit, robot, q)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    centre=st.tuples(*[st.floats(-0.6, 0.6)] * 2, st.floats(0.0, 0.9)),
    radius=st.floats(0.03, 0.2),
)
@example(seed=665, centre=(0.125, 0.0, 0.75), radius=0.1875)  # 2.55 µm of curvature
def test_a_constrained_step_never_takes_a_pair_below_the_margin(
    seed: int, centre: tuple[float, float, float], radius: float
) -> None:
    """After one step toward a random sphere no pair falls below min(before, d_s) − tol.

    Random q, sphere and goal. The rows bound each distance's first-order change, so the
    step may lose its second-order term: tol = 1e-6 m + (‖q̇‖·dt)²·1 m (a lever of 1 m; a
    penetrating pair lost 2.55 µm in one 2 ms step at ‖q̇‖ ≈ 1 rad/s, over the old flat 1 µm).
    """
    robot, rf = _arm("iiwa14.toml")
    obstacle = {"name": "s", "shape": "sphere", "position": list(centre), "radius": radius}
    limit = build_collision_limit(robot, rf, obstacles=obstacles_from_list([obstacle]))
    controller = Controller.from_robot_file(rf, robot, collision=limit, global_ik=False)
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper)
    goal = Goal(position=np.array(centre) + rng.normal(0.0, 0.05, 3))  # drive at the sphere
    before = _all_distances(robot, limit, q)
    result = controller.tick(q, goal)
    after = _all_distances(robot, limit, result.q_next)
    d_s = limit.safety_distance
    second_order = float(np.linalg.norm(result.qdot) * controller.dt) ** 2 * 1.0
    floor = np.where(before >= d_s, d_s, before) - 1e-6 - second_order
    assert (after >= floor).all(), (before, after, second_order)


@pytest.mark.parametrize("arm", ["iiwa14.toml", "panda.toml"])
def test_goal_through_an_obstacle_stops_at_the_margin(arm: str) -> None:
    """A goal behind a sphere on the straight path: no pair below d_s − 0.1 mm, no pass-through."""
    robot, rf = _arm(arm)
    cfg = Configuration(robot, robot.initial_q)
    start = cfg.end_effector_transform.translation.copy()
    target = start + np.array([0.0, 0.0, -0.35])
    centre = start + np.array([0.0, 0.0, -0.17])
    sphere = {"name": "wall", "shape": "sphere", "position": centre.tolist(), "radius": 0.07}
    limit = build_collision_limit(robot, rf, obstacles=obstacles_from_list([sphere]))
    controller = Controller.from_robot_file(rf, robot, collision=limit, global_ik=False)
    sim = SimulatedRobot(robot, robot.initial_q)
    goal = Goal(position=target)
    lowest = np.inf
    for _ in range(1500):
        result = controller.tick(sim.q, goal)
        sim.step(result.qdot, controller.dt)
        lowest = min(lowest, float(_all_distances(robot, limit, sim.q).min()))
        assert result.found
    assert lowest >= limit.safety_distance - 1e-4
    closest = limit.closest()
    assert closest is not None
    final = Configuration(robot, sim.q).end_effector_transform.translation
    assert np.linalg.norm(final - target) > 0.05  # it did not get through


def test_a_pair_inside_the_margin_may_separate_but_not_approach() -> None:
    """Starting inside d_s: steps are found, the pair never closes in, the arm reaches a goal.

    (No locking: the pair's row only asks ḋ >= 0.)
    """
    robot, rf = _arm("iiwa14.toml")
    cfg = Configuration(robot, robot.initial_q)
    ee = cfg.end_effector_transform.translation.copy()
    sphere = {
        "name": "s",
        "shape": "sphere",
        "position": (ee + np.array([0.0, 0.0, 0.07])).tolist(),
        "radius": 0.06,
    }
    limit = build_collision_limit(robot, rf, obstacles=obstacles_from_list([sphere]))
    controller = Controller.from_robot_file(rf, robot, collision=limit, global_ik=False)
    sim = SimulatedRobot(robot, robot.initial_q)
    before = float(_all_distances(robot, limit, sim.q).min())
    assert before < limit.safety_distance
    goal = Goal(position=ee + np.array([0.0, 0.0, -0.15]))
    for _ in range(3000):
        result = controller.tick(sim.q, goal)
        assert result.found
        sim.step(result.qdot, controller.dt)
        now = float(_all_distances(robot, limit, sim.q).min())
        assert now >= min(before, limit.safety_distance) - 1e-6
        before = now
    assert result.position_error < 0.005  # it moved off the sphere to the goal, unlocked
    assert before > limit.safety_distance


@pytest.mark.parametrize(
    ("item", "field", "reason"),
    [
        ({"name": "a", "shape": "cone"}, "obstacles[0].shape", "expected one of"),
        (
            {"name": "a", "shape": "sphere", "position": [0, 0, 0]},
            "obstacles[0].radius",
            "missing",
        ),
        (
            {"name": "a", "shape": "sphere", "position": [0, 0], "radius": 0.1},
            "obstacles[0].position",
            "expected 3 numbers",
        ),
        (
            {"name": "a", "shape": "sphere", "position": [0, 0, 0], "radius": -1},
            "obstacles[0].radius",
            "expected a number in",
        ),
        (
            {
                "name": "a",
                "shape": "box",
                "position": [0, 0, 0],
                "size": [1, 1, 1],
                "quat_xyzw": [0, 0, 0, 3],
            },
            "obstacles[0].quat_xyzw",
            "norm near 1",
        ),
        (
            {"name": "a", "shape": "capsule", "a": [0, 0, 0], "b": [0, 0, 0], "radius": 0.1},
            "obstacles[0].b",
            "at least",
        ),
        (
            {"name": "a", "shape": "sphere", "position": [0, 0, 0], "radius": 0.1, "size": 1},
            "obstacles[0].size",
            "unknown field",
        ),
    ],
)
def test_bad_obstacles_are_rejected_with_one_reason(
    item: dict[str, object], field: str, reason: str
) -> None:
    """Each malformed obstacle fails on its first fault, naming the field."""
    from taskctl.errors import MessageError

    with pytest.raises(MessageError, match=reason) as info:
        obstacles_from_list([item])
    assert info.value.field == field
    assert "\n" not in str(info.value)


def test_obstacles_round_trip_through_their_mapping_form() -> None:
    """to_dict gives back a mapping that parses to the same shapes."""
    first = obstacles_from_list(OBSTACLES)
    again = obstacles_from_list([o.to_dict() for o in first])
    for a, b in zip(first, again, strict=True):
        np.testing.assert_allclose(a.position, b.position, atol=1e-12)
        np.testing.assert_allclose(a.rotation @ b.rotation.T, np.eye(3), atol=1e-6)
        assert (a.radius, a.length, a.name) == pytest.approx((b.radius, b.length, b.name))
