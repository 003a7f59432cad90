"""`taskctl run` as a subprocess: JSON fields, exit codes, bad arguments, Zenoh and Rerun.

The `real`/`all` tests run a real `taskctl robot --sim` (or `router`, `serve`) subprocess on a
free loopback port and watch its joint states with a plain Zenoh client (multicast scouting
off); recordings are written to tmp_path and read back with Rerun's reader.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from _taskctl_net import PlainClient, Procs, RerunServer, Watch, free_endpoint, wait_until

from taskctl.cli.main import main
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import load_robot
from taskctl.model.rotations import quat_xyzw_to_matrix, rpy_to_quat_xyzw
from taskctl.record.entities import (
    JOINT_POSITION,
    JOINT_POSITION_COMMANDED,
    JOINT_VELOCITY,
    JOINT_VELOCITY_MEASURED,
    POSITION_ERROR,
    TRACKING_POSITION,
    TRACKING_VELOCITY,
)
from taskctl.record.reader import RecordingData

REPO = Path(__file__).resolve().parents[2]
ROBOTS = REPO / "robots"


HEADLESS = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
"""The environment without a display: mode `sim` (the robot files' default) spawns no viewer."""


def _taskctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "taskctl.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=HEADLESS,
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
        (["--goal", "0.1", "0.1", "0.3", "--record", "out.txt"], "expected a file name ending"),
        (
            ["--goal", "0.1", "0.1", "0.3", "--connect", "tcp/127.0.0.1:7447"],
            "Zenoh settings apply to modes 'real' and 'all', not 'run'",
        ),
        (
            ["--goal", "0.1", "0.1", "0.3", "--mode", "real", "--wait", "0"],
            "--wait: expected a positive number",
        ),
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


# --- real / all: the robot over Zenoh; recordings ---------------------------------------------


def _sim_robot(procs: Procs, clients: list[PlainClient], name: str) -> tuple[str, Watch]:
    """A `taskctl robot --sim` listening on a free port, and a watch on its joint states."""
    endpoint = free_endpoint()
    procs.start("robot", str(ROBOTS / f"{name}.dh"), "--sim", "--listen", endpoint)
    states = _watch_states(clients, endpoint, name)
    assert wait_until(lambda: states.get("q") is not None, 20), "the robot sends no state"
    return endpoint, states


def _watch_states(clients: list[PlainClient], endpoint: str, name: str) -> Watch:
    client = PlainClient(endpoint)
    clients.append(client)
    return client.watch(f"taskctl/{name}/state")


def _fk(path: Path, q: Any) -> Any:
    robot, _ = load_robot(path)
    return Configuration(robot, np.array(q, dtype=float)).end_effector_transform.translation


@pytest.mark.slow  # Zenoh processes or long runs: 10-60 s on a busy machine
def test_real_mode_drives_the_robot_over_zenoh_to_the_goal(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """--mode real: exit 0 converged, and the robot process's own q puts the tool at the goal."""
    path = ROBOTS / "zrobot.dh"
    endpoint, states = _sim_robot(procs, clients, "zrobot")
    goal = _reachable(path, 0.2)
    out = _taskctl(
        "run",
        str(path),
        "--mode",
        "real",
        "--connect",
        endpoint,
        "--goal",
        *goal,
        "--json",
        "--duration",
        "90",  # wall clock: a busy machine is slow, the goal is still reached
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["converged"] is True and data["within_limits"] is True
    assert data["position_error"] < 1e-4 and data["steps"] > 10
    # Independent of run's report: FK of the q the robot process publishes, after run exited.
    q = states.get("q")
    assert q is not None
    np.testing.assert_allclose(_fk(path, q), [float(x) for x in goal], atol=2e-4)
    assert "Traceback" not in out.stderr


@pytest.mark.slow  # Zenoh processes or long runs: 10-60 s on a busy machine
def test_all_mode_records_the_session_it_drives_over_zenoh(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """--mode all --record: the .rrd read back has the ticks, ending at run's q, error < 1e-4."""
    path = ROBOTS / "zrobot.dh"
    endpoint, _ = _sim_robot(procs, clients, "zrobot")
    record = tmp_path / "all.rrd"
    goal = _reachable(path, -0.15)
    out = _taskctl(
        "run", str(path), "--mode", "all", "--connect", endpoint, "--goal", *goal,
        "--record", str(record), "--json", "--duration", "90",  # wall clock: a busy machine
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    rec = RecordingData(record)
    t, q = rec.scalars(JOINT_POSITION)
    _, err = rec.scalars(POSITION_ERROR)
    assert len(t) >= data["steps"] and np.all(np.diff(t) >= 0)
    np.testing.assert_allclose(q[-1], data["q"], atol=1e-12)
    assert err[0, 0] > 1e-2 and err[-1, 0] < 1e-4


@pytest.mark.slow  # Zenoh processes and a physics robot: 10-60 s on a busy machine
def test_real_mode_records_the_measured_state_beside_the_command(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """--mode real --record on the MuJoCo robot: measured q and q̇ beside the command.

    Read back: every tick has the measured q and q̇ (the robot's state messages), the previous
    tick's command beside them and their differences as the tracking error. The measured q̇
    is the arm's own, not an echo of the command: it differs from it (the arm has inertia and
    lags) and it integrates to the measured motion.
    """
    path = ROBOTS / "zrobot.dh"
    endpoint = free_endpoint()
    # --watchdog 1: a loop starved for over 0.1 s on a busy machine disarms the guard (a stall),
    # and run has no new goal to arm it again
    procs.start(
        "robot", str(path), "--sim", "mujoco", "--listen", endpoint, "--watchdog", "1"
    )  # fmt: skip
    states = _watch_states(clients, endpoint, "zrobot")
    assert wait_until(lambda: states.get("qdot") is not None, 30), "the robot sends no state"
    record = tmp_path / "real.rrd"
    out = _taskctl(
        "run", str(path), "--mode", "real", "--connect", endpoint, "--goal",
        *_reachable(path, 0.25), "--record", str(record), "--json", "--duration", "90",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    rec = RecordingData(record)
    t, q = rec.scalars(JOINT_POSITION)
    _, qdot_cmd = rec.scalars(JOINT_VELOCITY)
    _, q_cmd = rec.scalars(JOINT_POSITION_COMMANDED)
    _, qdot_meas = rec.scalars(JOINT_VELOCITY_MEASURED)
    _, e_q = rec.scalars(TRACKING_POSITION)
    _, e_qdot = rec.scalars(TRACKING_VELOCITY)
    n = len(t)
    assert n >= data["steps"] > 10
    for rows in (qdot_cmd, q_cmd, qdot_meas, e_q, e_qdot):
        assert rows.shape == q.shape == (n, 3)
    assert np.all(np.isfinite(qdot_meas)) and np.all(np.isfinite(q_cmd[1:]))
    np.testing.assert_allclose(q[-1], data["q"], atol=1e-12)
    # the tracking error is the previous tick's command against this tick's measurement
    np.testing.assert_allclose(e_qdot[1:], qdot_cmd[:-1] - qdot_meas[1:], atol=1e-12)
    np.testing.assert_allclose(e_q[1:], q_cmd[1:] - q[1:], atol=1e-12)
    # the arm's own velocity: not the command, but what moved the measured q
    assert float(np.max(np.abs(qdot_meas[1:] - qdot_cmd[:-1]))) > 1e-3
    travel = q[-1] - q[0]
    integral = np.sum(0.5 * (qdot_meas[1:] + qdot_meas[:-1]) * np.diff(t)[:, None], axis=0)
    assert float(np.max(np.abs(integral - travel))) < 0.2 * float(np.max(np.abs(travel)))


def test_run_mode_record_holds_every_simulated_tick(tmp_path: Path) -> None:
    """--mode run --record: one joint-position row per tick, the last equal to the final q.

    The recording's missing folders are made (as serve --record does) and run says where the
    recording went.
    """
    path = ROBOTS / "zrobot.dh"
    record = tmp_path / "new" / "folder" / "run.rrd"
    out = _taskctl(
        "run", str(path), "--mode", "run", "--goal", *_reachable(path, 0.3),
        "--record", str(record), "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert f"taskctl run: recording written to {record}" in out.stderr
    data = json.loads(out.stdout)
    t, q = RecordingData(record).scalars(JOINT_POSITION)
    assert len(t) == data["steps"]
    np.testing.assert_allclose(t, np.arange(data["steps"]) * 0.01, atol=1e-9)
    np.testing.assert_allclose(q[-1], data["q"], atol=1e-12)


def test_spawn_without_a_display_is_one_line_and_exit_3() -> None:
    """--spawn with no DISPLAY/WAYLAND_DISPLAY: one error line saying what to do, exit 3."""
    path = ROBOTS / "zrobot.dh"
    out = _taskctl("run", str(path), "--mode", "run", "--goal", *_reachable(path, 0.3), "--spawn")
    assert out.returncode == 3, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("taskctl run: error: --spawn: cannot open the viewer: no display")
    assert "--record FILE.rrd" in lines[0] and "Traceback" not in out.stderr


@pytest.mark.slow  # Zenoh processes or long runs: 10-60 s on a busy machine
def test_connect_url_streams_the_session_to_a_viewer(rerun_server: RerunServer) -> None:
    """--connect rerun+http://...: a Rerun server (rerun --save) receives every tick."""
    path = ROBOTS / "zrobot.dh"
    url = rerun_server.url
    out = _taskctl(
        "run", str(path), "--mode", "run", "--goal", *_reachable(path, 0.2), "--connect", url,
        "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    steps = json.loads(out.stdout)["steps"]

    def all_ticks_saved() -> bool:
        try:
            return bool(len(RecordingData(rerun_server.saved).scalars(JOINT_POSITION)[0]) == steps)
        except Exception:  # the file is still being written
            return False

    assert wait_until(all_ticks_saved, 20)


@pytest.mark.slow  # Zenoh processes or long runs: 10-60 s on a busy machine
def test_real_mode_without_a_robot_exits_3(procs: Procs) -> None:
    """Nothing listening, or a router with no robot behind it: exit 3 with one error line."""
    path = ROBOTS / "zrobot.dh"
    endpoint = free_endpoint()
    args = ["run", str(path), "--mode", "real", "--goal", "0.1", "0.1", "0.3", "--wait", "1"]
    nobody = _taskctl(*args, "--connect", endpoint)
    assert nobody.returncode == 3 and "cannot open Zenoh session" in nobody.stderr
    procs.start("router", "--listen", endpoint)
    no_robot = _taskctl(*args, "--connect", endpoint, "--wait", "3")
    assert no_robot.returncode == 3, no_robot.stderr
    assert "no joint state on taskctl/zrobot/state within 3 s" in no_robot.stderr
    errors = [ln for ln in no_robot.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "Traceback" not in no_robot.stderr


@pytest.mark.slow  # Zenoh processes or long runs: 10-60 s on a busy machine
def test_real_mode_refuses_a_robot_that_serve_already_controls(
    procs: Procs, clients: list[PlainClient]
) -> None:
    """With `taskctl serve` controlling the robot, run exits 3 and never commands it."""
    path = ROBOTS / "zrobot.dh"
    endpoint = free_endpoint()
    procs.start("serve", str(path), "--listen", endpoint)
    states = _watch_states(clients, endpoint, "zrobot")
    procs.start("robot", str(path), "--sim", "--connect", endpoint)
    assert wait_until(lambda: states.get("q") is not None, 20)
    out = _taskctl(
        "run", str(path), "--mode", "real", "--connect", endpoint, "--goal",
        *_reachable(path, 0.3),
    )  # fmt: skip
    assert out.returncode == 3, out.stderr
    assert "another controller serves 'zrobot'" in out.stderr
    robot, _ = load_robot(path)
    np.testing.assert_allclose(states.get("q") or [], robot.initial_q, atol=1e-9)


@pytest.mark.slow  # Zenoh processes or long runs: 10-60 s on a busy machine
def test_stall_recovery_converges_where_local_stalls() -> None:
    """A PUMA 560 pose goal that stalls the purely local loop (`--local`) converges by default."""
    path = ROBOTS / "puma560.dh"
    robot, _ = load_robot(path)
    M = Configuration(
        robot, np.array([-0.95, 2.93, -2.5, 0.3, -1.28, -0.9])
    ).end_effector_transform
    quat = pin.Quaternion(M.rotation).coeffs()
    goal = ["--goal", *map(repr, M.translation.tolist()), "--quat", *map(repr, quat.tolist())]
    local = _taskctl("run", str(path), "--mode", "run", *goal, "--local", "--json")
    assert local.returncode == 1, local.stderr
    stalled = json.loads(local.stdout)
    assert not stalled["converged"] and stalled["orientation_error"] > 0.1
    full = _taskctl("run", str(path), "--mode", "run", *goal, "--json")
    assert full.returncode == 0, full.stderr
    out = json.loads(full.stdout)
    assert out["converged"] and out["within_limits"]
    reached = Configuration(robot, np.array(out["q"])).end_effector_transform
    assert np.linalg.norm(reached.translation - M.translation) < 1e-4


def test_python_dash_m_taskctl_is_the_command_line() -> None:
    """`python -m taskctl` runs the same CLI: a bad robot file exits 2 with one line."""
    out = subprocess.run(
        [sys.executable, "-m", "taskctl", "info", "/nonexistent.dh"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 2
    assert "/nonexistent.dh" in out.stderr and "Traceback" not in out.stderr


def test_top_level_help_is_for_users(capsys: pytest.CaptureFixture[str]) -> None:
    """`taskctl --help` says what taskctl is, lists the commands and names the docs."""
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "moves a serial robot arm to end-effector goals" in text
    for command in ("run", "serve", "robot", "goal", "status", "estop", "view", "info"):
        assert f"\n    {command} " in text, command
    assert "docs/robot-files.md" in text and "docs/protocol.md" in text and "README.md" in text
    assert "argparse" not in text  # the module docstring is for developers


def test_errors_name_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    """One prefix style: 'taskctl <command>: error: ...' (here from a bad robot file)."""
    assert main(["urdf", "/nonexistent.dh"]) == 2
    assert capsys.readouterr().err.startswith("taskctl urdf: error: /nonexistent.dh: no such file")
