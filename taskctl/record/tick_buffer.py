"""TickBuffer: preallocated columns of controller ticks, filled by the loop, sent in batches."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from taskctl.control.controller import TickResult

FloatArray = NDArray[np.float64]


def wrapped_joints(
    lower: FloatArray, upper: FloatArray, revolute: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """Revolute joints spanning more than one turn (the kinematic robot wraps them)."""
    span: NDArray[np.bool_] = np.asarray(upper) - np.asarray(lower) > 2.0 * math.pi + 1e-9
    wrapped: NDArray[np.bool_] = np.asarray(revolute, dtype=bool) & span
    return wrapped


class Tracking:
    """Commanded against measured: what the previous tick commanded for this tick.

    At tick k: q_cmd = q_{k-1} + q̇_cmd,{k-1}·dt (the command's q target), tracking error
    e_q = q_cmd − q_k [rad or m] and e_q̇ = q̇_cmd,{k-1} − q̇_measured,k [rad/s or m/s] (NaN
    without a measured q̇ or before the first command). Revolute joints in `wrapped` (those
    spanning more than a turn, which a simulator may wrap) take e_q the short way round.
    """

    def __init__(self, nq: int, wrapped: NDArray[np.bool_] | None = None) -> None:
        self.wrapped = np.zeros(nq, dtype=bool) if wrapped is None else np.asarray(wrapped)
        self._target: FloatArray = np.full(nq, np.nan)
        self._qdot: FloatArray = np.full(nq, np.nan)

    def update(
        self, q: FloatArray, qdot_measured: FloatArray | None, result: TickResult
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(q_cmd, q̇_measured, e_q, e_q̇) for this tick; remembers this tick's command."""
        q_cmd = self._target
        e_q = q_cmd - q
        w = self.wrapped
        if np.any(w):
            e_q[w] = np.mod(e_q[w] + math.pi, 2.0 * math.pi) - math.pi
        measured = np.full(q.shape, np.nan) if qdot_measured is None else qdot_measured
        e_qdot = self._qdot - measured
        self._target = np.asarray(result.q_next, dtype=float).copy()
        self._qdot = np.asarray(result.qdot, dtype=float).copy()
        return q_cmd, measured, e_q, e_qdot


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
    q_cmd: FloatArray = field(init=False)
    qdot_meas: FloatArray = field(init=False)
    track_q: FloatArray = field(init=False)
    track_qdot: FloatArray = field(init=False)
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
        self.q_cmd = np.full((c, nq), np.nan)
        self.qdot_meas = np.full((c, nq), np.nan)
        self.track_q = np.full((c, nq), np.nan)
        self.track_qdot = np.full((c, nq), np.nan)

    def task_array(self, name: str, dim: int) -> FloatArray:
        """The (capacity, dim) column of task `name`, NaN where a tick did not report it."""
        arr = np.full((self.capacity, dim), np.nan)
        self.tasks[name] = arr
        return arr

    def add(
        self,
        time_s: float,
        wall_s: float,
        q: FloatArray,
        result: TickResult,
        tracking: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None,
    ) -> bool:
        """Append one tick (sim time [s], wall clock [s since the epoch]); True when full.

        tracking: Tracking.update's (q_cmd, q̇_measured, e_q, e_q̇) for this tick (None: NaN).
        """
        i = self.n
        if tracking is None:
            for column in (self.q_cmd, self.qdot_meas, self.track_q, self.track_qdot):
                column[i] = np.nan
        else:
            self.q_cmd[i], self.qdot_meas[i], self.track_q[i], self.track_qdot[i] = tracking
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
            if arr is None or arr.shape[1] != len(err):  # new, or resized by a new task stack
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


class DroppedTicks:
    """A run of tick buffers dropped instead of written: how many, and their sim times [s]."""

    def __init__(self) -> None:
        self.n = 0
        self.t_first = self.t_last = self.wall_first = math.nan

    def add(self, batch: TickBuffer) -> None:
        """Count the ticks of `batch`."""
        if batch.n == 0:
            return
        if self.n == 0:
            self.t_first, self.wall_first = float(batch.t[0]), float(batch.wall[0])
        self.t_last = float(batch.t[batch.n - 1])
        self.n += batch.n

    def text(self, why: str) -> str:
        """The WARN event that marks the gap in the recording."""
        return (
            f"recording: {self.n} ticks at sim time {self.t_first:.3f}-{self.t_last:.3f} s not "
            f"written: {why}"
        )


_COLUMNS = (
    "t", "wall", "q", "qdot", "pos_err", "ori_err", "solve_us", "active", "found", "ee",
    "q_cmd", "qdot_meas", "track_q", "track_qdot",
)  # fmt: skip
"""The per-tick columns of a TickBuffer (tasks and messages are joined apart)."""


def merge_batches(batches: list[TickBuffer]) -> list[TickBuffer]:
    """Consecutive buffers joined into as few as possible, in order, empty ones left out.

    A backlog written as one buffer costs Rerun a fraction per tick of many small ones (each
    `send_columns` has a fixed cost). Buffers join while every task column they share has the
    same width; a task stack that resizes a task starts a new buffer.
    """
    runs: list[list[TickBuffer]] = []
    dims: dict[str, int] = {}
    for b in batches:
        if b.n == 0:
            continue
        widths = {name: arr.shape[1] for name, arr in b.tasks.items()}
        if runs and all(dims.get(name, w) == w for name, w in widths.items()):
            runs[-1].append(b)
            dims.update(widths)
        else:
            runs.append([b])
            dims = widths
    return [run[0] if len(run) == 1 else _join(run) for run in runs]


def _join(run: list[TickBuffer]) -> TickBuffer:
    """One full buffer holding the ticks of `run`, in order (task columns NaN where absent)."""
    total = sum(b.n for b in run)
    out = TickBuffer(total, run[0].nq)
    for name in _COLUMNS:
        np.concatenate([getattr(b, name)[: b.n] for b in run], out=getattr(out, name))
    start = 0
    for b in run:
        for name, arr in b.tasks.items():
            column = out.tasks.get(name)
            if column is None:
                column = out.task_array(name, arr.shape[1])
            column[start : start + b.n] = arr[: b.n]
        out.messages.extend((start + i, text) for i, text in b.messages)
        start += b.n
    out.n = total
    return out
