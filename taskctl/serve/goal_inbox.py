"""The goal intake of one robot: decode, rate limit, envelope, keep the latest."""

from __future__ import annotations

import logging
import math
import threading
import time

from taskctl.errors import MessageError
from taskctl.link.messages import Goal, decode_goal
from taskctl.runtime.problems import ProblemLog
from taskctl.serve.envelope import Envelope, GoalRateLimiter


class GoalInbox:
    """The latest valid goal on one key, plus counts; written on Zenoh threads.

    A decoded goal passes the envelope, then the rate limiter (when given: only goals inside
    the envelope use up a sender's rate, so a flood of invalid goals costs no valid sender
    anything), then replaces the goal in force and sets `wake` (when given: the control loop
    ticks at once). The envelope's goal step is measured from the last accepted goal, also
    after `clear()`.
    """

    def __init__(
        self,
        key: str,
        problems: ProblemLog,
        envelope: Envelope | None = None,
        limiter: GoalRateLimiter | None = None,
        wake: threading.Event | None = None,
    ) -> None:
        self.key = key
        self._problems = problems
        self._wake = wake
        self._envelope = envelope if envelope is not None and envelope.checks_goals else None
        self._limiter = limiter
        self._lock = threading.Lock()
        self.goal: Goal | None = None
        self._reference: Goal | None = None
        self.accepted = 0
        self.epoch_stamp = 0.0
        self.rejected = 0
        self.envelope_rejected = 0
        self.rate_limited = 0
        self.normalised = 0
        self.last_rejection: str | None = None
        self.last_rejection_at = -math.inf
        self.last_note: str | None = None

    def _reject(self, text: str, field_name: str, *, envelope: bool = False) -> None:
        with self._lock:
            self.rejected += 1
            self.envelope_rejected += envelope
            self.last_rejection = text
            self.last_rejection_at = time.perf_counter()
        self._problems.report(self.key, field_name, text)

    def on_payload(self, payload: bytes) -> None:
        """Decode one goal; keep it if valid, else count and report the reason."""
        notes: list[str] = []
        try:
            goal = decode_goal(payload, self.key, notes)
        except MessageError as exc:
            self._reject(f"goal rejected: {exc}", exc.field)
            return
        with self._lock:  # the envelope first: invalid goals never use up a sender's rate
            envelope = self._envelope
            reason = None if envelope is None else envelope.check_goal(goal, self._reference)
        if reason is not None:
            text = f"goal rejected: on {self.key!r}: outside the safety envelope: {reason}"
            self._reject(text, "<envelope>", envelope=True)
            return
        if self._limiter is not None:
            with self._lock:
                allowed = self._limiter.allow(goal.source, time.perf_counter())
                self.rate_limited += not allowed
            if not allowed:
                source = goal.source or "anonymous"
                self._problems.report(
                    self.key,
                    f"<rate>/{source}",
                    f"goals on {self.key!r} from source {source!r} over the rate limit: dropped",
                )
                return
        with self._lock:
            self.goal = goal
            self._reference = goal
            self.accepted += 1
            self.epoch_stamp = time.time()
            if self._wake is not None:
                self._wake.set()
            if notes:
                self.normalised += 1
                self.last_note = notes[0]
        if notes:
            self._problems.report(self.key, "quat_xyzw/normalised", notes[0], logging.INFO)

    @property
    def epoch(self) -> tuple[int, float]:
        """(goals accepted so far, when the latest was accepted [s, wall clock], 0 before).

        The goal epoch: a robot resumes after a stop only on a higher one.
        """
        with self._lock:
            return self.accepted, self.epoch_stamp

    def latest(self) -> Goal | None:
        """The goal in force (None before the first valid one)."""
        with self._lock:
            return self.goal

    def latest_with_epoch(self) -> tuple[Goal | None, tuple[int, float]]:
        """The goal in force and its epoch (see `epoch`), read together.

        A tick computes with the goal and labels its command with that goal's epoch, never with
        the epoch of a goal accepted while it computed.
        """
        with self._lock:
            return self.goal, (self.accepted, self.epoch_stamp)

    def clear(self) -> None:
        """Drop the goal in force (after an e-stop release): idle until a new goal."""
        with self._lock:
            self.goal = None
