"""The processes of benchmarks.attack: a router, robot and serve on loopback, and an observer."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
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
Row = tuple[str, str, str]


def taskctl_command() -> list[str]:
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

    def __init__(
        self,
        tmp: Path,
        serve: bool = True,
        serve_args: tuple[str, ...] = (),
        robot_args: tuple[str, ...] = (),
        router_priority: int = 0,
    ) -> None:
        self.tmp = tmp
        self.endpoint = _endpoint()
        self.env = dict(os.environ, TASKCTL_STATE_DIR=str(tmp / "state"), PYTHONUNBUFFERED="1")
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        # router_priority: the router's main thread and all its Zenoh workers under SCHED_FIFO
        # (its own flag; the rows of docs/security.md before it were measured with chrt -f)
        realtime = ("--realtime-priority", str(router_priority)) if router_priority else ()
        self.start("router", "router", "--listen", self.endpoint, *realtime)
        if serve:
            self.start("serve", "serve", ROBOT_FILE, "--connect", self.endpoint, *serve_args)
        self.start("robot", "robot", ROBOT_FILE, "--connect", self.endpoint, *robot_args)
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
        command = [*taskctl_command(), *args]
        proc = subprocess.Popen(command, stdout=log, stderr=log, env=self.env)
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
