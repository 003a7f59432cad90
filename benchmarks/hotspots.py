"""Section 2's cProfile of the tick loop: the functions that take the time."""

from __future__ import annotations

import cProfile
import pstats
from dataclasses import dataclass
from typing import Any

from benchmarks.goals import load_arm, random_goals
from benchmarks.step import STEP_DT
from taskctl.control.controller import Controller
from taskctl.robot.sim import SimulatedRobot


@dataclass(frozen=True)
class ProfileRow:
    """One function of the cProfile, per tick [µs] (profiler overhead included)."""

    where: str
    calls_per_tick: float
    tottime_per_call_us: float
    tottime_per_tick_us: float
    cumtime_per_tick_us: float


@dataclass
class Profile:
    """cProfile of taskctl hqp ticks on one arm, sorted by own time."""

    robot: str
    ticks: int
    total_per_tick_us: float
    rows: list[ProfileRow]
    cumulative: list[ProfileRow]
    """taskctl's own functions, sorted by cumulative time."""


def _short(path: str) -> str:
    for marker in ("site-packages/", "/work/main/", "lib/python3.11/"):
        if marker in path:
            return path.split(marker, 1)[1]
    return path


def profile(name: str, *, steps: int, switch_every: int = 500, top: int = 18) -> Profile:
    """Profile `steps` ticks of taskctl hqp on arm `name` along the step trajectory."""
    robot, rf = load_arm(name)
    goals = random_goals(robot, 8, salt=1)
    controller = Controller.from_robot_file(rf, robot, solver="hqp", dt=STEP_DT)
    sim = SimulatedRobot(robot)
    q = sim.q
    controller.tick(q, goals[0].goal, STEP_DT)  # warm-up outside the profile
    prof = cProfile.Profile()
    for i in range(steps):
        goal = goals[(i // switch_every) % len(goals)].goal
        prof.enable()
        result = controller.tick(q, goal, STEP_DT)
        prof.disable()
        q = sim.step(result.qdot, STEP_DT)
    st = pstats.Stats(prof)
    raw: dict[Any, Any] = st.stats  # type: ignore[attr-defined]
    rows: list[ProfileRow] = []
    total = 0.0
    for (path, line, func), (_cc, nc, tt, ct, _callers) in raw.items():
        total += tt
        where = f"{_short(path)}:{line}:{func}" if path != "~" else func
        rows.append(
            ProfileRow(
                where=where,
                calls_per_tick=nc / steps,
                tottime_per_call_us=tt / nc * 1e6 if nc else 0.0,
                tottime_per_tick_us=tt / steps * 1e6,
                cumtime_per_tick_us=ct / steps * 1e6,
            )
        )
    ours = sorted(
        (r for r in rows if r.where.startswith("taskctl/")),
        key=lambda r: r.cumtime_per_tick_us,
        reverse=True,
    )
    rows.sort(key=lambda r: r.tottime_per_tick_us, reverse=True)
    return Profile(
        robot=name,
        ticks=steps,
        total_per_tick_us=total / steps * 1e6,
        rows=rows[:top],
        cumulative=ours[:12],
    )
