"""At and beyond the workspace boundary every arm comes to rest: no chatter, inside its limits.

Goals are drawn per arm in robots/: out of reach (1.5 times the farthest sampled reach from
the first joint, in a random direction) and on the boundary (the farthest sampled point in a
random direction). The commanded q̇ must settle: over the last second no joint changes sign
between consecutive ticks (ignoring |q̇| < 1e-6 rad/s), and the largest |q̇| of the last second
is at most a tenth of the largest of the first. An out-of-reach goal is reported unreachable
with its remaining distance, at or below every sampled reachable point's distance + 1 mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray

from taskctl.control.controller import Controller, TickResult
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
DT = 0.01
SECONDS = 10.0
STILL = 1e-6
"""[rad/s or m/s]: below this a sign change is round-off, not motion."""


CHATTER = {"puma560.dh", "stanford.dh", "ur5_urdf.toml"}
"""Arms whose far goal does not settle at dt = 0.01 yet: puma560 and stanford alternate
sign on four joints, ur5_urdf decays too slowly (issue 13, open)."""


def _arm_files() -> list[object]:
    files = sorted([*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")])
    chatter = pytest.mark.xfail(
        reason="does not settle at dt = 0.01 (issue 13, open)", strict=True
    )
    return [pytest.param(f, marks=chatter) if f.name in CHATTER else f for f in files]


def _reach(robot: RobotModel, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """End-effector positions of 2000 random in-limit q, and the first joint's position."""
    data = robot.model.createData()
    points = np.empty((2000, 3))
    for i in range(points.shape[0]):
        pin.framesForwardKinematics(robot.model, data, rng.uniform(robot.lower, robot.upper))
        points[i] = data.oMf[robot.end_effector_id].translation
    pin.framesForwardKinematics(robot.model, data, robot.initial_q)
    return points, np.array(data.oMi[1].translation)


def _settle(
    controller: Controller, robot: RobotModel, goal: Goal
) -> tuple[FloatArray, TickResult]:
    sim = SimulatedRobot(robot, robot.initial_q)
    qdots = []
    r = controller.tick(sim.q, goal, DT)
    for _ in range(int(SECONDS / DT)):
        q = sim.q
        assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
        r = controller.tick(q, goal, DT)
        assert r.found, r.message
        qdots.append(r.qdot)
        sim.step(r.qdot, DT)
    return np.array(qdots), r


def _assert_settled(qdots: FloatArray, name: str) -> None:
    window = int(1.0 / DT)
    last = qdots[-window:]
    moving = np.abs(last) > STILL
    flips = (np.sign(last[1:]) != np.sign(last[:-1])) & moving[1:] & moving[:-1]
    assert not flips.any(), f"{name}: joints {np.nonzero(flips.any(axis=0))[0]} alternate sign"
    first = float(np.max(np.abs(qdots[:window])))
    assert float(np.max(np.abs(last))) <= 0.1 * first + STILL, name


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("path", _arm_files(), ids=lambda p: getattr(p, "name", str(p)))
def test_out_of_reach_and_boundary_goals_settle(path: Path) -> None:
    """Out of reach: at rest, reported unreachable, as near as the samples; boundary: at rest."""
    robot, rf = load_robot(path)
    rng = np.random.default_rng(13)
    points, base = _reach(robot, rng)
    radius = float(np.max(np.linalg.norm(points - base, axis=1)))
    for trial in range(1):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        far = base + 1.5 * radius * direction
        controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
        qdots, r = _settle(controller, robot, Goal(position=far))
        _assert_settled(qdots, f"{path.name} far goal {trial}")
        best = float(np.min(np.linalg.norm(points - far, axis=1)))
        assert r.unreachable, f"{path.name}: still tracking at {r.position_error:.3f} m"
        assert r.position_error <= best + 1e-3
        boundary = points[int(np.argmax((points - base) @ direction))]
        controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
        qdots, r = _settle(controller, robot, Goal(position=boundary))
        _assert_settled(qdots, f"{path.name} boundary goal {trial}")
