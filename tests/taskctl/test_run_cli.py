"""`taskctl run` as a subprocess: JSON fields, exit codes and bad arguments."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taskctl.configuration import Configuration
from taskctl.model import load_robot
from taskctl.rotations import rpy_to_quat_xyzw
from taskctl.tasks import quat_xyzw_to_matrix

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _taskctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "taskctl.cli", *args],
        capture_output=True,
        text=True,
        timeout=100,
        check=False,
    )


def _reachable(path: Path, dq: float) -> list[str]:
    robot, _ = load_robot(path)
    p = Configuration(robot, robot.initial_q + dq).end_effector_transform.translation
    return [f"{x:.9f}" for x in p]


def test_json_run_converges_with_every_field() -> None:
    """A reachable position goal on the seed robot: exit 0 and one JSON object with the fields."""
    path = ROBOTS / "zrobot.dh"
    out = _taskctl("run", str(path), "--goal", *_reachable(path, 0.3), "--json", "--mode", "run")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["converged"] is True and data["within_limits"] is True
    assert data["position_error"] < 1e-4 and data["orientation_error"] is None
    assert isinstance(data["steps"], int) and data["steps"] > 1
    assert len(data["q"]) == 3 and data["solve_time_us"] > 0.0


def test_full_pose_goal_with_rpy_reports_orientation_error() -> None:
    """--rpy on a 6-DOF arm converges and reports an orientation error under 1e-3 rad."""
    path = ROBOTS / "ur5.dh"
    robot, _ = load_robot(path)
    M = Configuration(robot, robot.initial_q + 0.2).end_effector_transform
    R = M.rotation
    roll, pitch, yaw = (
        np.arctan2(R[2, 1], R[2, 2]),
        -np.arcsin(R[2, 0]),
        np.arctan2(R[1, 0], R[0, 0]),
    )
    np.testing.assert_allclose(
        quat_xyzw_to_matrix(rpy_to_quat_xyzw(roll, pitch, yaw)), R, atol=1e-9
    )
    goal = [f"{x:.9f}" for x in M.translation]
    rpy = [f"{x:.12f}" for x in (roll, pitch, yaw)]
    out = _taskctl("run", str(path), "--goal", *goal, "--rpy", *rpy, "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["converged"] and data["orientation_error"] < 1e-3


def test_unreachable_goal_exits_1_with_converged_false() -> None:
    """A goal far out of reach: exit 1, converged false, still within limits."""
    out = _taskctl(
        "run", str(ROBOTS / "zrobot.dh"), "--goal", "3", "0", "0", "--duration", "2", "--json"
    )
    assert out.returncode == 1, out.stderr
    data = json.loads(out.stdout)
    assert data["converged"] is False and data["within_limits"] is True


def test_human_summary_without_json() -> None:
    """Without --json the summary says whether it converged."""
    path = ROBOTS / "zrobot.dh"
    out = _taskctl("run", str(path), "--goal", *_reachable(path, 0.2))
    assert out.returncode == 0 and "converged after" in out.stdout


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--goal", "0.1", "nan", "0.3"], "--goal: expected finite numbers"),
        (["--goal", "0.1", "0.3"], "argument --goal: expected 3 arguments"),
        (["--goal", "0.1", "0.1", "0.3", "--dt", "-0.01"], "--dt: expected a positive number"),
        (["--goal", "0.1", "0.1", "0.3", "--dt", "0"], "--dt: expected a positive number"),
        (["--goal", "0.1", "0.1", "0.3", "--quat", "0", "0", "0", "2"], "--quat: expected a unit"),
        (["--goal", "0.1", "0.1", "0.3", "--solver", "magic"], "invalid choice: 'magic'"),
        (["--goal", "0.1", "0.1", "0.3", "--mode", "real"], "mode 'real' needs the Zenoh link"),
        (
            ["--goal", "0.1", "0.1", "0.3", "--solver", "weighted", "--qp-solver", "nope"],
            "unknown QP solver 'nope'",
        ),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args: list[str], match: str) -> None:
    """Bad arguments exit 2 with a single error line on stderr and no traceback."""
    mode = [] if "--mode" in args else ["--mode", "run"]
    out = _taskctl("run", str(ROBOTS / "zrobot.dh"), *args, *mode)
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln]
    assert len(errors) == 1 and match in errors[0], out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""
