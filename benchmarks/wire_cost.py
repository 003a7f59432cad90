"""Section 2's wire cost: encoding and publishing one Command over a loopback Zenoh peer."""

from __future__ import annotations

import json
import os
import socket
import time
from typing import Any

import numpy as np

from benchmarks.stats import Summary, ns_to_us, summarize
from taskctl.link.messages import Command, encode_command
from taskctl.model.robot_model import RobotModel


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_config(*, listen: str | None = None, connect: str | None = None) -> Any:
    """A zenoh.Config for loopback with multicast scouting off (peer when listening).

    With taskctl's latency settings (taskctl.link.session): the low-latency transport, one Zenoh
    receive worker for this process (when ZENOH_RUNTIME is not set).
    """
    import zenoh

    from taskctl.link.session import LOW_LATENCY_TRANSPORT, ZENOH_RUNTIME

    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    cfg = zenoh.Config()
    cfg.insert_json5("scouting/multicast/enabled", "false")
    for key, value in LOW_LATENCY_TRANSPORT.items():
        cfg.insert_json5(key, json.dumps(value))
    if listen is not None:
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect is not None:
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([connect]))
    return cfg


def publish_cost(robot: RobotModel, n: int = 3000) -> Summary | str:
    """Zenoh put of one encoded command to a subscribed client session in this process [µs]."""
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - zenoh is a runtime dependency
        return f"zenoh not importable: {exc}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    payload = encode_command(
        Command(q=robot.initial_q.copy(), qdot=np.full(robot.nq, 0.1), stamp=1.0, seq=1)
    )
    received = [0]

    def on_sample(sample: Any) -> None:
        received[0] += 1

    with zenoh.open(zenoh_config(listen=endpoint)) as server:
        with zenoh.open(zenoh_config(connect=endpoint)) as client:
            sub = client.declare_subscriber("bench/command", on_sample)
            pub = server.declare_publisher("bench/command")
            deadline = time.monotonic() + 5.0
            while received[0] == 0 and time.monotonic() < deadline:
                pub.put(payload)
                time.sleep(0.01)
            out = np.empty(n, dtype=np.int64)
            for i in range(n):
                t0 = time.perf_counter_ns()
                pub.put(payload)
                out[i] = time.perf_counter_ns() - t0
                time.sleep(0.0002)
            del sub  # undeclared when the session closes
    return summarize(ns_to_us(out))
