"""The robot-side guard, case by case: drops, clamps, holds, ramps, brakes, e-stops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from taskctl.robot.guard import Guard, GuardLimits, GuardSettings, braking_speed

LIMITS = GuardLimits(
    lower=np.array([-1.0, -2.0]),
    upper=np.array([1.0, 2.0]),
    velocity=np.array([2.0, 1.0]),
    acceleration=np.array([10.0, 10.0]),
)
DT = 0.002


class Clock:
    """A hand-driven clock: monotonic `now` and `wall` advance together."""

    def __init__(self) -> None:
        self.now = 0.0
        self.wall = 5000.0
        self.seq = 0

    def advance(self, dt: float) -> None:
        """Let dt [s] pass."""
        self.now += dt
        self.wall += dt


def offer(
    guard: Guard,
    clock: Clock,
    qdot: list[float],
    *,
    epoch: int = 1,
    sender: str | None = "serve-a",
    stamp: float | None = None,
    seq: int | None = None,
) -> tuple[str, str | None]:
    """Offer one command stamped now (unless told), with the next seq (unless told)."""
    if seq is None:
        clock.seq += 1
        seq = clock.seq
    verdict = guard.offer(
        np.array(qdot, dtype=float),
        stamp=clock.wall if stamp is None else stamp,
        seq=seq,
        sender=sender,
        epoch=epoch,
        now=clock.now,
        wall=clock.wall,
    )
    return verdict.outcome, verdict.reason


def armed_guard(clock: Clock, settings: GuardSettings | None = None) -> Guard:
    """A guard held by serve-a, armed by epoch 1 after a baseline of epoch 0."""
    guard = Guard(LIMITS, settings)
    guard.set_holder("serve-a")
    assert offer(guard, clock, [0.0, 0.0], epoch=0)[0] == "held"
    assert offer(guard, clock, [0.0, 0.0], epoch=1)[0] == "accepted"
    assert guard.armed
    return guard


def test_braking_speed_solves_the_stopping_equation() -> None:
    """v·dt + v²/(2a) equals the distance at the returned speed; zero at or past the limit."""
    d = np.array([0.0, 1e-6, 0.01, 0.5, 3.0, -1.0])
    a = np.full(6, 7.0)
    v = braking_speed(d, a, 0.004)
    np.testing.assert_allclose(v * 0.004 + v * v / (2 * 7.0), np.maximum(d, 0.0), atol=1e-15)
    assert v[0] == 0.0 and v[-1] == 0.0


def test_an_unarmed_guard_holds_valid_commands() -> None:
    """At start-up, the holder's first epoch is the baseline: held; the next epoch arms."""
    clock = Clock()
    guard = Guard(LIMITS)
    guard.set_holder("serve-a")
    outcome, reason = offer(guard, clock, [1.0, 0.0], epoch=3)
    assert outcome == "held" and reason is not None and "waiting for a new goal" in reason
    assert offer(guard, clock, [1.0, 0.0], epoch=3)[0] == "held"
    clock.advance(DT)
    assert np.all(guard.tick(np.zeros(2), clock.now, DT) == 0.0)
    assert offer(guard, clock, [1.0, 0.0], epoch=4) == ("accepted", None)
    assert guard.counts.held == 2 and guard.counts.accepted == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sender": "intruder"}, "not the lease holder 'serve-a'"),
        ({"sender": None}, "not the lease holder"),
        ({"stamp": 5000.0 - 3600.0}, r"stale: stamp 3600 s old"),
        ({"stamp": 5000.0 + 10.0}, r"stale: stamp 10 s in the future"),
        ({"stamp": math.nan}, "stale"),
        ({"seq": 2}, "seq 2 is not above the last, 2"),
        ({"epoch": 0}, "epoch 0 went back from 1"),
    ],
)
def test_commands_that_fail_a_check_are_dropped(kwargs: dict[str, object], match: str) -> None:
    """Non-holder, stale, future, repeated seq and epoch going back: dropped with the reason."""
    clock = Clock()
    guard = armed_guard(clock)
    outcome, reason = offer(guard, clock, [0.1, 0.1], **kwargs)  # type: ignore[arg-type]
    assert outcome == "dropped"
    assert reason is not None and __import__("re").search(match, reason), reason
    assert guard.counts.dropped == 1 and guard.last_reason == reason


@pytest.mark.parametrize("bad", [[math.nan, 0.0], [0.0, math.inf], [-math.inf, 1.0]])
def test_non_finite_velocities_are_dropped(bad: list[float]) -> None:
    """NaN or inf in q̇: dropped; the target stays what it was."""
    clock = Clock()
    guard = armed_guard(clock)
    assert offer(guard, clock, [0.5, 0.0])[0] == "accepted"
    assert offer(guard, clock, bad) == ("dropped", "q̇ is not finite")
    for _ in range(200):
        clock.advance(DT)
        v = guard.tick(np.zeros(2), clock.now, DT)
        offer(guard, clock, [0.5, 0.0])
    np.testing.assert_allclose(v, [0.5, 0.0])


def test_far_over_the_limit_is_refused_just_over_is_scaled() -> None:
    """50 rad/s (25x the limit) is refused; 3 rad/s is scaled as a whole to the limit."""
    clock = Clock()
    guard = armed_guard(clock)
    outcome, reason = offer(guard, clock, [50.0, 0.0])
    assert outcome == "dropped" and reason is not None and "more than 2x" in reason
    outcome, reason = offer(guard, clock, [3.0, 0.6])
    assert outcome == "clamped" and reason is not None and "joint 1" in reason
    for _ in range(400):  # ramp up to the clamped target, far from the limits
        clock.advance(DT)
        v = guard.tick(np.array([-1.0, 0.0]) + 0.0, clock.now, DT)
        offer(guard, clock, [3.0, 0.6])
    np.testing.assert_allclose(v, [2.0, 0.4])  # direction kept: (3, 0.6) / 1.5


def test_motion_starts_from_rest_on_the_acceleration_ramp() -> None:
    """A step to 2 rad/s becomes increments of exactly a_max·dt per tick until reached."""
    clock = Clock()
    guard = armed_guard(clock)
    outputs = []
    for _ in range(120):
        offer(guard, clock, [2.0, -1.0])
        clock.advance(DT)
        outputs.append(guard.tick(np.array([-0.9, 0.0]), clock.now, DT))
    out = np.array(outputs)
    ramp = np.minimum(10.0 * DT * np.arange(1, 121), 2.0)
    np.testing.assert_allclose(out[:, 0], ramp, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], -np.minimum(10.0 * DT * np.arange(1, 121), 1.0))


def test_a_joint_driven_at_its_limit_stops_inside_it() -> None:
    """Integrated exactly, joint 1 at full speed toward +1 rad stops inside, close to it."""
    clock = Clock()
    guard = armed_guard(clock)
    q = np.zeros(2)
    for _ in range(1000):
        offer(guard, clock, [2.0, 0.0])
        clock.advance(DT)
        q = q + guard.tick(q, clock.now, DT) * DT
        assert q[0] <= 1.0 + 1e-12
    assert q[0] > 1.0 - 2.0 * DT  # it brakes late, not early (within one tick's travel)
    assert guard.output[0] == pytest.approx(0.0, abs=1e-9)


def test_watchdog_decelerates_then_holds_until_a_new_epoch() -> None:
    """No command for watchdog_s: q̇ ramps down at a_max; the old epoch stays held."""
    clock = Clock()
    guard = armed_guard(clock, GuardSettings(watchdog_s=0.05))
    for _ in range(150):
        offer(guard, clock, [1.0, 0.0])
        clock.advance(DT)
        guard.tick(np.zeros(2), clock.now, DT)
    assert guard.output[0] == pytest.approx(1.0)
    outputs = []
    for _ in range(200):  # silence
        clock.advance(DT)
        outputs.append(guard.tick(np.zeros(2), clock.now, DT)[0])
    assert not guard.armed and guard.counts.stops["watchdog"] == 1
    steps = np.diff(np.array([1.0, *outputs]))
    assert np.all(steps <= 1e-12) and np.all(steps >= -10.0 * DT - 1e-12)
    assert outputs[-1] == 0.0
    assert offer(guard, clock, [1.0, 0.0], epoch=1)[0] == "held"
    assert offer(guard, clock, [1.0, 0.0], epoch=2)[0] == "accepted"


def test_a_stalled_loop_disarms() -> None:
    """A tick gap over watchdog_s (the process was paused) disarms, even if commands came."""
    clock = Clock()
    guard = armed_guard(clock)
    clock.advance(DT)
    guard.tick(np.zeros(2), clock.now, DT)
    clock.advance(1.0)
    offer(guard, clock, [1.0, 0.0], epoch=1)
    guard.tick(np.zeros(2), clock.now, DT)
    assert not guard.armed and guard.counts.stops["stall"] == 1


def test_estop_stops_at_once_and_release_needs_a_resume() -> None:
    """E-stop: q̇ = 0 on the next tick (no ramp); after the release, resume() arms."""
    clock = Clock()
    guard = armed_guard(clock)
    for _ in range(300):
        offer(guard, clock, [1.5, 0.0])
        clock.advance(DT)
        guard.tick(np.zeros(2), clock.now, DT)
    guard.engage_estop("by test")
    assert offer(guard, clock, [1.5, 0.0], epoch=2)[0] == "held"
    clock.advance(DT)
    assert np.all(guard.tick(np.zeros(2), clock.now, DT) == 0.0)
    assert guard.resume(clock.now) is not None  # refused while latched
    assert guard.release_estop() and not guard.release_estop()
    assert offer(guard, clock, [1.5, 0.0], epoch=2)[0] == "held"
    assert guard.resume(clock.now) is None and guard.armed
    assert offer(guard, clock, [1.5, 0.0], epoch=2)[0] == "accepted"
    clock.advance(DT)
    assert guard.tick(np.zeros(2), clock.now, DT)[0] == pytest.approx(10.0 * DT)


def test_a_new_holder_starts_over() -> None:
    """A lease change disarms, forgets the seq, and takes the newcomer's first epoch as base."""
    clock = Clock()
    guard = armed_guard(clock)
    guard.set_holder("serve-b")
    assert offer(guard, clock, [0.1, 0.0], sender="serve-a")[0] == "dropped"
    assert offer(guard, clock, [0.1, 0.0], sender="serve-b", seq=0, epoch=7)[0] == "held"
    assert offer(guard, clock, [0.1, 0.0], sender="serve-b", seq=1, epoch=8)[0] == "accepted"
    health = guard.health()
    assert health["holder"] == "serve-b" and health["stops"]["lease"] == 2
    assert health["accepted"] == 2 and health["held"] == 2 and health["dropped"] == 1


def test_no_holder_no_motion() -> None:
    """Without a lease holder every command is dropped."""
    clock = Clock()
    guard = Guard(LIMITS)
    outcome, reason = offer(guard, clock, [0.1, 0.0])
    assert outcome == "dropped" and reason is not None and "no controller holds" in reason


@pytest.mark.parametrize(
    "bad",
    [
        {"lower": [0.0, 1.0], "upper": [0.0, 0.0]},
        {"velocity": [0.0, 1.0]},
        {"acceleration": [math.nan, 1.0]},
        {"lower": [0.0]},
    ],
)
def test_bad_limits_are_refused(bad: dict[str, list[float]]) -> None:
    """Limits must be finite, same-sized, ordered, with positive speeds."""
    values = {"lower": [-1.0, -1.0], "upper": [1.0, 1.0], "velocity": [1.0, 1.0]}
    values["acceleration"] = [1.0, 1.0]
    values.update(bad)
    with pytest.raises(ValueError, match="guard limits"):
        GuardLimits(**{k: np.array(v) for k, v in values.items()})


def test_a_first_sight_arms_only_for_a_goal_newer_than_the_robot() -> None:
    """First command from a holder: epoch >= 1 begun after start-up arms; older is held."""
    clock = Clock()
    for epoch_stamp, outcome in ((clock.wall - 10.0, "held"), (clock.wall + 1.0, "accepted")):
        guard = Guard(LIMITS, started_wall=clock.wall)
        guard.set_holder("serve-a")
        verdict = guard.offer(
            np.zeros(2),
            stamp=clock.wall,
            seq=1,
            sender="serve-a",
            epoch=4,
            epoch_stamp=epoch_stamp,
            now=clock.now,
            wall=clock.wall,
        )
        assert verdict.outcome == outcome
    guard = Guard(LIMITS, started_wall=clock.wall)
    guard.set_holder("serve-a")
    verdict = guard.offer(
        np.zeros(2), stamp=clock.wall, seq=1, sender="serve-a", epoch=0, now=0.0, wall=clock.wall
    )
    assert verdict.outcome == "held"  # epoch 0: no goal at all
