"""A new goal ticks at once: Ticker.wait's wake event, GoalInbox setting it, `fixed_rate`.

End to end (serve over Zenoh) the goals still go through tests/integration; here the pieces.
"""

from __future__ import annotations

import itertools
import threading
from pathlib import Path

import numpy as np
import pytest
from _clock import ManualClock

from taskctl.errors import ConfigError
from taskctl.link.messages import Goal, encode_goal
from taskctl.runtime.problems import ProblemLog
from taskctl.runtime.ticker import WAKE_HOLDOFF_PERIODS, Ticker
from taskctl.serve.config import load_serve_config
from taskctl.serve.envelope import Envelope, Sphere
from taskctl.serve.goal_inbox import GoalInbox

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def test_a_set_wake_ends_the_wait_early_and_restarts_the_schedule() -> None:
    """wait(wake) with wake set returns at once, before the deadline, and restarts from there.

    The next deadline is then one period after that tick, and wake is cleared.
    """
    clock = ManualClock()
    ticker = Ticker(0.1, clock)  # period 10 s
    wake = threading.Event()
    clock.advance(2.0)  # 2 s into the 10 s wait a goal arrives
    wake.set()
    woke = ticker.wait(wake)
    assert woke == clock.now() == 102.0 and clock.sleeps == []
    assert ticker.early == 1 and ticker.overruns == 0
    assert not wake.is_set()
    assert ticker.next == woke  # the next tick is due one period after this one


def test_a_wake_from_another_thread_ends_a_real_wait() -> None:
    """On the real clock, wake.set() from another thread ends a 1000 s wait (bounded join)."""
    ticker = Ticker(0.001)  # period 1000 s: only the wake can end the wait
    wake = threading.Event()
    done = threading.Event()

    def tick() -> None:
        ticker.wait(wake)
        done.set()

    waiter = threading.Thread(target=tick, daemon=True)
    waiter.start()
    wake.set()
    waiter.join(timeout=60.0)
    assert done.is_set() and ticker.early == 1


def test_without_a_wake_the_ticks_stay_on_the_grid() -> None:
    """With wake=None (fixed_rate), wait sleeps exactly to each deadline: no early tick."""
    clock = ManualClock()
    ticker = Ticker(200.0, clock)
    first = ticker.next
    for k in range(1, 6):
        clock.advance(0.001)  # 1 ms of work in a 5 ms period
        now = ticker.wait(None)
        assert now == pytest.approx(first + k * ticker.period)
    assert clock.sleeps == pytest.approx([0.004] * 5)
    assert ticker.early == 0 and ticker.overruns == 0
    assert ticker.lateness.n == 5 and ticker.lateness.max_s == pytest.approx(0.0, abs=1e-12)


def test_a_stream_of_wakes_gets_one_early_tick_per_holdoff() -> None:
    """A wake set before every wait: one early tick per hold-off (WAKE_HOLDOFF_PERIODS).

    In between the ticks stay on the grid; then the next wake is honoured again.
    """
    clock = ManualClock()
    ticker = Ticker(100.0, clock)  # 10 ms
    wake = threading.Event()
    early_at = []
    for _ in range(3 * WAKE_HOLDOFF_PERIODS):
        clock.advance(0.001)
        wake.set()  # a goal accepted during every tick: a stream
        before = ticker.early
        now = ticker.wait(wake)
        if ticker.early > before:
            early_at.append(now)
    assert len(early_at) == 3
    gaps = [b - a for a, b in itertools.pairwise(early_at)]
    # 1 ms of work, then WAKE_HOLDOFF_PERIODS full periods on the grid, then the early tick
    assert gaps == pytest.approx([WAKE_HOLDOFF_PERIODS * 0.010 + 0.001] * 2)
    assert ticker.overruns == 0


def test_a_late_wake_up_is_counted_as_lateness() -> None:
    """Each sleep overshooting by 30 µs shows as 30 µs lateness (to within a 5 µs bin)."""
    clock = ManualClock(oversleep_s=30e-6)
    ticker = Ticker(1000.0, clock)
    for _ in range(10):
        ticker.wait(None)
    assert ticker.lateness.n == 10
    assert ticker.lateness.max_s == pytest.approx(30e-6)
    p50 = ticker.lateness.percentile_us(50)
    assert p50 == pytest.approx(30.0)  # its bin (30-35 µs) capped at the maximum


def test_an_overrun_of_more_than_a_period_restarts_the_schedule() -> None:
    """A tick 2.5 periods late counts one overrun; the next deadline is a period after now."""
    clock = ManualClock()
    ticker = Ticker(100.0, clock)  # 10 ms
    clock.advance(0.035)
    now = ticker.wait(None)
    assert ticker.overruns == 1 and clock.sleeps == []
    assert ticker.next == now == clock.now()
    clock.advance(0.002)
    assert ticker.wait(None) == pytest.approx(now + 0.010)
    assert ticker.overruns == 1


def test_only_an_accepted_goal_sets_the_wake() -> None:
    """A valid goal sets wake; a malformed one or one outside the envelope does not."""
    wake = threading.Event()
    envelope = Envelope(sphere=Sphere(center=(0.0, 0.0, 0.0), radius=1.0))
    inbox = GoalInbox("taskctl/arm/goal", ProblemLog(), envelope, None, wake)
    inbox.on_payload(b'{"position": [0.1, 0.2]}')  # two coordinates
    assert not wake.is_set() and inbox.rejected == 1
    inbox.on_payload(encode_goal(Goal(position=np.array([2.0, 0.0, 0.0]))))  # outside
    assert not wake.is_set() and inbox.envelope_rejected == 1
    inbox.on_payload(encode_goal(Goal(position=np.array([0.3, 0.0, 0.4]))))
    assert wake.is_set() and inbox.accepted == 1


def test_fixed_rate_from_serve_toml_and_the_flag(tmp_path: Path) -> None:
    """Default off; `fixed_rate = true` in the file; the flag sets it; a non-bool is an error."""
    path = tmp_path / "serve.toml"
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\n')
    assert load_serve_config(path).fixed_rate is False
    assert load_serve_config(path, fixed_rate=True).fixed_rate is True
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\nfixed_rate = true\n')
    assert load_serve_config(path).fixed_rate is True
    path.write_text(f'robots = ["{ROBOTS / "ur5.dh"}"]\nfixed_rate = 1\n')
    with pytest.raises(ConfigError, match=rf"^{path}: fixed_rate must be true or false, got 1"):
        load_serve_config(path)
