"""The controller lease: one controller per robot, a Zenoh liveliness token.

A controller (`taskctl serve`, `taskctl run --mode real`) must hold the lease of a robot to
command it. Holding it means declaring the liveliness token `taskctl/<robot>/lease/<id>`, where
`<id>` names the controller (`serve-<host>-<pid>-<random>`), and putting that id in every
command's `controller` field. Before declaring, and once more after, the controller asks Zenoh
which lease tokens exist; if any other controller's token is there, it gives up
(LeaseHeld, exit 3) naming the holder. Two controllers started at the same instant may both
give up; they never both proceed past the second check.

The robot (taskctl.robot.lease_view) follows these tokens and obeys the oldest live one only.

Expiry: a token lives as long as its Zenoh session. A controller that exits or crashes (even
SIGKILL: the kernel closes its sockets) loses it at once, as the router or peer sees the
connection close. A controller that hangs or loses the network (SIGSTOP, a cable pulled) loses
it when Zenoh's transport lease runs out: `transport/link/... ` keep-alives stop and the
session is declared dead after `transport/unicast/lease` (10 s by default; see
docs/protocol.md, Lease). Until then the robot's watchdog has already stopped the arm.
"""

from __future__ import annotations

import os
import re
import secrets
import socket

from taskctl.errors import LinkError
from taskctl.link.session import Link, robot_keys

LEASE_QUERY_S = 0.5
"""How long a controller waits for the answer to "who holds this robot's lease" [s]."""

_SAFE = re.compile(r"[^A-Za-z0-9_.-]")


class LeaseHeld(LinkError):
    """Another controller holds the robot's lease (exit 3)."""

    def __init__(self, robot: str, holders: list[str]) -> None:
        self.robot = robot
        self.holders = holders
        super().__init__(
            f"robot {robot!r} is already controlled by {holders[0]!r} "
            f"(lease token taskctl/{robot}/lease/{holders[0]}); stop that controller first"
        )


def new_lease_id(kind: str) -> str:
    """A fresh controller id, `<kind>-<host>-<pid>-<6 hex digits>`, one key chunk."""
    host = _SAFE.sub("_", socket.gethostname())[:32] or "host"
    return f"{kind}-{host}-{os.getpid()}-{secrets.token_hex(3)}"


def lease_holders(link: Link, robot: str, timeout_s: float = LEASE_QUERY_S) -> list[str]:
    """The ids of the lease tokens of `robot` that exist now (any order)."""
    keys = robot_keys(robot)
    prefix = keys.lease_token("")
    out = []
    for key in link.liveliness_keys(keys.lease, timeout_s):
        if key.startswith(prefix) and "/" not in key[len(prefix) :]:
            out.append(key[len(prefix) :])
    return out


def acquire_lease(link: Link, robot: str, kind: str, timeout_s: float = LEASE_QUERY_S) -> str:
    """Take the lease of `robot` on `link`; return the controller id or raise LeaseHeld."""
    held = lease_holders(link, robot, timeout_s)
    if held:
        raise LeaseHeld(robot, sorted(held))
    lease_id = new_lease_id(kind)
    link.declare_token(robot_keys(robot).lease_token(lease_id))
    others = [h for h in lease_holders(link, robot, timeout_s) if h != lease_id]
    if others:
        raise LeaseHeld(robot, sorted(others))
    return lease_id
