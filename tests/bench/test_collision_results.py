"""benchmarks/collision_results.py and collision_report.py: the results file and the splice."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from benchmarks.collision_report import splice_targets
from benchmarks.collision_results import append_goals, append_meta, load, scenario_result
from benchmarks.collision_scenario import GoalRun, segment_distance


def _run(index: int, **kw: object) -> GoalRun:
    base: dict[str, object] = {"radius": 0.05, "path_distance": 0.0, "min_distance": 0.0108}
    base.update(kw)
    return GoalRun(index, skipped=False, **base)  # type: ignore[arg-type]


def test_goal_runs_round_trip_and_a_later_record_wins(tmp_path: Path) -> None:
    """Goals read back as written (nan kept), a re-run goal replaces its first record."""
    out = tmp_path / "c.jsonl"
    append_meta(out, n_goals=4)
    append_goals(out, "panda", [_run(0, converged=True), GoalRun(1, skipped=True)])
    append_goals(out, "panda", [_run(0, blocked=True, min_distance=0.0105)])
    with out.open("a", encoding="utf-8") as f:
        f.write('{"kind": "goal", "arm": "pan')  # a torn last line
    stored = load(out)
    assert stored.n_goals == 4 and stored.skipped_lines == 1
    assert stored.done() == {"panda": {0, 1}}
    assert math.isnan(stored.goals["panda"][1].radius)
    (s,) = stored.scenarios()
    assert (s.goals, s.skipped, s.converged, s.blocked, s.planned) == (2, 1, 0, 1, 4)
    assert s.min_distance == 0.0105 and s.through == 1


def test_scenario_counts_split_the_unconverged_runs() -> None:
    """Blocked, stalled elsewhere and timed out partition the unconverged runs."""
    runs = [
        _run(0, converged=True, ticks=10),
        _run(1, blocked=True),
        _run(2, stalled=True),
        _run(3, position_error=5e-4),
        _run(4, position_error=0.1, collision=True, path_distance=0.06),
    ]
    s = scenario_result("iiwa14", runs)
    assert (s.converged, s.blocked, s.stalled_elsewhere, s.timed_out) == (1, 1, 1, 2)
    assert (s.timed_out_near, s.collisions, s.through, s.steps_median) == (1, 1, 4, 10.0)


def test_segment_distance_is_the_distance_to_the_nearest_point() -> None:
    """Inside the segment: the perpendicular distance; beyond an end: the distance to it."""
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    assert segment_distance(np.array([0.5, 0.3, 0.4]), a, b) == 0.5
    assert segment_distance(np.array([2.0, 0.0, 0.0]), a, b) == 1.0


def test_target_rows_are_replaced_in_place_and_the_rest_kept(tmp_path: Path) -> None:
    """The scenario rows give way to new ones where they stood; the step and others stay."""
    doc = tmp_path / "r.md"
    doc.write_text(
        "## Targets\n\n| target | goal | measured | verdict |\n|---|---|---|---|\n"
        "| other | 1 | 1 | PASS |\n| step median with self-collision, panda | x | y | z |\n"
        "| obstacle scenario, panda: old | 0 | 0 of 9 | PASS |\n| last | 2 | 2 | PASS |\n",
        encoding="utf-8",
    )
    s = scenario_result("panda", [_run(0), _run(1, collision=True)], 200)
    splice_targets(doc, [], [s])
    lines = doc.read_text(encoding="utf-8").splitlines()
    assert lines[4:6] == [
        "| other | 1 | 1 | PASS |",
        "| step median with self-collision, panda | x | y | z |",
    ]
    assert lines[6].startswith(
        "| obstacle scenario, panda: runs with a pair below the margin | 0 | 1 of 2 (2 of 200"
    )
    assert lines[6].endswith("**FAIL** |") and lines[7] == "| last | 2 | 2 | PASS |"
