"""Real-time scheduling: the control loop, Zenoh's workers, the GIL switch interval."""

from __future__ import annotations

import ctypes
import math
import os
import sys

from taskctl.errors import ConfigError


def set_realtime(priority: int, name: str, what: str = "the control loop") -> int:
    """Run the calling thread (the control loop) under SCHED_FIFO at `priority`; 0: leave it.

    Only this thread: threads it starts later (e.g. the global IK worker) start at normal
    priority (SCHED_RESET_ON_FORK), and threads started before (Zenoh's, the recorder's
    writer) keep theirs. When the call is not permitted (no CAP_SYS_NICE or RLIMIT_RTPRIO, or
    not Linux), print one warning line (naming `what` runs there) and go on at normal priority.
    Return the SCHED_FIFO priority in force, 0 for the normal policy.
    """
    if priority <= 0:
        return 0
    try:
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        why = getattr(exc, "strerror", None) or "not supported on this platform"
        print(
            f"{name}: warning: cannot run {what} at SCHED_FIFO priority {priority} "
            f"({why}); running at normal priority",
            file=sys.stderr,
            flush=True,
        )
        return 0
    return priority


ZENOH_RECEIVE_THREADS = "rx-"
"""The name prefix of Zenoh's receive workers (`rx-0`, ...: they read the sockets and fill the
subscribers' rings, or run their callbacks)."""

ZENOH_CLIENT_THREADS = (ZENOH_RECEIVE_THREADS, "app-")
"""The name prefixes of the Zenoh workers a serve or robot session's incoming data crosses.

rx-* reads the socket and runs the callbacks (a client receiving 20 000 puts through a
router, taskctl's settings: rx-0 0.80-0.91 s of CPU, app-0 0 ms; serve under a 20 000-goal
flood: rx-0 0.46 s, app-0 10 ms). app-* is Zenoh's application runtime, which another
measurement of a client saw polling the session's socket too (app-0 0.29 s beside rx-0
0.56 s, rx-1 0.68 s); raised as well, since an idle worker under SCHED_FIFO costs nothing.
tx-* and net-* did no measurable work in a client (0 ms), nor a listener's acc-* (0 ms with
the flood sent straight to it)."""

ZENOH_RUNTIME_THREADS = ("rx-", "tx-", "acc-", "net-", "app-")
"""The name prefixes of all of Zenoh's runtime workers. A message a router forwards crosses more
than its receive worker (which routes it into the outgoing link's queue): a tx-* worker writes
it out, and each socket is polled by the runtime that opened it (an accepted link's by an acc-*
worker: in a router forwarding 20 000 puts, rx-0 ran 0.93 s, tx-0 0.59 s, acc-0 0.27 s)."""


def set_realtime_threads(
    priority: int,
    prefix: str | tuple[str, ...] = ZENOH_RECEIVE_THREADS,
    skip: frozenset[int] = frozenset(),
) -> list[int]:
    """Run this process's threads named `prefix`* (but those in `skip`) under SCHED_FIFO.

    At `priority`; return the ids of the threads changed. Linux only (threads found by name in
    /proc/self/task); a thread that cannot be changed is left as it is.
    """
    raised: list[int] = []
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except (OSError, ValueError):
        return raised
    for tid in tids:
        if tid in skip:
            continue
        try:
            with open(f"/proc/self/task/{tid}/comm", encoding="utf-8") as f:
                name = f.read().strip()
            if name.startswith(prefix):
                policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
                os.sched_setscheduler(tid, policy, os.sched_param(priority))
                raised.append(tid)
        except (AttributeError, OSError):
            continue
    return sorted(raised)


def receive_priority(priority: int) -> int:
    """Zenoh's client workers' SCHED_FIFO priority under a loop at `priority`: one below.

    Those of ZENOH_CLIENT_THREADS (ReceiveWorkers): the loop is never preempted by the reading
    of a flood, and the workers, which read the e-stops and states the loop acts on, are not
    preempted by the host's normal load. The order in serve and robot: the loop at N, rx-* and
    app-* at N - 1, serve's goal worker at N - 2 (worker_priority), the rest normal.
    """
    return max(priority - 1, 1)


class ZenohWorkers:
    """This process's Zenoh workers named `prefix`* under SCHED_FIFO at `priority` (0: left alone).

    Workers start with connections (a listener's when the first client connects), so the owner
    calls `refresh()` now and then (REFRESH_S).
    """

    REFRESH_S = 1.0
    """How often the loops look for new workers [s]."""

    def __init__(self, priority: int, prefix: str | tuple[str, ...]) -> None:
        self.priority = max(priority, 0)
        self.prefix = prefix
        self.raised: frozenset[int] = frozenset()
        self.next_refresh = -math.inf

    def refresh(self, now: float) -> None:
        """Raise the workers started since the last call, if REFRESH_S has passed (`now` [s])."""
        if not self.priority or now < self.next_refresh:
            return
        self.next_refresh = now + self.REFRESH_S
        found = set_realtime_threads(self.priority, self.prefix, skip=self.raised)
        self.raised |= frozenset(found)


class ReceiveWorkers(ZenohWorkers):
    """Zenoh's rx-* and app-* workers under SCHED_FIFO at `receive_priority(priority)`.

    0: left alone. With the control loop alone under SCHED_FIFO, an e-stop or a joint state
    still waits for a CPU in the workers that read it from the socket (and fill the
    subscriber's ring), behind every normal-priority process of the host; serve's and robot's
    loops call `refresh()` (see ZenohWorkers). The cost: a flood's samples are read at
    real-time priority too, CPU the host's normal processes lose (bounded by the kernel's
    real-time throttling, by default 95% of each CPU).
    """

    def __init__(self, priority: int) -> None:
        super().__init__(receive_priority(priority) if priority > 0 else 0, ZENOH_CLIENT_THREADS)


def worker_priority(priority: int) -> int:
    """A Python worker's SCHED_FIFO priority under a loop at `priority`: two below.

    Below Zenoh's rx-* and app-* workers too (receive_priority), whose reading it drains. A
    worker that holds the GIL must never be the one the host's load preempts: the loop would
    wait for the GIL (measured under a goal flood: 92% of ticks on time with the goal worker at
    normal priority, 99.5-99.9% with it at this one).
    """
    return max(priority - 2, 1)


def set_thread_realtime(tid: int | None, priority: int) -> bool:
    """Run thread `tid` (a native id) under SCHED_FIFO at `priority`; False if not possible."""
    if tid is None:
        return False
    try:
        os.sched_setscheduler(
            tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority)
        )
    except (AttributeError, OSError):
        return False
    return True


def name_this_thread(name: str) -> None:
    """Give the calling thread an OS name (Linux: at most 15 bytes, shown in /proc and top).

    Python does not (3.11); named, a worker can be found and its CPU time and policy read.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)
    except (AttributeError, OSError):  # not Linux: the name stays Python's own
        pass


PR_SET_NAME = 15
"""prctl(2) option: set the calling thread's name."""


def realtime_policy(priority: int) -> str:
    """How the loop runs, for the start-up line (`priority`: what `set_realtime` returned)."""
    if not priority:
        return "normal priority"
    return f"SCHED_FIFO priority {priority} (Zenoh rx/app workers {receive_priority(priority)})"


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
