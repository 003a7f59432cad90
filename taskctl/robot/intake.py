"""What reaches the robot over Zenoh, in front of the guard: commands, e-stops, resumes, lease.

Zenoh's threads call the `on_*` methods; the robot loop calls `tick`. One lock guards the
guard (taskctl.robot.guard, which is not thread-safe). Every callback is short: decode, check,
count, keep.

E-stop messages follow taskctl.link.inboxes.EStopLatch's rules (anything but a valid release
engages, a garbled stop request still stops). `taskctl robot` reads them from a Zenoh ring
(`attach_estop`) at the start of every `tick`, so no Python runs on Zenoh's receiving thread
to deliver one and it takes effect in that tick; the loop then persists the change to the
robot's latch file (taskctl.robot.latch_file: `persist_latch`, after the tick has stopped the
driver and published the state: the file's fsync, milliseconds, never delays the stop), so
that a restart of the robot process, or of any other, finds the latch as it was. `on_estop`
(a callback) applies and persists one message before it returns.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from taskctl.errors import ConfigError, MessageError
from taskctl.link.inboxes import ESTOP_RING_CAPACITY
from taskctl.link.messages import FloatArray, decode_command, decode_estop
from taskctl.link.robot_health import decode_resume
from taskctl.robot.guard import Guard, Verdict
from taskctl.robot.latch_file import LatchFile
from taskctl.robot.lease_view import LeaseView
from taskctl.runtime.problems import ProblemLog

if TYPE_CHECKING:  # the ring's module imports zenoh; this one need not
    from taskctl.link.ring import LatestSamples

logger = logging.getLogger(__name__)


class RobotIntake:
    """The guard of one robot and the callbacks that feed it (see the module docstring).

    Clocks: `monotonic` for arrival times and ticks [s], `wall` for command stamps [s]; both
    injectable (tests, simulated time).
    """

    def __init__(
        self,
        guard: Guard,
        latch: LatchFile,
        nq: int,
        *,
        command_key: str,
        estop_key: str,
        resume_key: str,
        monotonic: Callable[[], float] = time.perf_counter,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.guard = guard
        self.latch = latch
        self.nq = nq
        self.command_key = command_key
        self.estop_key = estop_key
        self.resume_key = resume_key
        self.lease = LeaseView()
        self.lock = threading.Lock()
        self.problems = ProblemLog()
        self._monotonic = monotonic
        self._wall = wall
        self.malformed_commands = 0
        self._estops: LatestSamples | None = None
        self._latch_lock = threading.Lock()
        persisted = latch.read()
        self._persisted = persisted.engaged
        """What the latch file says (as last written or read)."""
        if persisted.engaged:
            guard.engage_estop(f"{persisted.reason} (latched before this start)")
            logger.warning("e-stop latched on disk (%s): %s", latch.path, persisted.reason)

    def on_command(self, payload: bytes) -> None:
        """One command: decode, then the guard's checks; a reason is logged once per kind."""
        try:
            command = decode_command(payload, self.command_key, self.nq)
        except MessageError as exc:
            with self.lock:
                self.malformed_commands += 1
                self.guard.counts.dropped += 1
                self.guard.last_reason = f"malformed: {exc}"
            self.problems.report(self.command_key, exc.field, f"command dropped: {exc}")
            return
        with self.lock:
            verdict: Verdict = self.guard.offer(
                command.qdot,
                stamp=command.stamp,
                seq=command.seq,
                sender=command.controller,
                epoch=command.epoch,
                epoch_stamp=command.epoch_stamp,
                now=self._monotonic(),
                wall=self._wall(),
            )
        if verdict.outcome in ("dropped", "clamped") and verdict.reason is not None:
            kind = verdict.reason.split(":")[0].split(" ")[0]
            self.problems.report(
                self.command_key, f"<{verdict.outcome}>/{kind}", f"command {verdict.outcome}: "
                f"{verdict.reason}"
            )  # fmt: skip

    def attach_estop(self, ring: LatestSamples) -> None:
        """Read e-stop messages from `ring` (ESTOP_RING_CAPACITY samples) at every `tick`."""
        self._estops = ring

    def on_estop(self, payload: bytes) -> None:
        """Engage (anything but a valid release) or release the latch, and persist it."""
        self._apply_estop(payload)
        self.persist_latch()

    def read_estops(self) -> None:
        """Apply the e-stop messages waiting in the ring, in arrival order (not persisted)."""
        ring = self._estops
        if ring is not None:
            for payload in ring.drain(ESTOP_RING_CAPACITY):
                self._apply_estop(payload)

    def _apply_estop(self, payload: bytes) -> None:
        """Engage or release the guard's latch on one message (in memory)."""
        try:
            message = decode_estop(payload, self.estop_key)
        except MessageError as exc:
            self.problems.report(
                self.estop_key, exc.field, f"bad e-stop message engages it: {exc}"
            )
            self._engage(f"engaged by a malformed message ({exc.detail})")
            return
        who = f" by {message.source!r}" if message.source else ""
        why = f": {message.reason}" if message.reason else ""
        if message.engage:
            self._engage(f"engaged{who}{why}")
            return
        with self.lock:
            released = self.guard.release_estop()
        if released:
            logger.warning("e-stop released%s%s: waiting for a new goal or a resume", who, why)

    def _engage(self, reason: str) -> None:
        with self.lock:
            was = self.guard.estop
            self.guard.engage_estop(reason)
        if not was:
            logger.warning("e-stop %s", reason)

    def persist_latch(self) -> None:
        """Write the latch file if it differs from the guard's latch (one write per change).

        Not under the guard's lock, which the loop's tick needs: a slow disk delays no tick but
        the caller's. A file that cannot be written is logged; the latch in memory still holds.
        """
        with self._latch_lock:
            with self.lock:
                engaged, reason = self.guard.estop, self.guard.estop_reason
            if engaged == self._persisted:
                return
            self._persisted = engaged
            try:
                if engaged:
                    self.latch.engage(reason or "engaged", self._wall())
                else:
                    self.latch.release()
            except ConfigError as exc:
                logger.error("%s", exc)

    def on_resume(self, payload: bytes) -> None:
        """`taskctl resume`: arm motion unless the e-stop is latched."""
        try:
            source = decode_resume(payload, self.resume_key)
        except MessageError as exc:
            self.problems.report(self.resume_key, exc.field, f"resume ignored: {exc}")
            return
        with self.lock:
            refusal = self.guard.resume(self._monotonic())
        who = f" from {source!r}" if source else ""
        if refusal is None:
            logger.info("resume%s: motion armed", who)
        else:
            logger.warning("resume%s refused: %s", who, refusal)

    def on_lease(self, key: str, alive: bool) -> None:
        """A controller's lease token appeared or went; the oldest live one holds."""
        with self.lock:
            self.lease.on_change(key, alive)
            before = self.guard.holder
            self.guard.set_holder(self.lease.holder)
            after = self.guard.holder
            contenders = self.lease.contenders
        if before != after:
            logger.info("lease holder: %s (was %s)", after, before)
        if len(contenders) > 1:
            logger.warning("more than one controller claims the lease: %s", contenders)

    def hold(self, kind: str, reason: str) -> None:
        """The driver stopped the arm (see Guard.hold)."""
        with self.lock:
            self.guard.hold(kind, reason)

    @property
    def armed(self) -> bool:
        """Whether the guard lets the holder's commands move the arm."""
        with self.lock:
            return self.guard.armed

    @property
    def last_seq(self) -> int | None:
        """The seq of the holder's latest command the guard took (None: none since the lease)."""
        with self.lock:
            return self.guard.last_seq

    def tick(self, q: FloatArray, now: float, dt: float) -> tuple[FloatArray, bool]:
        """The guarded q̇ for the next dt [s] from measured q, and whether the e-stop holds.

        The e-stop messages waiting in the ring (if attached) are applied first.
        """
        self.read_estops()
        with self.lock:
            was_armed = self.guard.armed
            qdot = self.guard.tick(q, now, dt)
            estop, armed, why = self.guard.estop, self.guard.armed, self.guard.disarm_reason
        if was_armed and not armed:
            logger.warning("motion disarmed: %s", why)
        return qdot, estop
