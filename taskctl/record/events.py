"""Events of a recording derived from ticks: a joint reaching a limit, holds, tick messages."""

from __future__ import annotations

import numpy as np

from taskctl.model.robot_model import RobotModel
from taskctl.record.tick_buffer import TickBuffer

VELOCITY_AT_LIMIT = 1e-6
"""|q̇| within this fraction of its limit counts as the velocity limit being reached."""

Event = tuple[int, str, str]
"""(row in the buffer, level "INFO"/"WARN", text)."""


class EventDeriver:
    """Turns buffers of ticks into events, carrying state across buffers (one per recording).

    An event fires on a change only: a joint's limit becoming active, a hold starting or ending,
    a tick message that differs from the previous tick's.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self._prev_active = np.zeros(robot.nq, dtype=bool)
        self._prev_found = True
        self._last_message = ""
        self._last_message_row = -2

    def derive(self, b: TickBuffer) -> list[Event]:
        """The events of buffer b's ticks, sorted by row."""
        n = b.n
        if n == 0:
            return []
        texts: list[Event] = []
        active = b.active[:n]
        prev = np.vstack([self._prev_active[None, :], active[:-1]])
        for r, j in zip(*np.nonzero(active & ~prev), strict=True):
            texts.append((int(r), "WARN", self._limit_text(b, int(r), int(j))))
        found = b.found[:n]
        prev_found = np.concatenate([[self._prev_found], found[:-1]])
        hold_starts = {int(r) for r in np.nonzero(~found & prev_found)[0]}
        messages = dict(b.messages)
        for r in sorted(hold_starts - messages.keys()):
            texts.append((r, "WARN", "hold: no step found"))
        for r in np.nonzero(found & ~prev_found)[0]:
            texts.append((int(r), "INFO", "resumed: solver found a step"))
        for r, msg in sorted(messages.items()):  # a message repeated tick after tick: once
            if r in hold_starts:
                texts.append((r, "WARN", f"hold: {msg}"))
            elif msg != self._last_message or r - 1 != self._last_message_row:
                texts.append((r, "INFO", msg))
            self._last_message, self._last_message_row = msg, r
        self._last_message_row -= n  # row numbers restart in the next buffer
        self._prev_active = active[-1].copy()
        self._prev_found = bool(found[-1])
        texts.sort(key=lambda e: e[0])
        return texts

    def _limit_text(self, b: TickBuffer, r: int, j: int) -> str:
        """Velocity wording when |q̇| is at the joint's velocity limit, else position wording."""
        robot = self.robot
        name = robot.joint_names[j]
        v_max = float(robot.velocity_limit[j])
        qdot = float(b.qdot[r, j])
        if abs(qdot) >= v_max * (1.0 - VELOCITY_AT_LIMIT):
            unit = "rad/s" if robot.revolute[j] else "m/s"
            return (
                f"joint {name!r}: velocity limit reached (q̇ = {qdot:+.4f} {unit}, "
                f"limit ±{v_max:.4g} {unit})"
            )
        unit = "rad" if robot.revolute[j] else "m"
        return (
            f"joint {name!r}: position limit reached (q = {b.q[r, j]:.4f} {unit}, "
            f"limits [{robot.lower[j]:.4g}, {robot.upper[j]:.4g}] {unit})"
        )
