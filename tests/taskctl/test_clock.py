"""The injected clock: the serve watchdog's state age comes from it, not from the wall clock."""

from __future__ import annotations

import numpy as np
from _clock import ManualClock

from taskctl.link.inboxes import StateInbox
from taskctl.link.messages import JointState, encode_joint_state
from taskctl.runtime.clock import MONOTONIC
from taskctl.runtime.problems import ProblemLog


def test_a_state_is_stamped_with_the_inbox_clock() -> None:
    """StateInbox stamps arrivals on its clock: age = now − received_at, exactly, by hand."""
    clock = ManualClock(start=50.0)
    inbox = StateInbox("taskctl/arm/state", 3, ProblemLog(), clock)
    assert inbox.latest() == (None, -np.inf)
    inbox.on_payload(encode_joint_state(JointState(q=np.zeros(3), stamp=1.0)))
    clock.advance(0.25)
    state, received_at = inbox.latest()
    assert state is not None and received_at == 50.0
    assert clock.now() - received_at == 0.25  # what serve compares with state_timeout_s


def test_a_rejected_state_leaves_the_arrival_time() -> None:
    """A malformed state is counted and does not refresh the watchdog's arrival time."""
    clock = ManualClock(start=10.0)
    inbox = StateInbox("taskctl/arm/state", 3, ProblemLog(), clock)
    inbox.on_payload(encode_joint_state(JointState(q=np.zeros(3), stamp=1.0)))
    clock.advance(1.0)
    inbox.on_payload(b'{"q": [0, 0]}')
    assert inbox.rejected == 1 and inbox.latest()[1] == 10.0


def test_the_default_clock_is_monotonic() -> None:
    """MONOTONIC never goes back."""
    a = MONOTONIC.now()
    assert MONOTONIC.now() >= a
