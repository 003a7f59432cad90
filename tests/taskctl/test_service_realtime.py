"""The control loop's real-time pieces: realtime_priority config, set_realtime, lateness stats.

Processes started with `--realtime-priority` are tested in tests/integration/test_realtime.py.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from taskctl.errors import ConfigError
from taskctl.robot.process import RobotProcessConfig
from taskctl.runtime.realtime import (
    ZENOH_RUNTIME_THREADS,
    ReceiveWorkers,
    ZenohWorkers,
    set_realtime,
)
from taskctl.runtime.ticker import TickLateness
from taskctl.serve.config import load_serve_config
from taskctl.serve.daemon import recorder_batch

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _toml(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "serve.toml"
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\n{extra}\n')
    return path


def test_realtime_priority_is_read_from_serve_toml_and_flags_override_it(
    tmp_path: Path,
) -> None:
    """`realtime_priority = 40` in the file gives 40; the flag's value replaces it; default 0."""
    path = _toml(tmp_path, "realtime_priority = 40")
    assert load_serve_config(path).realtime_priority == 40
    assert load_serve_config(path, realtime_priority=0).realtime_priority == 0
    assert load_serve_config(_toml(tmp_path, "")).realtime_priority == 0


@pytest.mark.parametrize("value", ["100", "-1", "1.5", "true", '"50"'])
def test_bad_realtime_priority_in_serve_toml_names_file_key_and_range(
    tmp_path: Path, value: str
) -> None:
    """Anything but an integer 0-99 is a ConfigError naming the file, the key and the range."""
    path = _toml(tmp_path, f"realtime_priority = {value}")
    with pytest.raises(ConfigError, match=rf"^{path}: realtime_priority must be .* 1 to 99"):
        load_serve_config(path)


@pytest.mark.parametrize("value", [-1, 100])
def test_bad_realtime_priority_of_the_robot_process_is_rejected(value: int) -> None:
    """RobotProcessConfig.validate rejects a priority outside 0-99, naming the flag."""
    config = RobotProcessConfig(ROBOTS / "ur5.dh", realtime_priority=value)
    with pytest.raises(ConfigError, match=r"^--realtime-priority must be"):
        config.validate()


def test_set_realtime_zero_leaves_the_policy_alone() -> None:
    """Priority 0 is "off": nothing is changed, 0 is returned."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    assert set_realtime(0, "test") == 0
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == before


def test_set_realtime_not_permitted_prints_one_warning_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """EPERM from sched_setscheduler: one warning line on stderr, 0 returned, no exception."""

    def refuse(pid: int, policy: int, param: os.sched_param) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert set_realtime(30, "taskctl serve") == 0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (
        "taskctl serve: warning: cannot run the control loop at SCHED_FIFO priority 30 "
        "(Operation not permitted); running at normal priority\n"
    )


def test_set_realtime_applies_to_the_calling_thread_only() -> None:
    """On a thread of its own: that thread is SCHED_FIFO, a thread it then starts is not."""
    seen: dict[str, int] = {}

    def child() -> None:
        seen["child"] = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK

    def loop() -> None:
        seen["applied"] = set_realtime(3, "test")
        seen["loop"] = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        t = threading.Thread(target=child)
        t.start()
        t.join(10)

    t = threading.Thread(target=loop)
    t.start()
    t.join(10)
    assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_OTHER
    if seen["applied"] == 0:
        pytest.skip("SCHED_FIFO is not permitted here (the warning path is tested above)")
    assert seen == {"applied": 3, "loop": os.SCHED_FIFO, "child": os.SCHED_OTHER}


def test_tick_lateness_percentiles_match_numpy_to_within_a_bin() -> None:
    """p50/p99 of 10 000 random latenesses equal numpy's to within one 5 µs bin; max exact."""
    rng = np.random.default_rng(3)
    samples = rng.exponential(80e-6, 10_000)
    stats = TickLateness()
    for s in samples:
        stats.add(float(s))
    assert stats.n == samples.size
    for p in (50.0, 99.0):
        got = stats.percentile_us(p)
        assert got is not None
        expected = float(np.percentile(samples, p)) * 1e6
        assert expected - 1e-9 <= got <= expected + TickLateness.BIN_S * 1e6 + 1e-9
    assert stats.max_s == pytest.approx(samples.max(), abs=0.0)
    assert stats.percentile_us(100.0) == pytest.approx(samples.max() * 1e6)


def test_tick_lateness_is_none_when_empty_and_clamps_negative_and_huge_values() -> None:
    """No ticks: None. A negative lateness counts as 0; one beyond 20 ms lands in the last bin."""
    stats = TickLateness()
    assert stats.percentile_us(99.0) is None
    stats.add(-1e-3)
    assert stats.percentile_us(50.0) == 0.0
    stats.add(1.0)
    assert stats.counts[-1] == 1 and stats.max_s == 1.0


def test_recorder_batch_is_a_tenth_of_a_second_of_ticks_but_at_least_50() -> None:
    """1 kHz: 100 ticks per batch; 2 kHz: 200; 100 Hz: 50."""
    assert recorder_batch(1000.0) == 100
    assert recorder_batch(2000.0) == 200
    assert recorder_batch(100.0) == 50


def _named_thread(name: bytes, ready: threading.Event, done: threading.Event) -> None:
    """A thread that names itself (prctl PR_SET_NAME, as Zenoh's workers are named) and waits."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(15, ctypes.c_char_p(name), 0, 0, 0)  # 15: PR_SET_NAME
    ready.set()
    done.wait(10)


def _record_scheduling(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int, int]]:
    """os.sched_setscheduler replaced by a recorder of (tid, policy, priority) calls."""
    calls: list[tuple[int, int, int]] = []

    def record(tid: int, policy: int, param: os.sched_param) -> None:
        calls.append((tid, policy & ~os.SCHED_RESET_ON_FORK, param.sched_priority))

    monkeypatch.setattr(os, "sched_setscheduler", record)
    return calls


@contextlib.contextmanager
def _named_threads(*names: bytes) -> Iterator[list[int]]:
    """Threads named `names`, running (their native ids) until the block ends."""
    done = threading.Event()
    ready = [threading.Event() for _ in names]
    threads = [
        threading.Thread(target=_named_thread, args=(name, r, done))
        for name, r in zip(names, ready, strict=True)
    ]
    for t in threads:
        t.start()
    try:
        assert all(r.wait(10) for r in ready)
        tids = [t.native_id for t in threads if t.native_id is not None]
        assert len(tids) == len(threads)
        yield tids
    finally:
        done.set()
        for t in threads:
            t.join(10)


def test_receive_workers_raise_only_the_threads_named_rx_or_app_and_each_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Threads named rx-*, app-* get SCHED_FIFO at priority - 1, once; tx-*, acc-* never."""
    calls = _record_scheduling(monkeypatch)
    # serve's and robot's: the first two
    with _named_threads(b"rx-7", b"app-7", b"tx-7", b"acc-7") as tids:
        receive = ReceiveWorkers(30)
        receive.refresh(100.0)  # (other tests' Zenoh sessions may have workers here too)
        ours = {tid: (policy, priority) for tid, policy, priority in calls if tid in tids}
        assert ours == {tids[0]: (os.SCHED_FIFO, 29), tids[1]: (os.SCHED_FIFO, 29)}
        assert all(priority == 29 for _, _, priority in calls)
        first = len(calls)
        receive.refresh(100.5)  # within REFRESH_S: not even looked for
        assert len(calls) == first
        receive.refresh(100.0 + ReceiveWorkers.REFRESH_S)  # looked for: already raised
        assert [tid for tid, _, _ in calls].count(tids[0]) == 1
        assert [tid for tid, _, _ in calls].count(tids[1]) == 1
        assert {tids[0], tids[1]} <= receive.raised
        calls.clear()
        ReceiveWorkers(0).refresh(200.0)  # the loop at normal priority: nothing changes
        assert calls == []


def test_zenoh_workers_raise_every_prefix_named_at_the_priority_itself(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The router's ZenohWorkers(30, all prefixes): tx-*, acc-* at 30 (not 29); others never."""
    calls = _record_scheduling(monkeypatch)
    # the last two: no Zenoh runtime prefix
    with _named_threads(b"tx-7", b"acc-7", b"goals-7", b"rxx") as tids:
        workers = ZenohWorkers(30, ZENOH_RUNTIME_THREADS)
        workers.refresh(100.0)  # (other tests' Zenoh sessions may have workers here too)
        ours = {tid: (policy, priority) for tid, policy, priority in calls if tid in tids}
        assert ours == {tids[0]: (os.SCHED_FIFO, 30), tids[1]: (os.SCHED_FIFO, 30)}
        assert {tids[0], tids[1]} <= workers.raised
        calls.clear()
        ZenohWorkers(0, ZENOH_RUNTIME_THREADS).refresh(200.0)  # 0: nothing changes
        assert calls == []
