"""Arguments several taskctl commands share: Zenoh endpoints, real-time priority."""

from __future__ import annotations

import argparse


def add_endpoint_args(p: argparse.ArgumentParser, *, listen: bool = True) -> None:
    """--listen/--connect EP (repeatable) and --zenoh-config FILE.json5."""
    if listen:
        p.add_argument(
            "--listen", action="append", metavar="EP", help="listen on a Zenoh endpoint"
        )
    p.add_argument(
        "--connect",
        action="append",
        metavar="EP",
        help="connect to a Zenoh endpoint (default: tcp/127.0.0.1:7447)",
    )
    p.add_argument(
        "--zenoh-config", metavar="FILE", help="a standard Zenoh JSON5 config (flags override)"
    )


LOOP_REALTIME_HELP = (
    "run the control loop under SCHED_FIFO at priority N, 1-99, Zenoh's rx-* and app-* "
    "workers at N-1 (and serve's goal worker at N-2) (needs CAP_SYS_NICE; without it: a "
    "warning, normal priority); 0: off (default)"
)
"""serve's and robot's --realtime-priority (runtime.realtime: set_realtime, ReceiveWorkers)."""
ROUTER_REALTIME_HELP = (
    "run all of the router's Zenoh workers under SCHED_FIFO at priority N, 1-99 (needs "
    "CAP_SYS_NICE; without it: a warning, normal priority); 0: off (default)"
)
"""The router's (runtime.realtime: ZenohWorkers with ZENOH_RUNTIME_THREADS)."""


def add_realtime_arg(
    p: argparse.ArgumentParser, default: int | None, help: str = LOOP_REALTIME_HELP
) -> None:
    """--realtime-priority N (SCHED_FIFO; 0 off): for the control loop unless `help` says."""
    p.add_argument("--realtime-priority", type=int, default=default, metavar="N", help=help)
