"""Helpers for the tests that run processes: subprocesses, a Rerun server, a Zenoh client, FK.

The fixtures (procs, clients, rerun_server) are registered in tests/conftest.py.

The client here is written from docs/protocol.md with `zenoh` directly (not taskctl.link.session):
client mode, one connect endpoint, multicast scouting off, JSON payloads with the encoding
"application/json".
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun_cli
import zenoh
from numpy.typing import NDArray

from urdf_gen.loader import load_robot_file
from urdf_gen.robot_file import DhParameters

REPO = Path(__file__).resolve().parents[1]
ROBOTS = REPO / "robots"
DEPLOY = REPO / "deploy"
TASKCTL = [sys.executable, "-m", "taskctl.cli.main"]

FloatArray = NDArray[np.float64]


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port that was free a moment ago."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


WAIT_SLACK = float(os.environ.get("TASKCTL_TEST_WAIT_SLACK", "4"))
"""Every wait_until bound is multiplied by this: the bounds are what an idle machine needs, and
on a busy 2-core one processes start and answer several times slower. A wait ends as soon as
its condition holds, so the slack costs a green run nothing."""


def wait_until(condition: Callable[[], bool], timeout_s: float, poll_s: float = 0.02) -> bool:
    """Poll `condition` until it holds (True) or `timeout_s` · WAIT_SLACK passes (False)."""
    deadline = time.monotonic() + timeout_s * WAIT_SLACK
    while True:
        if condition():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(poll_s)


class Proc:
    """A taskctl subprocess; stop() sends SIGINT and waits, kill() is SIGKILL."""

    def __init__(self, args: Sequence[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.args = list(args)
        self.log_path = log
        self._log = log.open("wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        self.popen = subprocess.Popen(
            [*TASKCTL, *self.args], cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT, env=env
        )

    def signal(self, sig: int) -> None:
        """Send `sig` if the process is still running."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)

    def wait(self, timeout_s: float) -> int | None:
        """The exit status, or None if still running after `timeout_s`."""
        try:
            return self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGINT, wait; SIGKILL if it does not exit in time. Returns the exit status."""
        self.signal(signal.SIGINT)
        rc = self.wait(timeout_s)
        if rc is None:
            self.popen.kill()
            rc = self.popen.wait()
        self._log.close()
        return rc

    def kill(self) -> None:
        """SIGKILL and reap."""
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait()

    def output(self) -> str:
        """Everything the process printed so far (also after stop())."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def rss_kib(self) -> int:
        """Resident set size from /proc [KiB]."""
        return _rss_kib(self.popen.pid)

    def children_rss_kib(self) -> int:
        """Resident set size of this process's children together [KiB]; 0 without any.

        For serve: its recording process (taskctl.record.recording_process).
        """
        total = 0
        for child in children_of(self.popen.pid):
            try:
                total += _rss_kib(child)
            except (FileNotFoundError, ProcessLookupError):
                pass  # it exited meanwhile
        return total


def children_of(pid: int) -> list[int]:
    """The pids of the children of every thread of `pid` (/proc).

    Threads that end meanwhile (serve's come and go) are skipped.
    """
    children: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            children += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return children


def _rss_kib(pid: int) -> int:
    """VmRSS of process `pid` from /proc [KiB]."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS in /proc/{pid}/status")


TEST_ROBOT_WATCHDOG_S = 0.5
"""The watchdog of the robots tests start (see Procs.start) [s]."""
TEST_ROBOT_MAX_AGE_S = 2.0
"""The command max age of the robots tests start (see Procs.start) [s]."""


class Procs:
    """Start taskctl processes into a test's tmp_path; stop_all() in teardown."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.state_dir = tmp_path / "state"
        self.running: list[Proc] = []

    def start(self, *args: str) -> Proc:
        """Start `taskctl ARGS...`.

        `taskctl robot` gets `--watchdog 0.5` and `--max-age 2` unless the test gives them: on
        a loaded shared machine a process can be starved for more than the 0.1 s default (and
        a command delayed past 0.25 s), and after a watchdog stop the robot waits for a new
        goal (supervised resume), which a test that tracks one goal would not send.
        """
        if args and args[0] == "robot" and "--watchdog" not in args:
            args = (*args, "--watchdog", str(TEST_ROBOT_WATCHDOG_S))
        if args and args[0] == "robot" and "--max-age" not in args:
            args = (*args, "--max-age", str(TEST_ROBOT_MAX_AGE_S))
        proc = Proc(
            args,
            self.tmp_path / f"{len(self.running)}-{args[0]}.log",
            {"TASKCTL_STATE_DIR": str(self.state_dir)},  # this test's e-stop latches only
        )
        self.running.append(proc)
        return proc

    def stop_all(self) -> None:
        """Stop every process (SIGINT, then SIGKILL)."""
        for proc in reversed(self.running):
            if proc.popen.poll() is None:
                proc.stop()
            elif not proc._log.closed:
                proc._log.close()


class Watch:
    """The latest JSON value (and a bounded history) of one key, with arrival times."""

    def __init__(self, maxlen: int = 5000) -> None:
        self.lock = threading.Lock()
        self.latest: dict[str, Any] | None = None
        self.history: deque[tuple[float, dict[str, Any]]] = deque(maxlen=maxlen)
        self.encodings: set[str] = set()
        self.count = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Store the sample's JSON value and its encoding."""
        value = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.latest = value
            self.history.append((time.monotonic(), value))
            self.encodings.add(str(sample.encoding))
            self.count += 1

    def get(self, name: str, default: Any = None) -> Any:
        """A field of the latest value."""
        with self.lock:
            return default if self.latest is None else self.latest.get(name, default)

    def snapshot(self) -> dict[str, Any] | None:
        """The latest value."""
        with self.lock:
            return None if self.latest is None else dict(self.latest)


class PlainClient:
    """A plain Zenoh client of the taskctl protocol (docs/protocol.md), for the tests."""

    def __init__(self, endpoint: str, timeout_s: float = 15.0) -> None:
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        deadline = time.monotonic() + timeout_s
        while True:  # the listener may still be starting
            try:
                self.session = zenoh.open(config)
                break
            except zenoh.ZError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self._entities: list[Any] = []

    def watch(self, key: str) -> Watch:
        """Subscribe to `key`; return its Watch."""
        w = Watch()
        self._entities.append(self.session.declare_subscriber(key, w.on_sample))
        return w

    def put(self, key: str, payload: bytes | dict[str, Any], *, block: bool = True) -> None:
        """Put JSON (a dict is serialised) with the JSON encoding."""
        data = json.dumps(payload).encode() if isinstance(payload, dict) else payload
        self.session.put(
            key,
            data,
            encoding="application/json",
            congestion_control=zenoh.CongestionControl.BLOCK
            if block
            else zenoh.CongestionControl.DROP,
        )

    def alive(self, key: str) -> bool:
        """True if a liveliness token matches `key`."""
        replies = list(self.session.liveliness().get(key, timeout=1.0))
        return any(r.ok is not None for r in replies)

    def close(self) -> None:
        """Close the session."""
        self.session.close()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub


# --- independent forward kinematics: a hand-written DH product -----------------------------------


def _dh(p: DhParameters, theta: float, d: float) -> FloatArray:
    """Standard DH: Rz(θ)·Tz(d)·Tx(a)·Rx(α)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(p.alpha), math.sin(p.alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, p.a * ct],
            [st, ct * ca, -ct * sa, p.a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


class DhArm:
    """FK of a standard-DH robot file, computed without urdf_gen.emit or Pinocchio."""

    def __init__(self, path: Path) -> None:
        self.rf = load_robot_file(path)
        if self.rf.convention != "standard" or self.rf.base or self.rf.tool:
            raise AssertionError("DhArm handles standard DH without base/tool only")
        self.name = self.rf.name
        self.q0 = np.array([j.initial_position for j in self.rf.joints])

    def pose(self, q: Sequence[float] | FloatArray) -> FloatArray:
        """World pose (4×4) of the end effector at q."""
        T = np.eye(4)
        for joint, qi in zip(self.rf.joints, q, strict=True):
            if joint.type == "revolute":
                T = T @ _dh(joint.dh, float(qi), joint.dh.d)
            else:
                T = T @ _dh(joint.dh, joint.dh.theta, float(qi))
        ee = self.rf.end_effector
        return T @ _dh(ee, ee.theta, ee.d)

    def position(self, q: Sequence[float] | FloatArray) -> FloatArray:
        """End-effector position [m] at q."""
        return self.pose(q)[:3, 3]


def quat_xyzw(R: FloatArray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = float(np.trace(R))
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        w, x, y, z = (
            0.25 * s,
            (R[2, 1] - R[1, 2]) / s,
            (R[0, 2] - R[2, 0]) / s,
            (R[1, 0] - R[0, 1]) / s,
        )
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (
            (R[2, 1] - R[1, 2]) / s,
            0.25 * s,
            (R[0, 1] + R[1, 0]) / s,
            (R[0, 2] + R[2, 0]) / s,
        )
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (
            (R[0, 2] - R[2, 0]) / s,
            (R[0, 1] + R[1, 0]) / s,
            0.25 * s,
            (R[1, 2] + R[2, 1]) / s,
        )
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (
            (R[1, 0] - R[0, 1]) / s,
            (R[0, 2] + R[2, 0]) / s,
            (R[1, 2] + R[2, 1]) / s,
            0.25 * s,
        )
    return [x, y, z, w]


def rotation_angle(Ra: FloatArray, Rb: FloatArray) -> float:
    """Angle [rad] of the rotation from Ra to Rb."""
    c = (float(np.trace(Ra.T @ Rb)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


# --- fixtures (re-exported by conftest.py) ---------------------------------------------------


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    """Start taskctl subprocesses; every one still running is stopped at teardown."""
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.stop_all()


@pytest.fixture
def clients() -> Iterator[list[PlainClient]]:
    """Append PlainClients here; each is closed at teardown."""
    opened: list[PlainClient] = []
    try:
        yield opened
    finally:
        for c in opened:
            c.close()


class RerunServer:
    """`rerun --bind 127.0.0.1 --port PORT --save FILE`: a Rerun server that saves what it gets.

    The binary itself: the `rerun` script would run it as a child that outlives the script.
    """

    def __init__(self, saved: Path) -> None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            self.port = int(sock.getsockname()[1])
        self.saved = saved
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        binary = str(Path(rerun_cli.__file__).with_name("rerun"))
        self.popen = subprocess.Popen(
            [binary, "--bind", "127.0.0.1", "--port", str(self.port), "--save", str(saved)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        if not wait_until(saved.exists, 20):
            self.stop()
            raise AssertionError("rerun --save did not start")

    def stop(self) -> None:
        """SIGTERM, then SIGKILL if it does not exit within 10 s."""
        self.popen.terminate()
        try:
            self.popen.wait(10)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(5)


@pytest.fixture
def rerun_server(tmp_path: Path) -> Iterator[RerunServer]:
    """A running RerunServer saving to tmp_path/streamed.rrd; stopped at teardown."""
    server = RerunServer(tmp_path / "streamed.rrd")
    try:
        yield server
    finally:
        server.stop()


def holds_still(state: Watch, states: int, timeout_s: float = 60.0) -> bool:
    """True when q is exactly the same in each of the next `states` joint states.

    Counts messages, not seconds, so a loaded machine makes it slower, never wrong; False when
    q changes or the states stop coming within timeout_s.
    """
    with state.lock:
        start = state.count
        q0 = None if state.latest is None else state.latest["q"]
    deadline = time.monotonic() + timeout_s
    while True:
        with state.lock:
            seen = state.count - start
            recent = [value["q"] for _, value in list(state.history)[-seen:]] if seen else []
        if any(q != q0 for q in recent):
            return False
        if seen >= states:
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
