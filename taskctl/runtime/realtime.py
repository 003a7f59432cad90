"""Real-time scheduling of the control loop thread and the GIL switch interval it needs."""

from __future__ import annotations

import os
import sys

from taskctl.errors import ConfigError


def set_realtime(priority: int, name: str) -> int:
    """Run the calling thread (the control loop) under SCHED_FIFO at `priority`; 0: leave it.

    Only this thread: threads it starts later (e.g. the global IK worker) start at normal
    priority (SCHED_RESET_ON_FORK), and threads started before (Zenoh's, the recorder's
    writer) keep theirs. When the call is not permitted (no CAP_SYS_NICE or RLIMIT_RTPRIO, or
    not Linux), print one warning line and go on at normal priority. Return the SCHED_FIFO
    priority in force, 0 for the normal policy.
    """
    if priority <= 0:
        return 0
    try:
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        why = getattr(exc, "strerror", None) or "not supported on this platform"
        print(
            f"{name}: warning: cannot run the control loop at SCHED_FIFO priority {priority} "
            f"({why}); running at normal priority",
            file=sys.stderr,
            flush=True,
        )
        return 0
    return priority


GIL_SWITCH_INTERVAL_S = 2e-4
"""How long another Python thread (Zenoh callbacks, the recorder's writer) may hold the GIL
before the control loop can take it back: Python's default, 5 ms, would make every tick that
wakes during such a slice up to 5 ms late."""


REALTIME_PRIORITY_MAX = 99
"""The highest SCHED_FIFO priority on Linux (sched_get_priority_max)."""


def check_realtime_priority(value: object, name: str) -> int:
    """Return `value` if it is an integer from 0 (normal policy) to 99, else raise ConfigError."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or not 0 <= value <= REALTIME_PRIORITY_MAX
    ):
        raise ConfigError(
            f"{name} must be an integer from 1 to {REALTIME_PRIORITY_MAX} (SCHED_FIFO "
            f"priority; 0: off), got {value!r}"
        )
    return value
