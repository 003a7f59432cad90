"""Faults and attacks against a running robot and controller (#14), measured: `make attack`.

Real `taskctl router`, `serve` and `robot` processes on loopback; a plain Zenoh session plays
the attacker or the operator. Each scenario prints rows of the table in docs/security.md.
Timing figures depend on the machine's load: measurements, not assertions (the tests in
tests/integration/test_robot_guard.py check the behaviour). `--rows forged,flood,...`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

REPO = Path(__file__).resolve().parent.parent
ROBOT_FILE = str(REPO / "robots" / "ur5.dh")
KEY = "taskctl/ur5"
V_MAX = 2.0
A_MAX = 20.0


def _taskctl() -> list[str]:
    exe = Path(sys.executable).with_name("taskctl")
    return [str(exe)] if exe.exists() else [shutil.which("taskctl") or "taskctl"]


def _endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def wait_until(cond: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


class Stream:
    """The latest values of one key with their arrival times (monotonic)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: deque[tuple[float, dict[str, Any]]] = deque(maxlen=20000)

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Keep one sample."""
        value = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.items.append((time.monotonic(), value))

    def latest(self) -> dict[str, Any]:
        """The latest value ({} before the first)."""
        with self.lock:
            return self.items[-1][1] if self.items else {}

    def since(self, t: float) -> list[tuple[float, dict[str, Any]]]:
        """(arrival, value) of the samples that arrived after t."""
        with self.lock:
            return [(ti, v) for ti, v in self.items if ti >= t]


class Cell:
    """A router, robot and (optionally) serve, and an observer session."""

    def __init__(self, tmp: Path, serve: bool = True, serve_args: tuple[str, ...] = ()) -> None:
        self.tmp = tmp
        self.endpoint = _endpoint()
        self.env = dict(os.environ, TASKCTL_STATE_DIR=str(tmp / "state"), PYTHONUNBUFFERED="1")
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.start("router", "router", "--listen", self.endpoint)
        if serve:
            self.start("serve", "serve", ROBOT_FILE, "--connect", self.endpoint, *serve_args)
        self.start("robot", "robot", ROBOT_FILE, "--connect", self.endpoint)
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        self.session = self._open(config)
        self.state, self.health, self.status = Stream(), Stream(), Stream()
        self.command = Stream()
        self._subs = [
            self.session.declare_subscriber(f"{KEY}/{k}", s.on_sample)
            for k, s in (
                ("state", self.state),
                ("health", self.health),
                ("status", self.status),
                ("command", self.command),
            )
        ]
        assert wait_until(lambda: bool(self.health.latest()), 60), "robot did not start"
        if serve:
            assert wait_until(lambda: self.health.latest().get("epoch") is not None, 60)

    @staticmethod
    def _open(config: zenoh.Config) -> zenoh.Session:
        deadline = time.monotonic() + 30
        while True:
            try:
                return zenoh.open(config)
            except zenoh.ZError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """Start `taskctl ARGS` logging into the scenario's folder."""
        log = (self.tmp / f"{name}.log").open("ab")
        proc = subprocess.Popen([*_taskctl(), *args], stdout=log, stderr=log, env=self.env)
        self.procs[name] = proc
        return proc

    def stop(self, name: str) -> int:
        """SIGINT one process, SIGKILL if it does not exit in 10 s."""
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                return proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
        return proc.wait()

    def put(self, leaf: str, obj: dict[str, Any] | bytes) -> None:
        """Put JSON on taskctl/ur5/<leaf>."""
        data = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
        self.session.put(f"{KEY}/{leaf}", data, encoding="application/json")

    def q(self) -> np.ndarray[Any, Any]:
        """The latest measured q [rad]."""
        return np.array(self.state.latest().get("q", [np.nan] * 6), dtype=float)

    def motion_during(self, seconds: float, q0: np.ndarray[Any, Any] | None = None) -> float:
        """The largest |q − q0| over the next `seconds` [rad]."""
        q0 = self.q() if q0 is None else q0
        end = time.monotonic() + seconds
        worst = 0.0
        while time.monotonic() < end:
            worst = max(worst, float(np.max(np.abs(self.q() - q0))))
            time.sleep(0.005)
        return worst

    def close(self) -> None:
        """Close the session, stop every process."""
        for sub in self._subs:
            sub.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stub
        self.session.close()  # type: ignore[no-untyped-call]
        for name in reversed(list(self.procs)):
            self.stop(name)


def _command(q: list[float], qdot: list[float], seq: int, **extra: Any) -> dict[str, Any]:
    return {"q": q, "qdot": qdot, "stamp": time.time(), "seq": seq, **extra}


Row = tuple[str, str, str]


def forged_commands(tmp: Path) -> list[Row]:
    """Commands without the lease, with a stolen id and an old stamp, and 50 rad/s."""
    cell = Cell(tmp, serve=False)
    rows: list[Row] = []
    try:
        q0 = cell.q()
        for i in range(100):  # 100 ms of 1 kHz, 50 rad/s, no lease
            cell.put("command", _command(q0.tolist(), [50.0] * 6, i + 1))
            time.sleep(0.001)
        moved = cell.motion_during(0.5, q0)
        dropped = cell.health.latest().get("dropped")
        rows.append(
            (
                "`command` at 50 rad/s from a sender without the lease (the issue's first case)",
                "dropped: sender is not the lease holder",
                f"motion {moved:.3g} rad; {dropped} dropped",
            )
        )
        token = cell.session.liveliness().declare_token(f"{KEY}/lease/attacker")
        assert wait_until(lambda: cell.health.latest().get("holder") == "attacker", 10)
        lease = {"controller": "attacker", "epoch": 1, "epoch_stamp": time.time()}
        old = _command(q0.tolist(), [1.0] * 6, 1000, **lease)
        old["stamp"] -= 3600
        cell.put("command", old)
        moved = cell.motion_during(0.5, q0)
        rows.append(
            (
                "a holder's command stamped an hour ago",
                "dropped: stale (max age 0.25 s)",
                f"motion {moved:.3g} rad; `{cell.health.latest().get('last_reason')}`",
            )
        )
        for i in range(100):
            cell.put("command", _command(q0.tolist(), [50.0] * 6, 2000 + i, **lease))
            time.sleep(0.001)
        moved = cell.motion_during(0.5, q0)
        rows.append(
            (
                "the lease holder commands 50 rad/s (limit 2)",
                "dropped: more than 2x the velocity limit",
                f"motion {moved:.3g} rad",
            )
        )
        start = time.monotonic()
        t0 = time.time()
        for i in range(500):  # 0.5 s of 3 rad/s at 1 kHz
            cell.put("command", _command(cell.q().tolist(), [3.0] * 6, 3000 + i, **lease))
            time.sleep(0.001)
        states = [v for _, v in cell.state.since(start)]
        q = np.array([s["q"] for s in states])
        qd = np.array([s.get("qdot") or [0.0] * 6 for s in states])
        dt = np.diff([s["stamp"] for s in states])
        acc = np.abs(np.diff(qd, axis=0)) / np.maximum(dt, 1e-4)[:, None]
        elapsed = time.time() - t0
        rows.append(
            (
                "the lease holder commands 3 rad/s from rest",
                "clamped to 2 rad/s (vector scaled), ramped at a_max = 20 rad/s²",
                f"max measured q̇ {np.max(np.abs(qd)):.4g} rad/s; Δq̇/Δstamp between "
                f"received states: median {np.median(np.max(acc, axis=1)):.3g}, p99 "
                f"{np.percentile(np.max(acc, axis=1), 99):.3g} rad/s² (stamps jitter); net speed "
                f"{float(np.max(np.abs(q[-1] - q[0]))) / elapsed:.3g} rad/s",
            )
        )
        token.undeclare()  # type: ignore[no-untyped-call]
    finally:
        cell.close()
    return rows


def two_controllers(tmp: Path) -> list[Row]:
    """A second serve for the same robot."""
    cell = Cell(tmp)
    try:
        t0 = time.monotonic()
        out = subprocess.run(
            [*_taskctl(), "serve", ROBOT_FILE, "--connect", cell.endpoint],
            capture_output=True,
            text=True,
            env=cell.env,
            timeout=120,
        )
        took = time.monotonic() - t0
        line = out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ""
        return [
            (
                "a second `taskctl serve` for the same robot",
                f"exits {out.returncode} with one line naming the holder",
                f"{took:.2g} s to exit; `{line[:90]}…`",
            )
        ]
    finally:
        cell.close()


def restarts_and_pauses(tmp: Path) -> list[Row]:
    """Robot restart under a goal, serve SIGSTOP/SIGCONT, then resume."""
    cell = Cell(tmp)
    rows: list[Row] = []
    try:
        cell.put("goal", {"position": [0.3, -0.4, 0.3]})
        assert wait_until(lambda: cell.status.latest().get("state") == "tracking", 60)
        time.sleep(0.3)
        serve = cell.procs["serve"]
        serve.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        time.sleep(1.0)
        states = cell.state.since(t_stop)
        moving = [t for (t, a), (_, b) in itertools.pairwise(states) if a["q"] != b["q"]]
        stopped_after = (max(moving) - t_stop) if moving else 0.0
        q_paused = cell.q()
        serve.send_signal(signal.SIGCONT)
        moved = cell.motion_during(2.0, q_paused)
        rows.append(
            (
                "serve paused (SIGSTOP) 1 s mid-motion, then continued (SIGCONT)",
                "robot decelerates after the 0.1 s watchdog; after SIGCONT it waits for a new "
                "goal or `taskctl resume`",
                f"last motion {stopped_after * 1e3:.0f} ms after SIGSTOP; motion in the 2 s "
                f"after SIGCONT {moved:.3g} rad",
            )
        )
        out = subprocess.run(
            [*_taskctl(), "resume", "ur5", "--connect", cell.endpoint],
            capture_output=True,
            env=cell.env,
            timeout=60,
        )
        moved = cell.motion_during(1.0)
        rows.append(
            (
                "`taskctl resume ur5` after that",
                "motion resumes from rest on the ramp",
                f"exit {out.returncode}; motion {moved:.3g} rad in 1 s",
            )
        )
        cell.stop("robot")
        cell.start("robot", "robot", ROBOT_FILE, "--connect", cell.endpoint)
        seq = cell.health.latest().get("seq")
        assert wait_until(lambda: cell.health.latest().get("seq") != seq, 60)
        time.sleep(0.2)
        moved = cell.motion_during(2.0)
        rows.append(
            (
                "robot restarted while serve tracks a goal",
                "the goal predates the robot: it waits for a new goal or a resume",
                f"motion {moved:.3g} rad in 2 s; serve status "
                f"`{cell.status.latest().get('state')}`",
            )
        )
    finally:
        cell.close()
    return rows


def estops(tmp: Path) -> list[Row]:
    """`taskctl estop` latency, the latch across restarts."""
    cell = Cell(tmp)
    rows: list[Row] = []
    try:
        got: deque[float] = deque()
        sub = cell.session.declare_subscriber(
            f"{KEY}/estop", lambda s: got.append(time.monotonic())
        )
        latencies = []
        for i in range(10):
            release = i % 2 == 1
            t0 = time.monotonic()
            args = [
                "estop",
                "ur5",
                "--connect",
                cell.endpoint,
                *(["--release"] if release else []),
            ]
            subprocess.run([*_taskctl(), *args], capture_output=True, env=cell.env, timeout=60)
            if wait_until(lambda n=i: len(got) > n, 5):  # type: ignore[misc]
                latencies.append(got[i] - t0)
        sub.undeclare()  # type: ignore[no-untyped-call]
        lat = np.array(latencies) * 1e3
        rows.append(
            (
                "`taskctl estop ur5` from invocation to the message on the wire (10 runs)",
                "a client importing only the Zenoh link",
                f"median {np.median(lat):.0f} ms, max {np.max(lat):.0f} ms",
            )
        )
        cell.put("estop", {"engage": True, "reason": "attack script"})
        assert wait_until(lambda: cell.health.latest().get("estop") is True, 5)
        cell.stop("serve")
        cell.stop("robot")
        cell.start("robot", "robot", ROBOT_FILE, "--connect", cell.endpoint)
        cell.start("serve", "serve", ROBOT_FILE, "--connect", cell.endpoint)
        assert wait_until(lambda: cell.status.latest().get("state") == "estop", 90)
        rows.append(
            (
                "e-stop engaged, then robot and serve both restarted",
                "still engaged: the robot's latch file",
                f"health estop {cell.health.latest().get('estop')}, serve status "
                f"`{cell.status.latest().get('state')}`",
            )
        )
        cell.put("estop", {"release": True})
    finally:
        cell.close()
    return rows


FLOODER = """
import json, sys, time, zenoh
endpoint, key, k, rate, seconds = json.loads(sys.argv[1])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("connect/endpoints", json.dumps([endpoint]))
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
payload = json.dumps({"position": [0.3, 0.2, 0.4 + 0.001 * k], "source": f"f{k}"}).encode()
period, n, t0 = 1.0 / rate, 0, time.perf_counter()
nxt = t0
while time.perf_counter() - t0 < seconds:
    pub.put(payload)
    n += 1
    nxt += period
    d = nxt - time.perf_counter()
    if d > 0:
        time.sleep(d)
    elif d < -0.01:
        nxt = time.perf_counter()
print(n)
s.close()
"""


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def _first(
    items: list[tuple[float, dict[str, Any]]], cond: Callable[[dict[str, Any]], bool]
) -> float:
    """Arrival time of the first item satisfying cond (nan if none)."""
    return next((t for t, v in items if cond(v)), float("nan"))


def _still(v: dict[str, Any]) -> bool:
    return all(x == 0.0 for x in v.get("qdot") or [1.0])


def goal_flood(
    tmp: Path,
    senders: int = 4,
    rate_hz: float = 10_000.0,
    seconds: float = 8.0,
    nice: int = 0,
    serve_args: tuple[str, ...] = (),
) -> list[Row]:
    """4 x 10 kHz goals from 4 processes: e-stop effect x 10, ticks on time, loop rate.

    The e-stop's effect: serve's first zero-velocity command and the robot's first still state.
    `nice`: the flooders' niceness (they stand for other hosts).
    """
    cell = Cell(tmp, serve_args=serve_args)
    rows: list[Row] = []
    period = 1.0 / 500.0
    try:
        before = dict(cell.status.latest())
        load_before = _loadavg()
        flooders = [
            subprocess.Popen(
                [sys.executable, "-c", FLOODER,
                 json.dumps([cell.endpoint, f"{KEY}/goal", k, rate_hz, seconds])],
                stdout=subprocess.PIPE,
                text=True,
                preexec_fn=(lambda: os.nice(nice)) if nice else None,
            )
            for k in range(senders)
        ]  # fmt: skip
        time.sleep(1.0)
        t_start = time.monotonic()
        serve_lat, robot_lat = [], []
        for _ in range(10):
            wait_until(lambda: not _still(cell.state.latest()), 3)  # the arm moves again
            moving = not _still(cell.state.latest())
            t_estop = time.monotonic()
            cell.put("estop", {"engage": True, "reason": "flood"})
            wait_until(
                lambda t0=t_estop: (  # type: ignore[misc]
                    any(_still(c) for _, c in cell.command.since(t0))
                    and any(_still(s) for _, s in cell.state.since(t0))
                ),
                5,
            )
            serve_lat.append(_first(cell.command.since(t_estop), _still) - t_estop)
            hit = _first(cell.state.since(t_estop), _still) - t_estop
            robot_lat.append(hit if moving else float("nan"))
            cell.put("estop", {"release": True})
            time.sleep(0.3)
        t_end = time.monotonic()
        load_after = _loadavg()
        sent = sum(int(f.communicate(timeout=120)[0].strip() or 0) for f in flooders)
        status = cell.status.latest()
        commands = cell.command.since(t_start)
        rate = len(commands) / (t_end - t_start)
        stamps = np.array([c["stamp"] for _, c in commands if c.get("seq")])
        gaps = np.diff(np.sort(stamps))
        on_time = float(np.mean(gaps <= 1.5 * period)) if gaps.size else float("nan")
        serve_ms, robot_ms = np.array(serve_lat) * 1e3, np.array(robot_lat) * 1e3
        niced = f", flooders at nice {nice}" if nice else ""
        served = f", serve {' '.join(serve_args)}" if serve_args else ""
        rows.append(
            (
                f"goal flood: {senders} processes x {rate_hz / 1e3:g} kHz for {seconds:g} s "
                f"({sent / seconds / 1e3:.1f} kHz sent{niced}{served}), 10 e-stops during it",
                "goals through a Zenoh ring, the latest per source read once a ms; e-stop and "
                "state on their own callbacks; at most one goal-woken tick per 10 periods",
                f"e-stop put to serve's first zero-velocity command: median "
                f"{np.nanmedian(serve_ms):.0f} ms, p99 {np.nanpercentile(serve_ms, 99):.0f} ms; "
                f"to the robot's first still state: median {np.nanmedian(robot_ms):.0f} ms, "
                f"max {np.nanmax(robot_ms):.0f} ms ({int(np.sum(np.isfinite(robot_ms)))} moving); "
                f"ticks on time (gap <= 1.5 periods) {100 * on_time:.1f}%; commands {rate:.0f}/s; "
                f"loop {status.get('rate_hz') or 0:.0f} Hz, lateness p99 "
                f"{status.get('lateness_p99_us') or 0:.0f} µs, overruns "
                f"{(status.get('overruns') or 0) - (before.get('overruns') or 0)}; load "
                f"{load_before} → {load_after}",
            )
        )
    finally:
        cell.close()
    return rows


SCENARIOS: dict[str, Callable[[Path], list[Row]]] = {
    "forged": forged_commands,
    "controllers": two_controllers,
    "restarts": restarts_and_pauses,
    "estop": estops,
    "flood": goal_flood,
    # the flooders at the lowest CPU priority: on this 2-core machine they stand for other hosts
    "flood-nice": lambda tmp: goal_flood(tmp, nice=19),
    # and the control loop under SCHED_FIFO (needs CAP_SYS_NICE: root or a capability)
    "flood-rt": lambda tmp: goal_flood(tmp, nice=19, serve_args=("--realtime-priority", "50")),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--rows",
        default="forged,controllers,restarts,estop,flood",
        help="scenarios, comma-separated",
    )
    args = parser.parse_args()
    print("| Attack or fault | What happens | Measured |")
    print("|---|---|---|")
    for name in args.rows.split(","):
        with tempfile.TemporaryDirectory(prefix=f"taskctl-attack-{name}-") as tmp:
            try:
                rows = SCENARIOS[name](Path(tmp))
            except Exception as exc:  # a scenario that cannot run says so in its row
                rows = [(name, "scenario failed", f"{type(exc).__name__}: {exc}")]
            for row in rows:
                print("| " + " | ".join(row) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
