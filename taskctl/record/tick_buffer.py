"""TickBuffer: preallocated columns of controller ticks, filled by the loop, sent in batches."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from taskctl.control.controller import TickResult

FloatArray = NDArray[np.float64]


@dataclass
class TickBuffer:
    """Preallocated columns for up to `capacity` ticks."""

    capacity: int
    nq: int
    n: int = 0
    t: FloatArray = field(init=False)
    wall: FloatArray = field(init=False)
    q: FloatArray = field(init=False)
    qdot: FloatArray = field(init=False)
    pos_err: FloatArray = field(init=False)
    ori_err: FloatArray = field(init=False)
    solve_us: FloatArray = field(init=False)
    active: NDArray[np.bool_] = field(init=False)
    found: NDArray[np.bool_] = field(init=False)
    ee: FloatArray = field(init=False)
    tasks: dict[str, FloatArray] = field(default_factory=dict)
    messages: list[tuple[int, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        c, nq = self.capacity, self.nq
        self.t = np.zeros(c)
        self.wall = np.zeros(c)
        self.q = np.zeros((c, nq))
        self.qdot = np.zeros((c, nq))
        self.pos_err = np.zeros(c)
        self.ori_err = np.zeros(c)
        self.solve_us = np.zeros(c)
        self.active = np.zeros((c, nq), dtype=bool)
        self.found = np.ones(c, dtype=bool)
        self.ee = np.zeros((c, 4, 4))

    def task_array(self, name: str, dim: int) -> FloatArray:
        """The (capacity, dim) column of task `name`, NaN where a tick did not report it."""
        arr = np.full((self.capacity, dim), np.nan)
        self.tasks[name] = arr
        return arr

    def add(self, time_s: float, wall_s: float, q: FloatArray, result: TickResult) -> bool:
        """Append one tick (sim time [s], wall clock [s since the epoch]); True when full."""
        i = self.n
        self.t[i] = time_s
        self.wall[i] = wall_s
        self.q[i] = q
        self.qdot[i] = result.qdot
        self.pos_err[i] = result.position_error
        oe = result.orientation_error
        self.ori_err[i] = math.nan if oe is None else oe
        self.solve_us[i] = result.solve_time_us
        self.active[i] = result.active_limits
        self.found[i] = result.found
        self.ee[i] = result.end_effector
        for name, err in result.task_errors.items():
            arr = self.tasks.get(name)
            if arr is None:
                arr = self.task_array(name, len(err))
            arr[i] = err
        if result.message:
            self.messages.append((i, result.message))
        self.n = i + 1
        return self.n == self.capacity

    def reset(self) -> None:
        """Empty the buffer for reuse (task columns back to NaN)."""
        self.n = 0
        for arr in self.tasks.values():
            arr.fill(np.nan)
        self.messages.clear()
