"""The end-effector trail: the last TRAIL_POINTS positions, one per TRAIL_PERIOD_S of sim time."""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import NDArray

from taskctl.record.entities import TRAIL_PERIOD_S, TRAIL_POINTS, TRAIL_SEND_PERIOD_S

FloatArray = NDArray[np.float64]


class Trail:
    """A ring of recent end-effector positions [m, root frame] and when to re-send it."""

    def __init__(self) -> None:
        self.points = np.zeros((TRAIL_POINTS, 3), dtype=np.float32)
        self.length = 0
        self._last_t = -math.inf
        self._sent_t = -math.inf
        self._dirty = False
        self.t = 0.0  # sim time of the newest tick seen [s]
        self.wall = 0.0  # wall-clock time the newest batch was seen [s since the epoch]

    def add(self, t: FloatArray, positions: FloatArray) -> None:
        """Take ticks at sim times t [s] with end-effector positions (len(t), 3) [m]."""
        if len(t) == 0:
            return
        for r in range(len(t)):
            if t[r] - self._last_t < TRAIL_PERIOD_S and t[r] >= self._last_t:
                continue
            self._last_t = float(t[r])
            if self.length == TRAIL_POINTS:
                self.points[:-1] = self.points[1:]
                self.length -= 1
            self.points[self.length] = positions[r]
            self.length += 1
            self._dirty = True
        self.t = float(t[-1])
        self.wall = time.time()

    def due(self, *, force: bool) -> bool:
        """True when the trail changed and should be sent now (force: whatever the period).

        A True answer marks it sent.
        """
        if not self._dirty or self.length < 2:
            return False
        if not force and self.t - self._sent_t < TRAIL_SEND_PERIOD_S:
            return False
        self._sent_t = self.t
        self._dirty = False
        return True
