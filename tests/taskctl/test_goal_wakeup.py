"""A new goal ticks at once: Ticker.wait's wake event, GoalInbox setting it, `fixed_rate`.

End to end (serve over Zenoh) the goals still go through tests/integration; here the pieces.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from taskctl.errors import ConfigError
from taskctl.link.messages import Goal, encode_goal
from taskctl.runtime.problems import ProblemLog
from taskctl.runtime.ticker import Ticker
from taskctl.serve.config import load_serve_config
from taskctl.serve.envelope import Envelope, Sphere
from taskctl.serve.goal_inbox import GoalInbox

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def test_a_set_wake_ends_the_wait_early_and_restarts_the_schedule() -> None:
    """wait(wake) returns once another thread sets wake, long before the 10 s deadline.

    The next deadline is then one period after that tick, and wake is cleared.
    """
    ticker = Ticker(0.1)  # period 10 s: only the wake can end the wait within the test
    wake = threading.Event()
    setter = threading.Timer(0.05, wake.set)
    setter.start()
    try:
        start = time.perf_counter()
        woke = ticker.wait(wake)
    finally:
        setter.cancel()
    assert woke - start < ticker.period / 2
    assert ticker.early == 1 and ticker.overruns == 0
    assert not wake.is_set()
    assert ticker.next == woke  # the next tick is due one period after this one


def test_without_a_wake_the_ticks_stay_on_the_grid() -> None:
    """With wake=None (fixed_rate), wait sleeps to each deadline: no early tick."""
    ticker = Ticker(200.0)
    first = ticker.next
    for _ in range(5):
        now = ticker.wait(None)
        assert now >= ticker.next
    assert ticker.early == 0
    assert ticker.next == pytest.approx(first + 5 * ticker.period)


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
