"""The `taskctl tasks` argument parser (light: the handler imports the client lazily)."""

from __future__ import annotations

import argparse
from typing import Any

from taskctl.cli.shared_args import add_endpoint_args


def register_tasks(sub: argparse._SubParsersAction[Any]) -> None:
    """Add `taskctl tasks ROBOT [FILE.toml] [--show]`."""
    p = sub.add_parser(
        "tasks",
        help="send a task stack (levels, gains, weights) to serve, or --show the one in force",
        description="Send the task stack of FILE.toml on taskctl/<robot>/tasks and print serve's "
        "answer (the stack in force, as status echoes it; exit 0) or its rejection (exit 1); "
        "--show prints the stack in force. FILE.toml: ramp_s = S and [[tasks]] tables (kind, "
        "level, gain, weight, ...), as in docs/protocol.md (Tasks).",
    )
    p.add_argument("robot", help="robot name (as in taskctl/<robot>/tasks)")
    p.add_argument("file", nargs="?", help="a TOML file holding the stack")
    p.add_argument("--show", action="store_true", help="print the stack in force and exit")
    p.add_argument(
        "--source", help="this sender's name, echoed in status (default 'taskctl tasks')"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="wait this long for serve's status, and for its answer (default 3)",
    )
    add_endpoint_args(p, listen=False)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.tasks_client import tasks_command

        return tasks_command(args)

    p.set_defaults(handler=handler)


__all__ = ["register_tasks"]
