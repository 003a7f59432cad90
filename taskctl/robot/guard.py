"""The robot-side guard: every command passes here before it reaches a robot driver.

Pure and clock-injected: the caller passes `now` (a monotonic clock [s]) and `wall` (the
clock commands are stamped with, time.time() [s]); nothing here reads a clock, sleeps or does
I/O. One guard per robot process; it is not thread-safe (the process holds a lock around it).

Two halves:

- Intake, `offer(...)`: one command from the wire. It is **dropped** (refused, counted, the
  reason kept) when it does not come from the lease holder, is stale (|wall − stamp| over
  `max_age_s`), repeats or goes back in seq (not above the holder's last), goes back in epoch,
  has a non-finite or wrong-sized q̇, or asks more than `refuse_factor` times a joint's
  velocity limit (a broken or hostile controller, not a rounding overshoot). A q̇ over the
  velocity limit but within that factor is **clamped**: scaled down as a whole (direction
  kept) until every joint is at or under its limit. Otherwise it is **accepted**. A valid
  command that arrives while motion is not armed (see below) is **held**: it counts, its seq is
  remembered, nothing moves.
- Output, `tick(q, now, dt)`: the joint velocity to apply for the next dt [s], shaped so that,
  whatever arrived, |q̇| <= v_max, |q̇ − q̇_previous| <= a_max·dt (the ramp), and q stays within
  [lower, upper]: each joint brakes in time (q̇·dt + q̇²/(2·a_max) <= distance to the limit it
  moves toward, so decelerating at a_max from the next tick on stops it inside), and never
  steps past a limit. Where the ramp and the position/velocity box cannot both hold (a robot
  that starts outside its limits, or one pushed faster than it could brake), position and
  velocity win. The one exemption from the ramp is the e-stop (below).

Supervised resume: motion is **armed** only after a new command epoch from the holder (a new
goal; the holder increments `epoch` on every goal it accepts and stamps it, `epoch_stamp`) or
`resume()`. It is disarmed, and the robot decelerates to rest at a_max, by: the watchdog (no
accepted command for `watchdog_s`), a stall of the loop itself (a tick gap over `watchdog_s`:
the process was paused or starved), a change of lease holder (controller restart, reconnect),
an e-stop release, and start-up. After disarming, the epoch in force is the baseline; only a
higher one (or a resume) arms again, so a controller that comes back after a pause does not
drive on toward its old goal. The first command seen from a holder has no baseline to compare
with: it arms only if its epoch (>= 1) began after this guard started (`epoch_stamp` >
`started_wall`, wall clock), so that a restarted robot does not take up a goal given before
it existed, while a new controller's first goal moves the arm.

E-stop: `engage_estop()` latches; q̇ becomes 0 on the very next tick, *without* the a_max ramp
(a category-0 stop: for a velocity-controlled arm, zero velocity now; the drive's own brake and
current limits do the rest). Only `release_estop()` clears it, and a release disarms: motion
needs a new epoch or a resume afterwards. Persisting the latch is the robot process's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

Outcome = Literal["accepted", "clamped", "dropped", "held"]

DEFAULT_MAX_AGE_S = 0.25
"""Commands whose stamp is further than this from the robot's clock are stale [s]."""

DEFAULT_WATCHDOG_S = 0.1
"""No accepted command for this long: decelerate to rest and disarm [s]."""

DEFAULT_REFUSE_FACTOR = 2.0
"""A q̇ above this many times a joint's velocity limit is refused rather than clamped."""

POSITION_MARGIN = 1e-9
"""Slack [rad or m] in the position checks, for floating-point rounding."""


class Verdict(NamedTuple):
    """What the guard did with one command: outcome and, unless accepted as is, why."""

    outcome: Outcome
    reason: str | None = None


@dataclass(frozen=True)
class GuardLimits:
    """Per-joint limits, one entry per joint.

    Position [lower, upper] [rad or m], |q̇| <= velocity [rad/s or m/s], |q̈| <= acceleration
    [rad/s² or m/s²].
    """

    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    acceleration: FloatArray

    def __post_init__(self) -> None:
        arrays = [np.array(v, dtype=float) for v in (self.lower, self.upper)]
        arrays += [np.array(v, dtype=float) for v in (self.velocity, self.acceleration)]
        n = arrays[0].shape
        for name, arr in zip(("lower", "upper", "velocity", "acceleration"), arrays, strict=True):
            if arr.ndim != 1 or arr.shape != n or arr.size == 0 or not np.all(np.isfinite(arr)):
                raise ValueError(f"guard limits: {name} must be {n[0]} finite numbers")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(arrays[0] > arrays[1]):
            raise ValueError("guard limits: lower must not exceed upper")
        if np.any(arrays[2] <= 0.0) or np.any(arrays[3] <= 0.0):
            raise ValueError("guard limits: velocity and acceleration must be positive")

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self.lower.size)


@dataclass(frozen=True)
class GuardSettings:
    """max_age_s: stamp age limit [s]; watchdog_s [s]; refuse_factor (see the module)."""

    max_age_s: float = DEFAULT_MAX_AGE_S
    watchdog_s: float = DEFAULT_WATCHDOG_S
    refuse_factor: float = DEFAULT_REFUSE_FACTOR

    def __post_init__(self) -> None:
        for name in ("max_age_s", "watchdog_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"guard: {name} must be a positive number of seconds")
        if not (math.isfinite(self.refuse_factor) and self.refuse_factor >= 1.0):
            raise ValueError("guard: refuse_factor must be a number >= 1")


@dataclass
class GuardCounts:
    """Commands by outcome since start, and ticks whose output the ramp or limits shaped."""

    accepted: int = 0
    clamped: int = 0
    dropped: int = 0
    held: int = 0
    shaped_ticks: int = 0
    stops: dict[str, int] = field(default_factory=dict)


def braking_speed(distance: FloatArray, a_max: FloatArray, dt: float) -> FloatArray:
    """The largest speed v >= 0 with v·dt + v²/(2·a_max) <= distance (0 if distance <= 0).

    Moving at v for dt and then decelerating at a_max covers at most v·dt + v²/(2·a_max)
    (the exact sum of the discrete ramp is smaller by v·dt/2), so this speed stops in time.
    """
    d = np.maximum(distance, 0.0)
    ad = a_max * dt
    out: FloatArray = np.sqrt(ad * ad + 2.0 * a_max * d) - ad
    return np.maximum(out, 0.0)


class Guard:
    """The guard of one robot (see the module docstring). Clocks are passed in, never read."""

    def __init__(
        self,
        limits: GuardLimits,
        settings: GuardSettings | None = None,
        *,
        started_wall: float = math.inf,
    ) -> None:
        # started_wall: when the robot started [s, wall clock]; inf: a first sight never arms
        self.limits = limits
        self.started_wall = started_wall
        self.settings = settings or GuardSettings()
        self.counts = GuardCounts()
        n = limits.nq
        self.holder: str | None = None
        self.armed = False
        self.disarm_reason: str | None = "start-up: waiting for a new goal or taskctl resume"
        self.baseline_epoch: int | None = None
        self.last_seq: int | None = None
        self.last_epoch: int | None = None
        self.last_reason: str | None = None
        self.estop = False
        self.estop_reason: str | None = None
        self._target = np.zeros(n)
        self._target_at = -math.inf
        self._output = np.zeros(n)
        self._last_tick: float | None = None

    # --- lease, e-stop, resume --------------------------------------------------------------

    def set_holder(self, holder: str | None) -> None:
        """The controller that holds the lease now (None: nobody). A change disarms."""
        if holder == self.holder:
            return
        previous, self.holder = self.holder, holder
        self.last_seq = None
        self.last_epoch = None
        self.baseline_epoch = None
        what = f"lease holder changed from {previous!r} to {holder!r}"
        self._disarm("lease", f"{what}: waiting for a new goal or taskctl resume")

    def engage_estop(self, reason: str) -> None:
        """Latch the e-stop: zero velocity from the next tick on, no ramp (category 0)."""
        if not self.estop:
            self.estop, self.estop_reason = True, reason
            self._disarm("estop", f"e-stop {reason}")

    def release_estop(self) -> bool:
        """Clear the latch; True if it was engaged.

        Motion stays disarmed until a new epoch or a resume.
        """
        if not self.estop:
            return False
        self.estop, self.estop_reason = False, None
        self._disarm("estop_release", "e-stop released: waiting for a new goal or taskctl resume")
        return True

    def resume(self, now: float) -> str | None:
        """Arm motion at `now` [s] (`taskctl resume`); return why not (e-stop latched), or None.

        The watchdog then gives the holder `watchdog_s` to send its next command.
        """
        if self.estop:
            return f"cannot resume: the e-stop is latched ({self.estop_reason}); release it first"
        self.armed, self.disarm_reason = True, None
        self.baseline_epoch = self.last_epoch
        self._target[:] = 0.0
        self._target_at = now
        self.last_reason = "resumed"
        return None

    def _disarm(self, kind: str, reason: str) -> None:
        self.counts.stops[kind] = self.counts.stops.get(kind, 0) + 1
        self.armed = False
        self.disarm_reason = reason
        self.baseline_epoch = self.last_epoch
        self._target[:] = 0.0
        self._target_at = -math.inf
        self.last_reason = reason

    def hold(self, kind: str, reason: str) -> None:
        """The driver stopped the arm itself (its measurement went stale): q̇ is 0 from now.

        Disarms like the watchdog (counted once under `kind`): motion needs a new goal epoch
        or resume(), and starts from rest.
        """
        if self.armed:
            self._disarm(kind, reason)
        self._output[:] = 0.0
        self.last_reason = reason

    # --- intake -----------------------------------------------------------------------------

    def offer(
        self,
        qdot: FloatArray,
        *,
        stamp: float,
        seq: int,
        sender: str | None,
        epoch: int,
        now: float,
        wall: float,
        epoch_stamp: float = 0.0,
    ) -> Verdict:
        """Check one command and take it as the target if it passes.

        q̇ [rad/s or m/s], stamp [s, wall clock], seq, sender (the lease id it claims), epoch;
        received at `now` [s, monotonic] when the wall clock read `wall` [s]; epoch_stamp:
        when the holder's epoch began [s, wall clock].
        """
        verdict = self._check(qdot, stamp, seq, sender, epoch, wall)
        if verdict is not None:
            return self._count(verdict)
        self.last_seq = seq
        self.last_epoch = epoch
        if not self.armed:
            if self.estop:
                return self._count(Verdict("held", f"e-stop latched ({self.estop_reason})"))
            if self.baseline_epoch is None:
                fresh_goal = epoch >= 1 and epoch_stamp > self.started_wall
                self.baseline_epoch = epoch - 1 if fresh_goal else epoch
            if epoch <= self.baseline_epoch:
                return self._count(Verdict("held", f"{self.disarm_reason} (epoch {epoch})"))
            self.armed, self.disarm_reason = True, None
        v = np.asarray(qdot, dtype=float)
        vmax = self.limits.velocity
        ratio = float(np.max(np.abs(v) / vmax))
        self._target_at = now
        if ratio > 1.0:
            self._target[:] = v / ratio
            worst = int(np.argmax(np.abs(v) / vmax))
            return self._count(
                Verdict(
                    "clamped",
                    f"joint {worst + 1}: q̇ {v[worst]:.4g} over the velocity limit "
                    f"{vmax[worst]:.4g}; scaled by {1.0 / ratio:.3g}",
                )
            )
        self._target[:] = v
        return self._count(Verdict("accepted"))

    def _check(
        self, qdot: FloatArray, stamp: float, seq: int, sender: str | None, epoch: int, wall: float
    ) -> Verdict | None:
        """The reason to drop a command, or None if it passes."""
        if self.holder is None:
            return Verdict("dropped", f"sender {sender!r}: no controller holds the lease")
        if sender != self.holder:
            return Verdict("dropped", f"sender {sender!r} is not the lease holder {self.holder!r}")
        age = wall - stamp
        if not math.isfinite(age) or abs(age) > self.settings.max_age_s:
            when = "in the future" if math.isfinite(age) and age < 0 else "old"
            return Verdict(
                "dropped",
                f"stale: stamp {abs(age):.4g} s {when} (max {self.settings.max_age_s:g} s)",
            )
        if self.last_seq is not None and seq <= self.last_seq:
            return Verdict("dropped", f"seq {seq} is not above the last, {self.last_seq}")
        if self.last_epoch is not None and epoch < self.last_epoch:
            return Verdict("dropped", f"epoch {epoch} went back from {self.last_epoch}")
        v = np.asarray(qdot, dtype=float)
        if v.shape != (self.limits.nq,):
            return Verdict("dropped", f"q̇ has {v.size} values, expected {self.limits.nq}")
        if not np.all(np.isfinite(v)):
            return Verdict("dropped", "q̇ is not finite")
        over = np.abs(v) > self.settings.refuse_factor * self.limits.velocity
        if np.any(over):
            i = int(np.argmax(over))
            return Verdict(
                "dropped",
                f"joint {i + 1}: q̇ {v[i]:.4g} is more than {self.settings.refuse_factor:g}x "
                f"the velocity limit {self.limits.velocity[i]:.4g}",
            )
        return None

    def _count(self, verdict: Verdict) -> Verdict:
        c = self.counts
        if verdict.outcome == "accepted":
            c.accepted += 1
        elif verdict.outcome == "clamped":
            c.clamped += 1
        elif verdict.outcome == "dropped":
            c.dropped += 1
        else:
            c.held += 1
        if verdict.reason is not None:
            self.last_reason = verdict.reason
        return verdict

    # --- output -----------------------------------------------------------------------------

    def tick(self, q: FloatArray, now: float, dt: float) -> FloatArray:
        """The q̇ [rad/s or m/s] to apply over the next dt [s] from measured q [rad or m]."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"guard tick: dt must be a positive number of seconds, got {dt}")
        watchdog = self.settings.watchdog_s
        if self._last_tick is not None and now - self._last_tick > watchdog and self.armed:
            self._disarm("stall", f"loop stalled for {now - self._last_tick:.3g} s")
        self._last_tick = now
        if self.armed and now - self._target_at > watchdog:
            self._disarm(
                "watchdog",
                f"watchdog: no command for more than {watchdog:g} s; "
                "waiting for a new goal or taskctl resume",
            )
        if self.estop:
            self._output[:] = 0.0
            return self._output.copy()
        q = np.asarray(q, dtype=float)
        if q.shape != (self.limits.nq,) or not np.all(np.isfinite(q)):
            self._output[:] = 0.0  # no trustworthy position: stop (a driver fault)
            self.last_reason = "measured q is not finite: stopped"
            return self._output.copy()
        desired = self._target if self.armed else np.zeros(self.limits.nq)
        out = self.shape(desired, q, dt)
        if not np.array_equal(out, desired):
            self.counts.shaped_ticks += 1
        self._output[:] = out
        return out.copy()

    def shape(self, desired: FloatArray, q: FloatArray, dt: float) -> FloatArray:
        """Nearest q̇ to `desired`, per joint, in the ramp, velocity and braking boxes at q.

        Position and velocity win where the ramp cannot also hold.
        """
        lim = self.limits
        a = lim.acceleration
        brake_up = braking_speed(lim.upper - q, a, dt)
        brake_down = braking_speed(q - lim.lower, a, dt)
        # never step past a limit, even if braking in time was not possible
        step_up = np.maximum((lim.upper - q) / dt, 0.0)
        step_down = np.maximum((q - lim.lower) / dt, 0.0)
        safe_hi = np.minimum(np.minimum(lim.velocity, brake_up), step_up)
        safe_lo = -np.minimum(np.minimum(lim.velocity, brake_down), step_down)
        reach = a * dt
        ramped = np.clip(desired, self._output - reach, self._output + reach)
        out: FloatArray = np.clip(ramped, safe_lo, safe_hi)
        return out

    @property
    def output(self) -> FloatArray:
        """The last q̇ returned by tick [rad/s or m/s] (a copy)."""
        return self._output.copy()

    # --- health -----------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """The guard's part of the robot's health message (docs/protocol.md, health)."""
        c = self.counts
        return {
            "holder": self.holder,
            "armed": self.armed,
            "awaiting": None if self.armed else self.disarm_reason,
            "estop": self.estop,
            "estop_reason": self.estop_reason,
            "accepted": c.accepted,
            "clamped": c.clamped,
            "dropped": c.dropped,
            "held": c.held,
            "shaped_ticks": c.shaped_ticks,
            "stops": dict(c.stops),
            "last_reason": self.last_reason,
            "last_seq": self.last_seq,
            "epoch": self.last_epoch,
        }

    def __repr__(self) -> str:
        return (
            f"Guard(nq={self.limits.nq}, holder={self.holder!r}, armed={self.armed}, "
            f"estop={self.estop}, settings={self.settings})"
        )
