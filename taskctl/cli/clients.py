"""Command-line Zenoh clients and the router: goal, estop, resume, status, router."""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from taskctl.errors import ConfigError, MessageError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.messages import (
    Goal,
    decode_goal,
    decode_status,
    encode_goal,
)
from taskctl.link.robot_health import decode_health, encode_resume
from taskctl.link.session import Link, LinkSettings, robot_keys
from taskctl.model.rotations import rpy_to_quat_xyzw
from taskctl.runtime.signals import run_with_signals

EXIT_NOBODY = 1
"""`goal`: no subscriber matched; `status`: no status arrived before the timeout."""


def _settings(args: Any) -> LinkSettings:
    return LinkSettings(
        listen=tuple(getattr(args, "listen", None) or ()),
        connect=tuple(args.connect or ()),
        config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
    )


def goal_command(args: Any) -> int:
    """Publish one goal; exit 1 (after publishing) if no subscriber matched in time."""
    keys = robot_keys(args.robot)
    position = np.array([args.x, args.y, args.z], dtype=float)
    quat = None
    if args.quat is not None:
        quat = np.array(args.quat, dtype=float)
    elif args.rpy is not None:
        quat = rpy_to_quat_xyzw(*args.rpy)
    linear = np.zeros(3) if args.velocity is None else np.array(args.velocity, dtype=float)
    angular = (
        np.zeros(3) if args.angular_velocity is None else np.array(args.angular_velocity, float)
    )
    goal = Goal(
        position=position,
        quat_xyzw=quat,
        linear_velocity=linear,
        angular_velocity=angular,
        source=getattr(args, "source", None),
    )
    payload = encode_goal(goal)
    # Validate as the controller will, so a bad goal fails here with the same message.
    try:
        decode_goal(payload, keys.goal)
    except MessageError as exc:
        raise ConfigError(f"bad goal: {exc}") from exc
    return _publish_once(args, keys.goal, payload, "goal")


def resume_command(args: Any) -> int:
    """Ask the robot to arm motion again after a stop; exit 0 once its health says armed.

    Exit 1 when the robot refuses (its e-stop is latched) or says nothing within --wait.
    """
    keys = robot_keys(args.robot)
    payload = encode_resume(args.source)
    answers: deque[dict[str, Any]] = deque(maxlen=1)
    heard = threading.Event()

    def on_health(data: bytes) -> None:
        try:
            answers.append(decode_health(data, keys.health))
        except MessageError:
            return
        heard.set()

    def body(stop: threading.Event) -> int:
        with Link.open(_settings(args), "connect") as link:
            link.subscribe(keys.health, on_health)
            pub = link.publisher(keys.resume, reliable=True)
            matched = pub.wait_matched(args.wait)
            sent = time.time()
            pub.put(payload)
            deadline = time.monotonic() + args.wait
            while not stop.is_set() and time.monotonic() < deadline:
                heard.wait(0.05)
                heard.clear()
                health = answers[-1] if answers else None
                if health is None or float(health.get("stamp") or 0.0) < sent:
                    continue
                if health.get("armed") is True:
                    print(f"taskctl resume: {args.robot}: motion armed")
                    return EXIT_OK
                if health.get("estop") is True:
                    print(
                        f"taskctl resume: {args.robot}: refused, the e-stop is latched "
                        f"({health.get('estop_reason')}); release it first",
                        file=sys.stderr,
                    )
                    return EXIT_NOBODY
        what = "no robot subscribes to" if not matched else "no armed health after"
        print(f"taskctl resume: {what} {keys.resume} within {args.wait:g} s", file=sys.stderr)
        return EXIT_NOBODY

    return run_with_signals(body, "taskctl resume")


def _publish_once(args: Any, key: str, payload: bytes, name: str) -> int:
    """Put `payload` on `key` once (reliable); exit 1 after publishing if nobody subscribes."""

    def body(stop: threading.Event) -> int:
        with Link.open(_settings(args), "connect") as link:
            pub = link.publisher(key, reliable=True)
            matched = pub.wait_matched(args.wait)
            pub.put(payload)
            if not matched:
                print(
                    f"taskctl {name}: nobody subscribes to {key} (is `taskctl serve` "
                    f"running for {args.robot!r}?); published anyway",
                    file=sys.stderr,
                )
                return EXIT_NOBODY
            print(f"{key} {payload.decode()}")
            # Give the sample time to leave before the session closes (best effort).
            stop.wait(0.05)
        return EXIT_OK

    return run_with_signals(body, f"taskctl {name}")


def status_command(args: Any) -> int:
    """Print status messages, one JSON object per line; stop after --count or --timeout."""
    keys = robot_keys(args.robot)
    if args.count is not None and args.count < 1:
        raise ConfigError(f"--count must be at least 1, got {args.count}")
    lines: deque[str] = deque(maxlen=1000)
    ready = threading.Condition()

    def on_status(payload: bytes) -> None:
        try:
            obj = decode_status(payload, keys.status)
        except MessageError as exc:
            obj = {"error": f"bad status: {exc}"}
        with ready:
            lines.append(json.dumps(obj, separators=(",", ":")))
            ready.notify()

    def body(stop: threading.Event) -> int:
        printed = 0
        deadline = math.inf if args.timeout is None else time.monotonic() + args.timeout
        with Link.open(_settings(args), "connect") as link:
            link.subscribe(keys.status, on_status)
            while not stop.is_set() and time.monotonic() < deadline:
                with ready:
                    ready.wait(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
                    batch = list(lines)
                    lines.clear()
                for line in batch:
                    print(line, flush=True)
                    printed += 1
                    if args.count is not None and printed >= args.count:
                        return EXIT_OK
        if printed == 0:
            print(f"taskctl status: no status on {keys.status}", file=sys.stderr)
            return EXIT_NOBODY
        return EXIT_OK

    return run_with_signals(body, "taskctl status")


def router_command(args: Any) -> int:
    """Run a Zenoh router until SIGINT/SIGTERM; exit 0."""
    settings = LinkSettings(
        listen=tuple(args.listen or ()),
        connect=tuple(args.connect or ()),
        config_file=None if args.config is None else Path(args.config),
    )

    def body(stop: threading.Event) -> int:
        with Link.open(settings, "router") as link:
            where = ", ".join(link.listen) or "the config's endpoints"
            print(f"taskctl router: {link.mode} listening on {where}", file=sys.stderr, flush=True)
            while not stop.wait(0.5):
                pass
        return EXIT_OK

    return run_with_signals(body, "taskctl router")
