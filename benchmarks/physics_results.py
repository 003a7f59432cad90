"""Section 6's results: one Run per goal and driver, kept in a JSON-lines file as they finish.

The file (out/physics.jsonl by default) holds one JSON object per line, appended and flushed as
each chunk of goals finishes, so an interrupted run keeps every finished goal:
`{"kind": "meta", ...}` when a run starts (goals planned, arms, drivers, revision, date),
`{"kind": "run", "arm", "driver", ...Run fields}` per goal, `{"kind": "rtf", "arm", "factor"}`
per arm's physics real-time factor. A torn last line (the process killed mid-write) is skipped.
Non-finite floats are written as null.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.records import append_meta, append_records, read_records


@dataclass(frozen=True)
class Run:
    """One goal on one driver: converged, when [s], at rest when [s], tracking errors.

    position_error [m] / orientation_error [rad]: the controller's errors at the last tick
    (nan: not reported); unreachable: the controller declared the goal unreachable at the end;
    saturation: the largest share of physics steps in one 0.1 s window with some joint at its
    torque limit; wall_s: wall time of the run [s] (untimed, a shared machine).
    """

    index: int
    converged: bool
    converge_s: float
    rest_s: float
    """Start of the first SETTLE_S-long converged stretch [s] (nan: none)."""
    tracking_q: float
    tracking_qdot: float
    saturated: bool
    position_error: float = math.nan
    orientation_error: float = math.nan
    unreachable: bool = False
    saturation: float = 0.0
    wall_s: float = math.nan


@dataclass
class PhysicsResult:
    """All runs of one driver on one arm."""

    arm: str
    driver: str
    runs: list[Run]
    rate: float = field(init=False)

    def __post_init__(self) -> None:
        self.rate = sum(r.converged for r in self.runs) / len(self.runs) if self.runs else math.nan

    def median(self, attr: str, converged_only: bool = True) -> float:
        """Median of a Run attribute over the (converged) runs."""
        values = [getattr(r, attr) for r in self.runs if r.converged or not converged_only]
        values = [v for v in values if math.isfinite(v)]
        return float(np.median(values)) if values else math.nan

    def p99(self, attr: str) -> float:
        """99th percentile of a Run attribute over every run."""
        values = [getattr(r, attr) for r in self.runs if math.isfinite(getattr(r, attr))]
        return float(np.percentile(values, 99)) if values else math.nan


@dataclass
class Stored:
    """What a results file holds: goals planned, runs by (arm, driver), RTF by arm."""

    n_goals: int = 0
    runs: dict[tuple[str, str], dict[int, Run]] = field(default_factory=dict)
    rtf: dict[str, float] = field(default_factory=dict)
    meta: list[dict[str, Any]] = field(default_factory=list)
    skipped_lines: int = 0

    def done(self, arm: str, driver: str) -> set[int]:
        """Goal indices already run on (arm, driver)."""
        return set(self.runs.get((arm, driver), {}))

    def results(self, arms: Iterable[str], drivers: Iterable[str]) -> list[PhysicsResult]:
        """A PhysicsResult per (arm, driver) that has runs, runs in goal order."""
        out: list[PhysicsResult] = []
        for arm in arms:
            for driver in drivers:
                by_index = self.runs.get((arm, driver), {})
                if by_index:
                    out.append(PhysicsResult(arm, driver, [by_index[i] for i in sorted(by_index)]))
        return out

    def arms(self) -> list[str]:
        """Arms with runs or an RTF, in first-seen order."""
        return list(dict.fromkeys([a for a, _ in self.runs] + list(self.rtf)))

    def drivers(self) -> list[str]:
        """Drivers with runs, in first-seen order."""
        return list(dict.fromkeys(d for _, d in self.runs))


def append_runs(path: Path, arm: str, driver: str, runs: Iterable[Run]) -> None:
    """Append one record per run, flushed (a chunk at a time)."""
    append_records(
        path,
        [{"kind": "run", "arm": arm, "driver": driver, **dataclasses.asdict(r)} for r in runs],
    )


def append_rtf(path: Path, arm: str, factor: float) -> None:
    """Append an arm's physics real-time factor."""
    append_records(path, [{"kind": "rtf", "arm": arm, "factor": factor}])


_FLOATS = {f.name for f in dataclasses.fields(Run) if f.type in ("float", float)}
_FIELDS = [f.name for f in dataclasses.fields(Run)]


def _run(record: dict[str, Any]) -> Run:
    values: dict[str, Any] = {k: record[k] for k in _FIELDS if k in record}
    for k in _FLOATS & values.keys():
        values[k] = math.nan if values[k] is None else float(values[k])
    return Run(**values)


def load(path: Path) -> Stored:
    """Read a results file; a later record of the same (arm, driver, goal) replaces an earlier.

    n_goals is the largest planned by any meta record. Lines that are not complete JSON records
    (a run killed mid-write) are counted in skipped_lines, not raised.
    """
    stored = Stored()

    def take(record: dict[str, Any]) -> bool:
        kind = record["kind"]
        if kind == "meta":
            stored.meta.append(record)
            stored.n_goals = max(stored.n_goals, int(record.get("n_goals", 0)))
        elif kind == "run":
            run = _run(record)
            stored.runs.setdefault((record["arm"], record["driver"]), {})[run.index] = run
        elif kind == "rtf":
            factor = record["factor"]
            stored.rtf[record["arm"]] = math.nan if factor is None else float(factor)
        else:
            return False
        return True

    stored.skipped_lines = read_records(path, take)
    return stored


__all__ = ["PhysicsResult", "Run", "append_meta", "append_rtf", "append_runs", "load"]
