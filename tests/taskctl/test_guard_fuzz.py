"""Hypothesis fuzzing of the robot-side guard: no command stream breaks the limits.

Random streams of commands (any magnitude, NaN/inf, any stamp, seq, sender, epoch), lease
changes, e-stops, releases, resumes and ticks of random length drive a guard whose output is
integrated exactly (q ← q + q̇·dt, no saturation: the guard alone must keep q inside). After every
tick: |q̇| <= v_max, lower <= q <= upper, and |Δq̇| <= a_max·dt, except on the tick an e-stop
stops the joints (exempt from the ramp by design, docs/security.md), where q̇ is exactly zero.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taskctl.robot.guard import Guard, GuardLimits, GuardSettings

pytestmark = pytest.mark.slow  # Hypothesis fuzzing: about 30 s a test on a busy machine

TOL = 1e-9
SENDERS = ("serve-a", "serve-b", None)

LIMITS = GuardLimits(
    lower=np.array([-1.0, -0.2, -3.0]),
    upper=np.array([1.0, 0.3, 3.0]),
    velocity=np.array([2.0, 0.5, 1.0]),
    acceleration=np.array([10.0, 3.0, 40.0]),
)

moderate = st.floats(min_value=-4.0, max_value=4.0)
magnitudes = st.one_of(
    moderate,
    moderate,
    moderate,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1e300, -1e300, math.nan, math.inf, -math.inf]),
)
hostile = st.tuples(
    st.just("offer"),
    st.lists(magnitudes, min_size=3, max_size=3),
    st.one_of(st.floats(min_value=-1.0, max_value=1.0), st.floats(allow_nan=True)),  # stamp
    st.integers(min_value=-3, max_value=3),  # seq step
    st.sampled_from(SENDERS),
    st.integers(min_value=-1, max_value=2),  # epoch step
)
plausible = st.tuples(  # fresh, in order, from the holder, so that the robot really moves
    st.just("offer"),
    st.lists(moderate, min_size=3, max_size=3),
    st.just(0.0),
    st.just(1),
    st.just("serve-a"),
    st.integers(min_value=0, max_value=1),
)
ticks = st.tuples(st.just("tick"), st.floats(min_value=1e-4, max_value=0.05))
others = st.sampled_from(
    [("estop",), ("release",), ("release",), ("resume",), ("resume",), ("pause",)]
    + [("holder", "serve-a")] * 3
    + [("holder", "serve-b"), ("holder", None)]
)
KINDS = ["plausible"] * 6 + ["hostile"] * 2 + ["tick"] * 8 + ["other"]


@st.composite
def event(draw: st.DrawFn) -> tuple[Any, ...]:
    """One event, mostly plausible commands and ticks (so that the arm moves), some hostile."""
    kind = draw(st.sampled_from(KINDS))
    strategy = {"plausible": plausible, "hostile": hostile, "tick": ticks, "other": others}[kind]
    value: tuple[Any, ...] = draw(strategy)
    return value


events = st.lists(event(), min_size=20, max_size=400)


def run_stream(q0: list[float], stream: list[tuple[Any, ...]]) -> int:
    """Play `stream` against a guard and an exact integrator; assert the limits; return ticks."""
    guard = Guard(LIMITS, GuardSettings(max_age_s=0.25, watchdog_s=0.1))
    guard.set_holder("serve-a")
    q = np.array(q0)
    v_prev = np.zeros(3)
    now, wall, seq, epoch, n_ticks = 0.0, 1000.0, 0, 0, 0
    for event in stream:
        kind = event[0]
        if kind == "offer":
            _, qdot, stamp_offset, seq_step, sender, epoch_step = event
            seq, epoch = seq + seq_step, max(epoch + epoch_step, 0)
            stamp = wall + stamp_offset if math.isfinite(stamp_offset) else stamp_offset
            guard.offer(
                np.array(qdot), stamp=stamp, seq=seq, sender=sender, epoch=epoch,
                now=now, wall=wall,
            )  # fmt: skip
        elif kind == "tick":
            dt = event[1]
            now, wall = now + dt, wall + dt
            v = guard.tick(q, now, dt)
            n_ticks += 1
            assert np.all(np.abs(v) <= LIMITS.velocity + TOL), (v, LIMITS.velocity)
            if guard.estop:
                assert np.all(v == 0.0)
            else:
                assert np.all(np.abs(v - v_prev) <= LIMITS.acceleration * dt + TOL), (v, v_prev)
            q = q + v * dt
            assert np.all(q >= LIMITS.lower - TOL) and np.all(q <= LIMITS.upper + TOL), q
            v_prev = v
        elif kind == "estop":
            guard.engage_estop("by the fuzzer")
        elif kind == "release":
            guard.release_estop()
        elif kind == "resume":
            guard.resume(now)
        elif kind == "holder":
            guard.set_holder(event[1])
        else:  # the loop was paused: time jumps, the next tick's dt does not show it
            now, wall = now + 0.5, wall + 0.5
    return n_ticks


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    q0=st.tuples(
        st.floats(min_value=-1.0, max_value=1.0),
        st.floats(min_value=-0.2, max_value=0.3),
        st.floats(min_value=-3.0, max_value=3.0),
    ),
    stream=events,
)
def test_no_command_stream_breaks_the_limits(q0: tuple[float, ...], stream: list[Any]) -> None:
    """Whatever arrives, |q̇| <= v_max, q in [lower, upper], |Δq̇| <= a_max·dt (but e-stop)."""
    run_stream(list(q0), stream)


@settings(max_examples=100, deadline=None)
@given(
    q0=st.floats(min_value=-1.0, max_value=1.0),
    speed=st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
    dts=st.lists(st.floats(min_value=1e-4, max_value=0.02), min_size=50, max_size=400),
)
def test_a_holder_pushing_at_a_limit_brakes_in_time(
    q0: float, speed: float, dts: list[float]
) -> None:
    """A fresh, armed holder streaming one velocity (any size) toward a limit never passes it."""
    guard = Guard(LIMITS, GuardSettings(max_age_s=0.25, watchdog_s=0.1))
    guard.set_holder("serve-a")
    q = np.array([q0, 0.0, 0.0])
    v_prev = np.zeros(3)
    now = 0.0
    qdot = np.array([speed, speed, -speed])
    guard.offer(qdot, stamp=now, seq=0, sender="serve-a", epoch=0, now=now, wall=now)
    for seq, dt in enumerate(dts, start=1):
        guard.offer(qdot, stamp=now, seq=seq, sender="serve-a", epoch=1, now=now, wall=now)
        now += dt
        v = guard.tick(q, now, dt)
        assert np.all(np.abs(v - v_prev) <= LIMITS.acceleration * dt + TOL)
        assert np.all(np.abs(v) <= LIMITS.velocity + TOL)
        q = q + v * dt
        assert np.all(q >= LIMITS.lower - TOL) and np.all(q <= LIMITS.upper + TOL)
        v_prev = v
