"""`taskctl serve --record` stops within its bound on SIGINT, and the recording reads back.

Real subprocesses over Zenoh on loopback (multicast scouting off): serve with --record and
`taskctl robot --sim`. The recording process is serve's child (taskctl.record.
recording_process); one test stops it with SIGSTOP, a recorder that has fallen behind for
good, which serve used to wait for (60 s for its sender, 60 s for the process) before exiting.
"""

from __future__ import annotations

import os
import re
import signal
from pathlib import Path

import numpy as np
import pytest
from _taskctl_net import (
    ROBOTS,
    PlainClient,
    Proc,
    Procs,
    children_of,
    free_endpoint,
    wait_until,
)
from rerun.chunk import RrdReader

from taskctl.errors import ConfigError
from taskctl.record.reader import RecordingData
from taskctl.record.recording_process import STOP_BOUND_S

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

EXIT_MARGIN_S = 15.0
"""Beyond STOP_BOUND_S, what serve may take to close Zenoh and exit on a busy machine [s]."""


def _start(procs: Procs, clients: list[PlainClient], record: Path) -> tuple[Proc, PlainClient]:
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint,
                        "--record", str(record))  # fmt: skip
    procs.start("robot", str(ROBOTS / "ur5.dh"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    clients.append(client)
    return serve, client


def _recording_child(serve: Proc) -> int:
    """The pid of serve's recording process (its other child is multiprocessing's tracker)."""
    children = children_of(serve.popen.pid)
    spawned = [c for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert len(spawned) == 1, children
    return spawned[0]


def _recorded(record: Path) -> int:
    """Ticks in the recording so far (read while serve writes it; 0 before any)."""
    try:
        return len(RecordingData(record).column("joints/position", "Scalars:scalars")[0])
    except ConfigError:  # not created yet, or caught in the middle of its first chunk
        return 0


def _ticks(status: object) -> int:
    value = status.get("tick")  # type: ignore[attr-defined]
    return -1 if value is None else int(value)


def test_sigint_stops_serve_within_the_bound_and_the_recording_is_complete(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """SIGINT: exit 0 within STOP_BOUND_S (+ margin); the file has its footer and the ticks."""
    record = tmp_path / "stop.rrd"
    serve, client = _start(procs, clients, record)
    status = client.watch("taskctl/ur5/status")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    first = _ticks(status)
    # 700 ticks run, 500 asked of the file: a busy machine may drop the last ones at the stop
    assert wait_until(lambda: _ticks(status) > first + 700, 20), status.snapshot()
    serve.signal(signal.SIGINT)
    rc = serve.wait(STOP_BOUND_S + EXIT_MARGIN_S)
    assert rc == 0, serve.output()
    assert f"taskctl serve: recording of ur5 written to {record}" in serve.output()
    RrdReader(record).store()  # a complete file: no "no footer" warning (warnings are errors)
    t, q = RecordingData(record).scalars("joints/position")
    assert len(t) > 500 and q.shape[1] == 6
    assert np.all(np.diff(t) > 0)


def test_a_stuck_recording_process_does_not_hold_up_the_stop(
    procs: Procs, clients: list[PlainClient], tmp_path: Path
) -> None:
    """Recorder SIGSTOPped, then SIGINT: serve exits 0 within the bound and says what it lost.

    One warning line counts the ticks not written; the file reads back (without a footer: the
    recording process was killed) with the ticks written before the stop.
    """
    record = tmp_path / "stuck.rrd"
    serve, client = _start(procs, clients, record)
    status = client.watch("taskctl/ur5/status")
    assert wait_until(lambda: status.get("robot_alive") is True, 20), serve.output()
    # two batches in the file: the first was written in full (the recorder counts it)
    assert wait_until(lambda: _recorded(record) >= 100, 30), serve.output()
    child = _recording_child(serve)
    os.kill(child, signal.SIGSTOP)
    try:
        stopped_at = _ticks(status)
        assert wait_until(lambda: _ticks(status) > stopped_at + 300, 20), status.snapshot()
        serve.signal(signal.SIGINT)
        rc = serve.wait(STOP_BOUND_S + EXIT_MARGIN_S)
    finally:
        try:
            os.kill(child, signal.SIGKILL)  # still there only if serve did not stop it
        except ProcessLookupError:
            pass
    assert rc == 0, serve.output()
    lines = [ln for ln in serve.output().splitlines() if "ticks not written" in ln]
    assert len(lines) == 1, serve.output()
    match = re.search(r"up to (\d+) of (\d+) ticks not written", lines[0])
    assert match is not None, lines[0]
    dropped, handed = int(match.group(1)), int(match.group(2))
    assert 300 <= dropped < handed
    t, _ = RecordingData(record).scalars("joints/position")
    assert handed - dropped <= len(t) < handed  # the count is exact but for a batch in progress
