"""Section 7's results: step timings and scenario goals, kept in a JSON-lines file as they finish.

One JSON object per line, appended and flushed: `{"kind": "meta", ...}` when a run starts
(goals planned as n_goals, arms, revision, date, argv, load), `{"kind": "goal", "arm", ...}`
per scenario goal (GoalRun's fields), `{"kind": "step", "arm", ...}` per arm's step timing
(CollisionTiming's). A later record of the same arm and goal (or the same arm's step) replaces
an earlier one; a torn last line is skipped. Non-finite floats are written as null.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.collision_scenario import GoalRun
from benchmarks.records import append_meta, append_records, read_records
from benchmarks.stats import NAN_SUMMARY, Summary


@dataclass(frozen=True)
class CollisionTiming:
    """Step times of one arm with and without self-collision, and how many rows it had.

    limit: the collision limit's own compute_rows per call in the `on` loop [µs] (part of `on`;
    only the ticks that take coal's path call it).
    """

    robot: str
    pairs: int
    off: Summary
    on: Summary
    rows_mean: float
    ticks_with_rows: float
    limit: Summary = NAN_SUMMARY


@dataclass(frozen=True)
class ScenarioResult:
    """The obstacle scenario of one arm, from its GoalRuns (distances [m])."""

    robot: str
    goals: int
    """Goals run (skipped ones included)."""
    skipped: int
    converged: int
    collisions: int
    min_distance: float
    steps_median: float
    wall_s: float
    planned: int = 0
    blocked: int = 0
    stalled_elsewhere: int = 0
    timed_out: int = 0
    near_obstacle: int = 0
    """Runs in which the sphere came within d_i of the arm (its rows were active)."""
    min_obstacle: float = math.nan
    through: int = 0
    """Runs whose straight end-effector path passes through the sphere."""
    timed_out_near: int = 0
    """Timed-out runs that ended within 1 mm of the goal position (still converging)."""


def scenario_result(robot: str, runs: Iterable[GoalRun], planned: int = 0) -> ScenarioResult:
    """Aggregate one arm's goal runs."""
    runs = list(runs)
    tried = [r for r in runs if not r.skipped]
    unconverged = [r for r in tried if not r.converged]
    steps = [r.ticks for r in tried if r.converged]
    return ScenarioResult(
        robot=robot,
        goals=len(runs),
        skipped=len(runs) - len(tried),
        converged=len(tried) - len(unconverged),
        collisions=sum(r.collision for r in tried),
        min_distance=min((r.min_distance for r in tried), default=math.nan),
        steps_median=float(np.median(steps)) if steps else math.nan,
        wall_s=sum(r.wall_s for r in runs if math.isfinite(r.wall_s)),
        planned=planned or len(runs),
        blocked=sum(r.blocked for r in unconverged),
        stalled_elsewhere=sum(r.stalled and not r.blocked for r in unconverged),
        timed_out=sum(not r.stalled and not r.blocked for r in unconverged),
        near_obstacle=sum(r.obstacle_rows for r in tried),
        min_obstacle=min((r.min_obstacle for r in tried), default=math.nan),
        through=sum(r.path_distance < r.radius for r in tried),
        timed_out_near=sum(
            not r.stalled and not r.blocked and r.position_error < 1e-3 for r in unconverged
        ),
    )


@dataclass
class StoredCollision:
    """What a results file holds."""

    n_goals: int = 0
    goals: dict[str, dict[int, GoalRun]] = field(default_factory=dict)
    steps: dict[str, CollisionTiming] = field(default_factory=dict)
    meta: list[dict[str, Any]] = field(default_factory=list)
    skipped_lines: int = 0

    def done(self) -> dict[str, set[int]]:
        """Goal indices already run, by arm."""
        return {arm: set(by_index) for arm, by_index in self.goals.items()}

    def scenarios(self, arms: Iterable[str] | None = None) -> list[ScenarioResult]:
        """A ScenarioResult per arm with goals, runs in goal order."""
        names = list(self.goals) if arms is None else [a for a in arms if a in self.goals]
        return [
            scenario_result(a, [self.goals[a][i] for i in sorted(self.goals[a])], self.n_goals)
            for a in names
        ]


def append_goals(path: Path, arm: str, runs: Iterable[GoalRun]) -> None:
    """Append one record per goal run (a chunk at a time)."""
    append_records(path, [{"kind": "goal", "arm": arm, **dataclasses.asdict(r)} for r in runs])


def append_step(path: Path, timing: CollisionTiming) -> None:
    """Append one arm's step timing."""
    append_records(path, [{"kind": "step", "arm": timing.robot, **dataclasses.asdict(timing)}])


def _float(value: Any) -> float:
    return math.nan if value is None else float(value)


_GOAL_FIELDS = {f.name: f.type for f in dataclasses.fields(GoalRun)}


def _goal(record: dict[str, Any]) -> GoalRun:
    values = {k: record[k] for k in _GOAL_FIELDS if k in record}
    for k, kind in _GOAL_FIELDS.items():
        if k in values and kind in ("float", float):
            values[k] = _float(values[k])
    return GoalRun(**values)


def _summary(record: dict[str, Any]) -> Summary:
    return Summary(
        n=int(record["n"]),
        **{k: _float(record[k]) for k in ("median", "p90", "p99", "mean", "max")},
    )


def _step(record: dict[str, Any]) -> CollisionTiming:
    return CollisionTiming(
        robot=str(record["robot"]),
        pairs=int(record["pairs"]),
        off=_summary(record["off"]),
        on=_summary(record["on"]),
        rows_mean=_float(record["rows_mean"]),
        ticks_with_rows=_float(record["ticks_with_rows"]),
        limit=_summary(record["limit"]) if "limit" in record else NAN_SUMMARY,
    )


def load(path: Path) -> StoredCollision:
    """Read a results file (see the module docstring); n_goals: the largest planned."""
    stored = StoredCollision()

    def take(record: dict[str, Any]) -> bool:
        kind = record["kind"]
        if kind == "meta":
            stored.meta.append(record)
            stored.n_goals = max(stored.n_goals, int(record.get("n_goals", 0)))
        elif kind == "goal":
            run = _goal(record)
            stored.goals.setdefault(str(record["arm"]), {})[run.index] = run
        elif kind == "step":
            stored.steps[str(record["arm"])] = _step(record)
        else:
            return False
        return True

    stored.skipped_lines = read_records(path, take)
    return stored


__all__ = [
    "CollisionTiming",
    "ScenarioResult",
    "StoredCollision",
    "append_goals",
    "append_meta",
    "append_step",
    "load",
    "scenario_result",
]
