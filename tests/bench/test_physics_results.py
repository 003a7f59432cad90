"""benchmarks.physics_results: runs appended chunk by chunk to a real file read back as written."""

from __future__ import annotations

import math
from pathlib import Path

from benchmarks.physics import plan_jobs
from benchmarks.physics_results import Run, append_meta, append_rtf, append_runs, load


def _run(index: int, converged: bool) -> Run:
    return Run(
        index,
        converged,
        converge_s=1.5 * index if converged else math.nan,
        rest_s=1.5 * index + 0.25 if converged else math.nan,
        tracking_q=1e-3 * index,
        tracking_qdot=0.5,
        saturated=not converged,
        position_error=2e-5,
        orientation_error=math.nan,
        unreachable=not converged,
        saturation=0.125,
        wall_s=3.0,
    )


def test_runs_read_back_equal_to_written_and_a_torn_line_is_skipped(tmp_path: Path) -> None:
    """Every field survives the file (nan as null), the last record of a goal wins."""
    path = tmp_path / "out" / "physics.jsonl"
    append_meta(path, n_goals=4)
    first = [_run(0, True), _run(1, False)]
    append_runs(path, "iiwa14", "mujoco", first)
    append_runs(path, "iiwa14", "kinematic", [_run(0, True)])
    append_meta(path, n_goals=6)
    append_runs(path, "iiwa14", "mujoco", [_run(1, True), _run(2, True)])
    append_rtf(path, "iiwa14", 7.5)
    with path.open("a", encoding="utf-8") as f:
        f.write('{"kind": "run", "arm": "iiwa14", "driver": "mujoco", "index": 3, "conv')
    stored = load(path)
    assert stored.n_goals == 6
    assert stored.skipped_lines == 1
    assert stored.done("iiwa14", "mujoco") == {0, 1, 2}
    assert stored.rtf == {"iiwa14": 7.5}
    mujoco, kinematic = stored.results(["iiwa14"], ["mujoco", "kinematic"])
    assert [r.index for r in mujoco.runs] == [0, 1, 2]
    assert mujoco.runs[0] == first[0]
    assert mujoco.runs[1] == _run(1, True)
    assert math.isnan(mujoco.runs[0].orientation_error)
    assert mujoco.rate == 1.0
    assert kinematic.runs == [_run(0, True)]


def test_resumed_plan_skips_the_goals_done_and_deals_arms_in_turn(tmp_path: Path) -> None:
    """The plan covers exactly the goals not in the file, arm by arm within each driver."""
    path = tmp_path / "physics.jsonl"
    append_runs(path, "ur5", "mujoco", [_run(i, True) for i in (0, 1, 2, 5)])
    jobs = plan_jobs(["iiwa14", "ur5"], ["mujoco", "kinematic"], 6, 3, load(path))
    assert jobs == [
        ("iiwa14", "mujoco", [0, 1, 2]),
        ("ur5", "mujoco", [3, 4]),
        ("iiwa14", "mujoco", [3, 4, 5]),
        ("iiwa14", "kinematic", [0, 1, 2]),
        ("ur5", "kinematic", [0, 1, 2]),
        ("iiwa14", "kinematic", [3, 4, 5]),
        ("ur5", "kinematic", [3, 4, 5]),
    ]
