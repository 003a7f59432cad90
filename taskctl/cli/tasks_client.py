"""`taskctl tasks ROBOT FILE.toml | --show`: send a task stack, or print the one in force.

FILE.toml holds the message's fields (docs/protocol.md, Tasks):

    ramp_s = 0.5
    [[tasks]]
    kind = "distance"
    level = 0
    [[tasks]]
    kind = "manipulability"
    level = 1
    gain = 0.5

Light: reads TOML and talks Zenoh; the controller is never imported.
"""

from __future__ import annotations

import json
import sys
import threading
import time
import tomllib
from collections import deque
from pathlib import Path
from typing import Any

from taskctl.control.stack_spec import StackSpec
from taskctl.errors import ConfigError, MessageError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.messages import decode_status
from taskctl.link.session import Link, LinkSettings, robot_keys
from taskctl.link.task_messages import encode_tasks, tasks_from_object, tasks_key
from taskctl.runtime.signals import run_with_signals

EXIT_NOBODY = 1
"""No status arrived in time, or serve rejected the stack."""

COUNTS = ("accepted_stacks", "rejected_stacks")


def read_stack_file(path: Path, source: str | None) -> StackSpec:
    """The stack of a TOML file; ConfigError (exit 2) names the file and the field."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not TOML: {exc}") from exc
    if source is not None:
        data.setdefault("source", source)
    try:
        return tasks_from_object(data, str(path))
    except MessageError as exc:
        raise ConfigError(str(exc)) from exc


def _settings(args: Any) -> LinkSettings:
    return LinkSettings(
        connect=tuple(args.connect or ()),
        config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
    )


def tasks_command(args: Any) -> int:
    """Send FILE's stack and report serve's answer (accepted: exit 0, rejected: 1), or --show."""
    payload = None
    if args.file is not None:
        payload = encode_tasks(read_stack_file(Path(args.file), args.source or "taskctl tasks"))
    elif not args.show:
        raise ConfigError("tasks: give a FILE.toml to send, or --show")
    return run_with_signals(lambda stop: _body(args, payload, stop), "taskctl tasks")


def _body(args: Any, payload: bytes | None, stop: threading.Event) -> int:
    keys = robot_keys(args.robot)
    latest: deque[dict[str, Any]] = deque(maxlen=1)
    changed = threading.Event()

    def on_status(data: bytes) -> None:
        try:
            latest.append(decode_status(data, keys.status))
        except MessageError:
            return
        changed.set()

    def wait_for(cond: Any, timeout_s: float) -> dict[str, Any] | None:
        deadline = time.monotonic() + timeout_s
        while not stop.is_set() and time.monotonic() < deadline:
            status = latest[-1] if latest else None
            if status is not None and isinstance(status.get("task_stack"), dict) and cond(status):
                return status
            changed.wait(0.05)
            changed.clear()
        return None

    with Link.open(_settings(args), "connect") as link:
        link.subscribe(keys.status, on_status)
        first = wait_for(lambda s: True, args.timeout)
        if first is None:
            print(
                f"taskctl tasks: no status with a task stack on {keys.status} within "
                f"{args.timeout:g} s (is serve running for {args.robot!r}?)",
                file=sys.stderr,
            )
            return EXIT_NOBODY
        if payload is None:
            print(json.dumps(first["task_stack"]), flush=True)
            return EXIT_OK
        before = [int(first["task_stack"].get(n) or 0) for n in COUNTS]
        link.put(tasks_key(args.robot), payload, reliable=True)

        def answered(s: dict[str, Any]) -> bool:
            return [int(s["task_stack"].get(n) or 0) for n in COUNTS] != before

        answer = wait_for(answered, args.timeout)
        if answer is None:
            print(
                f"taskctl tasks: no answer from serve within {args.timeout:g} s", file=sys.stderr
            )
            return EXIT_NOBODY
        stack = answer["task_stack"]
        if int(stack.get("accepted_stacks") or 0) <= before[0]:
            print(f"taskctl tasks: {stack.get('last_rejection')}", file=sys.stderr)
            return EXIT_NOBODY
        print(json.dumps(stack), flush=True)
        return EXIT_OK


__all__ = ["read_stack_file", "tasks_command"]
