"""benchmarks.settle's target: joints alternating sign, not smooth zero crossings."""

from __future__ import annotations

import numpy as np

from benchmarks.settle import DT, _alternating, _motion


def _last_second(columns: list[np.ndarray]) -> np.ndarray:
    """A 10 s q̇ record (rows: ticks at DT) whose last second is `columns`, zeros before."""
    window = int(1.0 / DT)
    qdots = np.zeros((int(10.0 / DT), len(columns)))
    qdots[-window:] = np.column_stack(columns)
    return qdots


def test_a_smooth_zero_crossing_is_one_flip_and_no_alternation() -> None:
    t = np.linspace(0.0, 1.0, int(1.0 / DT))
    easing = 4e-4 * (0.5 - t)  # decays through zero once, as panda's boundary goal's joint 1
    qdots = _last_second([easing, np.zeros_like(t)])
    assert _motion(qdots)[0] == 1
    assert _alternating(qdots) == 0


def test_chatter_alternates_and_round_off_does_not_count() -> None:
    n = int(1.0 / DT)
    chatter = 2.0 * (-1.0) ** np.arange(n)  # ±v_max on every tick
    round_off = 1e-7 * (-1.0) ** np.arange(n)  # below 1e-6: no sign
    twice = np.concatenate(
        [np.full(n // 3, 1e-3), np.full(n // 3, -1e-3), np.full(n - 2 * (n // 3), 1e-3)]
    )
    qdots = _last_second([chatter, round_off, twice])
    assert _alternating(qdots) == 2  # the chattering joint and the one reversing twice
    assert _motion(qdots)[0] == (n - 1) + 2
