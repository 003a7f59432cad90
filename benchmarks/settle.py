"""Section 3b: goals at and beyond the workspace boundary, every arm in robots/ (issue 13).

Per arm, `trials` random directions from the first joint; in each, two position goals: *far*
(1.5 times the farthest of 2000 sampled end-effector points from the first joint) and
*boundary* (the sampled point farthest along that direction), and a *far pose* goal (the far
position with a random orientation). The hqp controller (its default QP, dt = 10 ms, no
global IK) drives the exact kinematic robot for 10 s from the robot file's initial
configuration; the far pose goal once more as serve runs it, dt = 2 ms with the state the
controller sees 2 ticks late (*late*). Figures per arm, over every trial:
- flips: sign changes of q̇ between consecutive ticks in the last second (|q̇| > 1e-6), of
  the position goals; pose flips and pose last |q̇|: the same of the far pose goals, and
  late pose flips of the late runs;
- alternating: joints whose q̇ changes sign more than once in the last second, over every run
  (position, pose and late). That is the target, and tests/taskctl/test_settle.py's rule: a
  joint that crosses zero once is still moving smoothly (e.g. easing into a boundary goal),
  chatter changes sign on every tick;
- last |q̇|: the largest joint speed of the last second [rad/s or m/s], and the ratio to the
  largest of the first second;
- rest time: first time after which every |q̇| stays below 1e-3 [s] (nan: never);
- unreachable: far goals reported `unreachable` at the end, and the remaining distance minus
  the nearest sampled reachable point's distance [mm] (the worst trial; <= 1 mm is "as near
  as the samples").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from benchmarks.splice import splice_section
from benchmarks.stats import markdown_table
from taskctl.control.controller import Controller
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.sim import SimulatedRobot

FloatArray = NDArray[np.float64]
ROBOTS_DIR = Path(__file__).resolve().parents[1] / "robots"
DT = 0.01
LATE_DT = 0.002
"""[s]: serve's tick."""
LATE_TICKS = 2
"""How many ticks late the late runs see the state."""
SECONDS = 10.0
REST = 1e-3
"""[rad/s or m/s]: every joint slower than this is at rest."""


@dataclass(frozen=True)
class SettleFigures:
    """One arm's figures over every trial (worst trial for each column)."""

    arm: str
    trials: int
    flips: int
    last_speed: float
    decay: float
    rest_s: float
    unreachable: int
    excess_mm: float
    pose_flips: int
    pose_last_speed: float
    late_flips: int
    late_last_speed: float
    alternating: int


def _samples(robot: RobotModel, n: int, seed: int) -> tuple[FloatArray, FloatArray]:
    rng = np.random.default_rng(seed)
    data = robot.model.createData()
    points = np.empty((n, 3))
    for i in range(n):
        pin.framesForwardKinematics(robot.model, data, rng.uniform(robot.lower, robot.upper))
        points[i] = data.oMf[robot.end_effector_id].translation
    pin.framesForwardKinematics(robot.model, data, robot.initial_q)
    return points, np.array(data.oMi[1].translation)


def _drive(
    robot: RobotModel, controller: Controller, goal: Goal, dt: float = DT, late: int = 0
) -> tuple[FloatArray, bool, float]:
    """q̇ of every tick (the state seen `late` ticks late), the last unreachable flag, error [m]."""
    sim = SimulatedRobot(robot, robot.initial_q)
    seen = [sim.q.copy()] * (late + 1)
    qdots = np.empty((int(SECONDS / dt), robot.nq))
    unreachable, error = False, math.nan
    for k in range(qdots.shape[0]):
        r = controller.tick(seen[0], goal, dt)
        qdots[k] = r.qdot
        unreachable, error = r.unreachable, r.position_error
        sim.step(r.qdot, dt)
        seen = [*seen[1:], sim.q.copy()]
    return qdots, unreachable, error


def _flips(qdots: FloatArray, dt: float = DT) -> FloatArray:
    """Per joint, the sign changes of q̇ between consecutive ticks of the last second."""
    last = qdots[-int(1.0 / dt) :]
    moving = np.abs(last) > 1e-6
    changed = (np.sign(last[1:]) != np.sign(last[:-1])) & moving[1:] & moving[:-1]
    return np.asarray(changed.sum(axis=0))


def _alternating(qdots: FloatArray, dt: float = DT) -> int:
    """Joints whose q̇ changes sign more than once in the last second (see the module doc)."""
    return int(np.sum(_flips(qdots, dt) > 1))


def _motion(qdots: FloatArray, dt: float = DT) -> tuple[int, float, float, float]:
    """(flips in the last second, last second's max |q̇|, its ratio to the first's, rest time)."""
    window = int(1.0 / dt)
    flips = int(np.sum(_flips(qdots, dt)))
    speed = np.max(np.abs(qdots), axis=1)
    last_speed = float(np.max(speed[-window:]))
    decay = last_speed / max(float(np.max(speed[:window])), 1e-12)
    above = np.nonzero(speed >= REST)[0]
    if above.size == 0:
        rest = 0.0
    elif above[-1] == speed.size - 1:
        rest = math.nan
    else:
        rest = float(above[-1] + 1) * dt
    return flips, last_speed, decay, rest


def settle_arm(path: Path, trials: int = 3, seed: int = 13) -> SettleFigures:
    """Figures of one robot file (see the module docstring)."""
    robot, rf = load_robot(path)
    points, base = _samples(robot, 2000, seed)
    radius = float(np.max(np.linalg.norm(points - base, axis=1)))
    rng = np.random.default_rng(seed + 1)
    flips, unreachable, pose_flips, late_flips, alternating = 0, 0, 0, 0, 0
    last_speed, decay, rest, excess, pose_speed, late_speed = 0.0, 0.0, 0.0, -math.inf, 0.0, 0.0
    for _ in range(trials):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        quat = rng.normal(size=4)
        far = base + 1.5 * radius * direction
        controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
        pose = Goal(position=far, quat_xyzw=quat / np.linalg.norm(quat))
        qdots = _drive(robot, controller, pose)[0]
        f, s, _, _ = _motion(qdots)
        pose_flips, pose_speed = pose_flips + f, max(pose_speed, s)
        alternating += _alternating(qdots)
        controller.close()
        controller = Controller.from_robot_file(rf, robot, dt=LATE_DT, global_ik=False)
        qdots = _drive(robot, controller, pose, LATE_DT, LATE_TICKS)[0]
        f, s, _, _ = _motion(qdots, LATE_DT)
        late_flips, late_speed = late_flips + f, max(late_speed, s)
        alternating += _alternating(qdots, LATE_DT)
        controller.close()
        boundary = points[int(np.argmax((points - base) @ direction))]
        for goal, is_far in ((far, True), (boundary, False)):
            controller = Controller.from_robot_file(rf, robot, dt=DT, global_ik=False)
            qdots, unreach, error = _drive(robot, controller, Goal(position=goal))
            f, s, d, t = _motion(qdots)
            flips += f
            alternating += _alternating(qdots)
            last_speed, decay = max(last_speed, s), max(decay, d)
            rest = math.nan if math.isnan(t) or math.isnan(rest) else max(rest, t)
            if is_far:
                unreachable += int(unreach)
                best = float(np.min(np.linalg.norm(points - goal, axis=1)))
                excess = max(excess, 1e3 * (error - best))
            controller.close()
    return SettleFigures(
        path.name,
        trials,
        flips,
        last_speed,
        decay,
        rest,
        unreachable,
        excess,
        pose_flips,
        pose_speed,
        late_flips,
        late_speed,
        alternating,
    )


def settle(trials: int = 3) -> list[SettleFigures]:
    """Every .dh and .toml arm in robots/."""
    files = sorted([*ROBOTS_DIR.glob("*.dh"), *ROBOTS_DIR.glob("*.toml")])
    return [settle_arm(f, trials) for f in files]


def settle_section(rows: list[SettleFigures]) -> str:
    """The report's table and how it was measured."""
    if not rows:
        return ""
    doc = (__doc__ or "").split("\n\n", 1)[1].strip()
    table = [
        [
            r.arm,
            str(2 * r.trials),
            str(r.alternating),
            str(r.flips),
            f"{r.last_speed:.2e}",
            f"{r.decay:.1e}",
            "never" if math.isnan(r.rest_s) else f"{r.rest_s:.2f}",
            f"{r.unreachable}/{r.trials}",
            f"{r.excess_mm:+.2f}",
            f"{r.pose_flips} / {r.trials}",
            f"{r.pose_last_speed:.2e}",
            f"{r.late_flips} / {r.trials}",
            f"{r.late_last_speed:.2e}",
        ]
        for r in rows
    ]
    header = [
        "arm",
        "goals",
        "alternating joints (all runs)",
        "flips (last s)",
        "last |q̇| max",
        "last/first",
        "rest time s (worst)",
        "far goals unreachable",
        "distance − nearest sample mm (worst)",
        "pose flips / goals",
        "pose last |q̇| max",
        "late pose flips / goals",
        "late pose last |q̇| max",
    ]
    return "\n".join(
        [
            "## 3b. Settling at the workspace boundary",
            "",
            doc,
            "",
            markdown_table(header, table),
            "",
        ]
    )


def main() -> None:
    """`python -m benchmarks.settle [--trials N] [--into REPORT]`: print (or splice) the table.

    --into: replace section 3b of that markdown report (docs/benchmarks.md), the rest as it
    was; the section then names its own revision, date and load (the report's header is for
    the other sections).
    """
    import argparse
    import datetime
    import os
    import subprocess

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--into", type=Path, help="replace section 3b of this report")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    section = settle_section(settle(args.trials))
    if args.into is None:
        print(section)
        return
    revision = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()
    when = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    heading, rest = section.split("\n", 1)
    note = (
        f"Re-measured on its own: `python -m benchmarks.settle --trials {args.trials} --into "
        f"{args.into}` at revision {revision or 'unknown'}, {when}, load {load:.1f}."
    )
    splice_section(args.into, "## 3b. ", f"{heading}\n\n{note}\n{rest}", before="## 3c. ")


if __name__ == "__main__":
    main()
