"""Results: what one benchmark run measured, and the targets it is judged against."""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from benchmarks.breakdown import Breakdown
from benchmarks.collision_results import CollisionTiming, ScenarioResult
from benchmarks.convergence import ConvergenceResult
from benchmarks.fuzz_report import FuzzRun
from benchmarks.hotspots import Profile
from benchmarks.multi_robot import CountResult
from benchmarks.physics_results import PhysicsResult
from benchmarks.recording_cost import RecordingCost
from benchmarks.scaling import ScalingPoint
from benchmarks.serve import ServeResult
from benchmarks.settle import SettleFigures
from benchmarks.stats import (
    Summary,
)
from benchmarks.step import MethodTiming

OURS = "taskctl hqp"


PEER_FAST = "Pink + daqp"


PEER_OSQP = "Pink + osqp"


TARGET_MEDIAN_US = 40.0


TARGET_P99_US = 150.0


TARGET_VS_FAST = 2.5


TARGET_VS_OSQP = 20.0


TARGET_CONVERGED = 0.99


TARGET_LATENESS_P99_US = 250.0


TARGET_OVERRUNS = 0.001


TARGET_GOAL_MEDIAN_US = 1000.0


TARGET_GOAL_P99_US = 2500.0


TARGET_RECORD_US = 20.0


@dataclass
class Results:
    """Everything one run measured, section by section (None: section not run)."""

    command: str
    quick: bool
    started: _dt.datetime
    steps: list[MethodTiming] = field(default_factory=list)
    breakdowns: list[Breakdown] = field(default_factory=list)
    recording: RecordingCost | None = None
    publish: Summary | str | None = None
    profile: Profile | None = None
    convergence: list[ConvergenceResult] = field(default_factory=list)
    n_goals: int = 0
    joints: list[ScalingPoint] = field(default_factory=list)
    levels: list[ScalingPoint] = field(default_factory=list)
    serve: ServeResult | None = None
    robots: list[CountResult] = field(default_factory=list)
    settle: list[SettleFigures] = field(default_factory=list)
    fuzz: list[FuzzRun] = field(default_factory=list)
    physics: list[PhysicsResult] = field(default_factory=list)
    physics_rtf: dict[str, float] = field(default_factory=dict)
    physics_goals: int = 0
    collision_steps: list[CollisionTiming] = field(default_factory=list)
    collision_scenarios: list[ScenarioResult] = field(default_factory=list)
    section_wall_s: dict[str, float] = field(default_factory=dict)
    load_before: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    load_after: tuple[float, float, float] = (math.nan, math.nan, math.nan)


def find_timing(steps: Sequence[MethodTiming], robot: str, method: str) -> MethodTiming | None:
    return next((m for m in steps if m.robot == robot and m.method == method), None)


def robots_in(steps: Sequence[MethodTiming]) -> list[str]:
    seen: list[str] = []
    for m in steps:
        if m.robot not in seen:
            seen.append(m.robot)
    return seen


def meets_target(value: float, limit: float, *, below: bool = True) -> bool | None:
    if not math.isfinite(value):
        return None
    return value <= limit if below else value >= limit
