"""Where the CPU goes during a flood: each thread's CPU time and run-queue wait (Linux).

/proc/<pid>/task/<tid>/schedstat gives, per thread, the time spent running and the time spent
runnable but waiting for a CPU [ns]. Sampled at the start and end of a window, the deltas say
which threads were busy and which were starved (waiting for a CPU, not for the GIL: a thread
blocked on the GIL sleeps and is not counted as waiting).
"""

from __future__ import annotations

import os
from pathlib import Path

Sample = dict[int, tuple[str, int, int]]
"""tid → (thread label, run ns, run-queue wait ns)."""


def sample_threads(pid: int) -> Sample:
    """The schedstat counters of every thread of `pid` (empty if it has gone)."""
    out: Sample = {}
    task = Path(f"/proc/{pid}/task")
    try:
        tids = [int(t) for t in os.listdir(task)]
    except OSError:
        return out
    for tid in tids:
        try:
            comm = (task / str(tid) / "comm").read_text().strip()
            run, wait = (task / str(tid) / "schedstat").read_text().split()[:2]
            policy = os.sched_getscheduler(tid)
        except (OSError, ValueError):
            continue
        label = "main" if tid == pid else comm
        if policy == os.SCHED_FIFO:
            label += "(FIFO)"
        out[tid] = (label, int(run), int(wait))
    return out


def describe(before: Sample, after: Sample, seconds: float, min_share: float = 0.01) -> str:
    """Threads using at least `min_share` of a CPU: `label cpu X% wait Y%`, busiest first."""
    rows = []
    for tid, (label, run, wait) in after.items():
        _, run0, wait0 = before.get(tid, (label, 0, 0))
        cpu, queued = (run - run0) / 1e9 / seconds, (wait - wait0) / 1e9 / seconds
        if cpu >= min_share or queued >= min_share:
            rows.append((cpu, f"{label}:{tid} cpu {100 * cpu:.0f}% wait {100 * queued:.0f}%"))
    total = sum(
        (run - before.get(tid, ("", 0, 0))[1]) / 1e9 / seconds
        for tid, (_, run, _) in after.items()
    )
    parts = [text for _, text in sorted(rows, reverse=True)]
    return f"cpu {100 * total:.0f}% in all: " + ", ".join(parts)
