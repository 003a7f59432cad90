"""The quick-start demo (`make demo`): a simulated UR5 and the controller daemon over Zenoh.

Starts `taskctl robot robots/ur5.dh --sim [DRIVER]` (`make demo`: the kinematic robot;
`make demo-physics`: `--sim mujoco`, the MuJoCo physics robot) and `taskctl serve
robots/ur5.dh --record out/demo.rrd` (out/demo-physics.rrd) as processes on loopback,
publishes three goals as a client, prints the errors shrinking until each goal is reached,
stops both processes with SIGINT and checks that they exit 0. Bounded in time; exits 1 if a
goal is not reached, 3 if the processes do not start.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np
import pinocchio as pin

from taskctl.link.messages import Goal, decode_status, encode_goal
from taskctl.link.session import DEFAULT_ENDPOINT, Link, LinkSettings, robot_keys
from taskctl.model.robot_model import RobotModel, load_robot

REPO = Path(__file__).resolve().parents[2]
GOAL_OFFSETS = (
    (0.25, -0.2, 0.2, 0.15, 0.2, -0.15),
    (-0.3, 0.1, -0.25, 0.2, -0.2, 0.3),
    (0.05, 0.15, 0.1, -0.3, 0.1, 0.2),
)
"""Joint offsets from the initial pose: each goal is FK(q0 + offset), reachable."""
GOAL_TIMEOUT_S = 30.0
START_TIMEOUT_S = 60.0


def _endpoint() -> str:
    """DEFAULT_ENDPOINT if its port is free, else a free loopback port."""
    host, port = DEFAULT_ENDPOINT.removeprefix("tcp/").rsplit(":", 1)
    with socket.socket() as sock:
        try:
            sock.bind((host, int(port)))
            return DEFAULT_ENDPOINT
        except OSError:
            pass
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def _goal_pose(robot: RobotModel, offset: tuple[float, ...]) -> Goal:
    q = np.clip(robot.initial_q + np.array(offset), robot.lower, robot.upper)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    pose = data.oMf[robot.end_effector_id]
    quat = pin.Quaternion(pose.rotation).coeffs()  # (x, y, z, w)
    return Goal(position=np.array(pose.translation), quat_xyzw=np.array(quat))


class _Status:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.latest: dict[str, Any] = {}

    def on_payload(self, payload: bytes) -> None:
        obj = decode_status(payload)
        with self.lock:
            self.latest = obj

    def get(self) -> dict[str, Any]:
        with self.lock:
            return dict(self.latest)


def _start(args: list[str], log: IO[bytes]) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "taskctl.cli.main", *args],
        cwd=REPO,
        stdout=log,
        stderr=log,
        env=env,
    )


def _stop(proc: subprocess.Popen[bytes], name: str) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(20.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
        print(f"  {name} did not stop within 20 s after SIGINT: killed")
        return rc if rc else 1
    print(f"  {name} exited {rc}")
    return rc


def run_demo(robot_file: Path, out: Path, driver: str = "kinematic") -> int:
    """Run the demo with the robot driver `driver` (kinematic, mujoco); return the exit status."""
    robot, _ = load_robot(robot_file)
    keys = robot_keys(robot.name)
    out.mkdir(parents=True, exist_ok=True)
    name = (
        "demo" if driver == "kinematic" else f"demo-{'physics' if driver == 'mujoco' else driver}"
    )
    record = out / f"{name}.rrd"
    endpoint = _endpoint()
    print(
        f"taskctl demo: {robot.name} ({robot.nq} joints, {driver} robot) over Zenoh on {endpoint}"
    )
    serve_log = (out / f"{name}-serve.log").open("wb")
    robot_log = (out / f"{name}-robot.log").open("wb")
    serve = _start(
        ["serve", str(robot_file), "--listen", endpoint, "--record", str(record)], serve_log
    )
    sim = _start(["robot", str(robot_file), "--sim", driver, "--connect", endpoint], robot_log)
    print(
        f"  started taskctl serve (pid {serve.pid}) and taskctl robot --sim {driver} "
        f"(pid {sim.pid})"
    )
    reached = 0
    status = _Status()
    link: Link | None = None
    try:
        start = time.monotonic()
        while link is None:
            try:
                link = Link.open(LinkSettings(connect=(endpoint,)), "connect", wait_s=0.5)
            except Exception:
                if serve.poll() is not None or time.monotonic() - start > START_TIMEOUT_S:
                    print("  taskctl serve did not start; see", serve_log.name)
                    return 3
        link.subscribe(keys.status, status.on_payload)
        while status.get().get("robot_alive") is not True:
            if time.monotonic() - start > START_TIMEOUT_S or serve.poll() is not None:
                print("  the robot never appeared; see", robot_log.name)
                return 3
            time.sleep(0.05)
        print(f"  controller and robot are up ({time.monotonic() - start:.1f} s)")
        publisher = link.publisher(keys.goal, reliable=True)
        publisher.wait_matched(2.0)
        for n, offset in enumerate(GOAL_OFFSETS, 1):
            goal = _goal_pose(robot, offset)
            payload = encode_goal(goal)
            print(f"goal {n}/{len(GOAL_OFFSETS)}: {keys.goal} {payload.decode()}")
            publisher.put(payload)
            if _follow(status, goal, n):
                reached += 1
            else:
                print(f"  goal {n} not reached within {GOAL_TIMEOUT_S:g} s")
                break
    finally:
        if link is not None:
            link.close()
        print("stopping (SIGINT):")
        codes = [_stop(serve, "taskctl serve"), _stop(sim, "taskctl robot")]
        serve_log.close()
        robot_log.close()
    ok = reached == len(GOAL_OFFSETS) and codes == [0, 0]
    print(f"{reached}/{len(GOAL_OFFSETS)} goals reached; logs: {serve_log.name}, {robot_log.name}")
    if record.is_file():
        print(f"recording: {record} ({record.stat().st_size / 1e6:.1f} MB)")
        print(f"  view it: {Path(sys.executable).parent / 'rerun'} {record}")
    return 0 if ok else 1


def _follow(status: _Status, goal: Goal, n: int) -> bool:
    """Print progress until the controller reports the goal converged (True) or time runs out."""
    start = time.monotonic()
    next_print = start
    target = goal.position.tolist()
    while time.monotonic() - start < GOAL_TIMEOUT_S:
        s = status.get()
        in_force = (s.get("goal") or {}).get("position")
        current = in_force is not None and np.allclose(in_force, target)
        now = time.monotonic()
        if current and s.get("converged"):
            print(
                f"  reached goal {n} in {now - start:.1f} s: position error "
                f"{s['position_error']:.2e} m, orientation error "
                f"{(s.get('orientation_error') or 0.0):.2e} rad"
            )
            return True
        if current and now >= next_print and s.get("position_error") is not None:
            oe = s.get("orientation_error")
            print(
                f"  t={now - start:4.1f} s  {s['state']:<9} position error "
                f"{s['position_error']:.4f} m"
                + ("" if oe is None else f", orientation error {oe:.4f} rad")
                + f"  ({s.get('rate_hz') or 0:.0f} Hz, solve {s.get('solve_time_us') or 0:.0f} µs)"
            )
            next_print = now + 1.0
        time.sleep(0.02)
    return False


def main(argv: list[str] | None = None) -> int:
    """`python -m taskctl.cli.demo [ROBOT_FILE] [--out DIR]`."""
    parser = argparse.ArgumentParser(prog="python -m taskctl.cli.demo", description=__doc__)
    parser.add_argument("robot_file", nargs="?", default=str(REPO / "robots" / "ur5.dh"))
    parser.add_argument("--out", default=str(REPO / "out"), help="recording and logs folder")
    parser.add_argument(
        "--sim",
        default="kinematic",
        metavar="DRIVER",
        help="the simulated robot: kinematic (default) or mujoco (physics)",
    )
    args = parser.parse_args(argv)
    try:
        return run_demo(Path(args.robot_file), Path(args.out), args.sim)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
