"""StackRamp: a new task stack replaces the one in force smoothly, over its ramp time.

The documented equivalent of an iCAT activation factor (Simetti & Casalino 2016) used here is
solution blending: while a new stack ramps in (activation s from 0 to 1 over `ramp_s` seconds
of controller ticks), each tick solves both the outgoing and the new stack, on their own solver
workspaces, under the same constraints (joint limits, velocity limits, collision rows), and
commands

    q̇ = s·q̇_new + (1 − s)·q̇_old,     s = min(1, t / ramp_s).

Every task only in the new stack thus has activation s, every task only in the old one 1 − s,
and a task in both (by name) is blended between its old and new gain, weight and level. The
constraints are convex and the same for both solutions, so the blend meets them too (a convex
combination of feasible points is feasible). The tick-to-tick change that the switch adds to
q̇ is (Δt/ramp_s)·‖q̇_new − q̇_old‖ at most; ramp_s = 0 switches in one tick. A stack that arrives
while another ramps in waits (the newest one only) and starts when that ramp ends, so ramps
never overlap and the bound holds across any number of changes.

Holds (no goal, e-stop, a stale state: q̇ = 0, `Controller.reset_motion`) complete the change
(`finish`): the ramp in progress ends and a queued stack becomes current at full activation.
The arm is at rest, so there is no q̇ to blend: motion resumes on the new stack from rest
(under the acceleration limit, when set), exactly as a resume on an unchanged stack does.
Pausing the ramp instead would resume into a blend with a stack the hold had already left.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from taskctl.control.solvers import Backend
from taskctl.control.task_stack import BuiltStack

RAMP_EPS_S = 1e-9
"""Slack on the ramp's end [s] (ticks of dt summing to ramp_s in floating point)."""


class StackRamp:
    """The stack in force (`current`), the one ramping out (`outgoing`) and a queued one.

    solver / outgoing_solver: the backends solving current / outgoing (separate workspaces, so
    each keeps its warm start). `offer(stack)` starts a ramp, or queues the stack behind the
    ramp in progress; `advance(dt)` moves the ramp on by one tick, `finish()` ends it (a hold).
    `changed` is set whenever a
    new stack becomes current (the controller then hands it the goal in force).
    """

    def __init__(
        self, current: BuiltStack, solver: Backend, make_solver: Callable[[], Backend]
    ) -> None:
        self.current = current
        self.solver = solver
        self._make_solver = make_solver
        self.outgoing: BuiltStack | None = None
        self.outgoing_solver: Backend | None = None
        self._spare: Backend | None = None
        self.ramp_s = 0.0
        self.elapsed = 0.0
        self.queued: BuiltStack | None = None
        self.applied = 0
        """Stacks offered so far: the version of the latest is this count."""
        self.changed = False

    def offer(self, stack: BuiltStack) -> BuiltStack:
        """Take a new stack (call between ticks); returns it with its version set."""
        self.applied += 1
        stack = dataclasses.replace(stack, version=self.applied)
        if self.outgoing is None:
            self._start(stack)
        else:
            self.queued = stack
        return stack

    def _start(self, stack: BuiltStack) -> None:
        ramp = stack.spec.ramp_s
        if ramp > 0.0:
            self.outgoing, self.outgoing_solver = self.current, self.solver
            self.solver = self._spare if self._spare is not None else self._make_solver()
            self._spare = None
        self.current = stack
        self.ramp_s = ramp
        self.elapsed = 0.0
        self.changed = True

    def activation(self, dt: float) -> float:
        """The new stack's activation s ∈ (0, 1] on the tick about to run (1: no ramp)."""
        if self.outgoing is None:
            return 1.0
        return min(1.0, (self.elapsed + dt) / self.ramp_s)

    def advance(self, dt: float) -> None:
        """One tick of dt [s] has run: end the ramp when its time is up, start a queued stack."""
        if self.outgoing is None:
            return
        self.elapsed += dt
        if self.elapsed + RAMP_EPS_S < self.ramp_s:
            return
        self._spare = self.outgoing_solver
        self.outgoing = self.outgoing_solver = None
        queued, self.queued = self.queued, None
        if queued is not None:
            self._start(queued)

    def finish(self) -> None:
        """The arm is held at rest: end the ramp in progress, then any queued stack's too."""
        while self.outgoing is not None:
            self.elapsed = self.ramp_s
            self.advance(0.0)

    def stacks(self) -> tuple[BuiltStack, ...]:
        """The stacks being solved: current, then outgoing while ramping."""
        return (self.current,) if self.outgoing is None else (self.current, self.outgoing)

    def status(self) -> dict[str, Any]:
        """For status: the stack in force (version, source, tasks with their activation)."""
        s = 1.0 if self.outgoing is None else min(1.0, self.elapsed / self.ramp_s)
        tasks = [dict(entry, activation=s) for entry in self.current.describe()]
        out: dict[str, Any] = {
            "version": self.current.version,
            "source": self.current.spec.source,
            "ramp_s": self.ramp_s,
            "activation": s,
            "tasks": tasks,
            "outgoing": None,
            "queued": None if self.queued is None else self.queued.version,
        }
        if self.outgoing is not None:
            out["outgoing"] = {
                "version": self.outgoing.version,
                "tasks": [dict(e, activation=1.0 - s) for e in self.outgoing.describe()],
            }
        return out


__all__ = ["RAMP_EPS_S", "StackRamp"]
