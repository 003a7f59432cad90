"""Safety envelope: which goals a controller accepts, and a token bucket for goal rates.

Pure logic (no I/O, no clock but the one passed in). `taskctl serve` builds one Envelope per
robot from its config (`[envelope.<robot>]`, see taskctl.serve.config) and checks each decoded goal
with `check_goal` before it replaces the goal in force; the joint acceleration cap is applied
by the Controller (`max_joint_acceleration`, taskctl.control.limits.AccelerationLimit), not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from taskctl.errors import ConfigError
from taskctl.link.messages import Goal

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box lower <= p <= upper [m], in the robot's base frame."""

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]

    def __post_init__(self) -> None:
        values = (*self.lower, *self.upper)
        if len(self.lower) != 3 or len(self.upper) != 3 or not all(map(math.isfinite, values)):
            raise ConfigError(
                f"workspace box: expected two points of 3 finite numbers [m], got "
                f"{list(self.lower)} and {list(self.upper)}"
            )
        if any(lo >= up for lo, up in zip(self.lower, self.upper, strict=True)):
            raise ConfigError(
                f"workspace box: every lower coordinate must be below the upper one, got "
                f"lower {list(self.lower)}, upper {list(self.upper)}"
            )

    def contains(self, p: FloatArray) -> bool:
        """True when p lies in the box (boundary included)."""
        return bool(np.all(p >= np.asarray(self.lower)) and np.all(p <= np.asarray(self.upper)))


@dataclass(frozen=True)
class Sphere:
    """A ball ‖p − center‖ <= radius [m], in the robot's base frame."""

    center: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        if len(self.center) != 3 or not all(map(math.isfinite, self.center)):
            raise ConfigError(
                f"workspace sphere: center must be 3 finite numbers [m], got {list(self.center)}"
            )
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise ConfigError(
                f"workspace sphere: radius must be a positive number [m], got {self.radius}"
            )

    def distance(self, p: FloatArray) -> float:
        """‖p − center‖ [m]."""
        return float(np.linalg.norm(p - np.asarray(self.center)))


@dataclass(frozen=True)
class Envelope:
    """A robot's safety envelope; None fields are off.

    box, sphere: the goal workspace; a goal position must lie in every one given (their
    intersection). max_goal_step: the largest distance [m] between a goal's position and the
    previous accepted goal's (the first goal is checked against the workspace only).
    A goal whose feed-forward twist has an axis over max_ee_linear_speed / max_ee_angular_speed
    is rejected too.
    max_joint_acceleration: |q̈| cap [rad/s² or m/s²], one number for every joint or one per
    joint, applied by the controller as bounds on q̇ (not by `check_goal`).
    max_ee_linear_speed [m/s], max_ee_angular_speed [rad/s]: caps on each world axis of the
    end effector's twist J·q̇, constraints of the solver (control.limits.EndEffectorSpeedLimit).
    """

    box: Box | None = None
    sphere: Sphere | None = None
    max_goal_step: float | None = None
    max_joint_acceleration: float | tuple[float, ...] | None = None
    max_ee_linear_speed: float | None = None
    max_ee_angular_speed: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_ee_linear_speed", "max_ee_angular_speed"):
            cap = getattr(self, name)
            if cap is not None and not (math.isfinite(cap) and cap > 0.0):
                raise ConfigError(f"{name} must be a positive number, got {cap}")
        step = self.max_goal_step
        if step is not None and not (math.isfinite(step) and step > 0.0):
            raise ConfigError(f"max_goal_step_m must be a positive number [m], got {step}")
        acc = self.max_joint_acceleration
        values = (acc,) if isinstance(acc, int | float) else acc or ()
        if not all(math.isfinite(a) and a > 0.0 for a in values) or acc == ():
            raise ConfigError(
                f"max_joint_acceleration must be a positive number or a list of them "
                f"[rad/s² or m/s²], got {acc}"
            )

    @property
    def checks_goals(self) -> bool:
        """True when `check_goal` can reject anything."""
        limits = (self.box, self.sphere, self.max_goal_step)
        caps = (self.max_ee_linear_speed, self.max_ee_angular_speed)
        return any(x is not None for x in (*limits, *caps))

    def check_goal(self, goal: Goal, previous: Goal | None) -> str | None:
        """The reason `goal` is outside the envelope, or None if it is acceptable.

        previous: the goal in force (the last accepted one), or None before the first.
        """
        p = np.asarray(goal.position, dtype=float)
        for name, cap, twist, unit in (
            ("linear_velocity", self.max_ee_linear_speed, goal.linear_velocity, "m/s"),
            ("angular_velocity", self.max_ee_angular_speed, goal.angular_velocity, "rad/s"),
        ):
            speed = float(np.max(np.abs(np.asarray(twist, dtype=float))))
            if cap is not None and speed > cap:
                return (
                    f"feed-forward {name} {_fmt(np.asarray(twist))} {unit} is over the end "
                    f"effector's speed cap {cap:g} {unit} (per axis)"
                )
        if self.box is not None and not self.box.contains(p):
            return (
                f"position {_fmt(p)} is outside the workspace box "
                f"{list(self.box.lower)}..{list(self.box.upper)} [m]"
            )
        if self.sphere is not None:
            d = self.sphere.distance(p)
            if d > self.sphere.radius:
                return (
                    f"position {_fmt(p)} is {d:.4g} m from the workspace sphere's center "
                    f"{list(self.sphere.center)}, more than its radius {self.sphere.radius:g} m"
                )
        if self.max_goal_step is not None and previous is not None:
            step = float(np.linalg.norm(p - np.asarray(previous.position, dtype=float)))
            if step > self.max_goal_step:
                return (
                    f"position {_fmt(p)} is {step:.4g} m from the goal in force "
                    f"{_fmt(previous.position)}, more than max_goal_step_m "
                    f"{self.max_goal_step:g} m"
                )
        return None

    def __repr__(self) -> str:
        return (
            f"Envelope(box={self.box}, sphere={self.sphere}, max_goal_step={self.max_goal_step}, "
            f"max_joint_acceleration={self.max_joint_acceleration}, "
            f"max_ee_linear_speed={self.max_ee_linear_speed}, "
            f"max_ee_angular_speed={self.max_ee_angular_speed})"
        )


def _fmt(p: FloatArray) -> str:
    return "[" + ", ".join(f"{float(v):.4g}" for v in p) + "]"


def check_goal(envelope: Envelope, goal: Goal, previous: Goal | None) -> str | None:
    """`envelope.check_goal(goal, previous)`: the rejection reason, or None."""
    return envelope.check_goal(goal, previous)


# --- rate limiting -----------------------------------------------------------------------------


class TokenBucket:
    """Allow `rate` events per second on average, bursts of up to `burst` (not thread-safe).

    The bucket starts full; `take(now)` spends one token if there is one. `now` is any
    monotonic clock in seconds (the caller's, so that the logic stays testable).
    """

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate = float(rate)
        self.burst = float(burst)
        self.tokens = float(burst)
        self.stamp = now

    def take(self, now: float) -> bool:
        """Spend one token; False when the bucket is empty (the event is over the rate)."""
        elapsed = max(0.0, now - self.stamp)
        self.stamp = max(self.stamp, now)
        self.tokens = min(self.burst, self.tokens + elapsed * self.rate)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


MAX_SOURCES = 64
"""Sources with a bucket of their own; later new sources share the bucket OTHER_SOURCES."""
ANONYMOUS = "<anonymous>"
"""The bucket of goals that name no source."""
OTHER_SOURCES = "<other>"


class GoalRateLimiter:
    """A token bucket per goal source plus one for all sources together (not thread-safe).

    rate_hz / burst: per source [goals/s, goals]; total_rate_hz: all sources of one robot
    together (burst scaled alike). A goal passes when its source's bucket and the total bucket
    both have a token. At most MAX_SOURCES sources get a bucket each; later new sources share
    the OTHER_SOURCES bucket, so memory is bounded whatever sources a sender invents (and
    inventing sources cannot get past the total bucket).
    """

    def __init__(self, rate_hz: float, burst: float, total_rate_hz: float, now: float) -> None:
        self.rate_hz, self.burst, self.total_rate_hz = rate_hz, burst, total_rate_hz
        self.total = TokenBucket(total_rate_hz, burst * total_rate_hz / rate_hz, now)
        self.sources: dict[str, TokenBucket] = {}

    def allow(self, source: str | None, now: float) -> bool:
        """True if a goal from `source` (None: anonymous) may pass now; spends its tokens."""
        name = ANONYMOUS if source is None else source
        bucket = self.sources.get(name)
        if bucket is None:
            if len(self.sources) >= MAX_SOURCES:
                name = OTHER_SOURCES
                bucket = self.sources.get(name)
            if bucket is None:
                bucket = TokenBucket(self.rate_hz, self.burst, now)
                self.sources[name] = bucket
        if not bucket.take(now):
            return False
        return self.total.take(now)
