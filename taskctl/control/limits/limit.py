"""Limit, Constraint, Rows: inequalities on q̇ derived from the robot's limits (pink's Limit)."""

from __future__ import annotations

import abc
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.model.configuration import Configuration

FloatArray = NDArray[np.float64]


class Constraint(NamedTuple):
    """Linear inequality G q̇ <= h."""

    G: FloatArray
    h: FloatArray


class Bounds(NamedTuple):
    """Box lower <= q̇ <= upper [rad/s or m/s], one entry per joint."""

    lower: FloatArray
    upper: FloatArray


class Rows(NamedTuple):
    """General linear inequalities lower <= C q̇ <= upper (±inf: no bound), C (p, nv)."""

    C: FloatArray
    lower: FloatArray
    upper: FloatArray


class Limit(abc.ABC):
    """A limit on q̇ at a configuration: a box per joint, and optionally linear rows.

    has_box: False for a limit that only gives rows (its box is skipped by intersect_bounds).
    A limit with rows overrides `compute_rows`; the hqp and weighted solvers honour the rows
    as constraints at every priority level, pinv by scaling q̇ (see taskctl.control.solvers).
    """

    has_box: ClassVar[bool] = True

    @abc.abstractmethod
    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """Box on q̇ for a step of dt [s] from the configuration."""

    def compute_rows(self, configuration: Configuration, dt: float) -> Rows | None:
        """Linear inequality rows on q̇ (None: this limit has none)."""
        return None

    def compute_constraint(self, configuration: Configuration, dt: float) -> Constraint:
        """The same box as G q̇ <= h with G = [I; −I], h = [upper; −lower]."""
        lower, upper = self.compute_bounds(configuration, dt)
        n = lower.size
        eye = np.eye(n)
        return Constraint(G=np.vstack([eye, -eye]), h=np.concatenate([upper, -lower]))


def intersect_bounds(
    limits: list[Limit] | tuple[Limit, ...], configuration: Configuration, dt: float
) -> Bounds:
    """Intersection of every limit's box; where it would be empty, the box of the later limit.

    Limits are applied in order: the velocity limit is expected last, so that a joint outside
    its position range is driven back at (at most) its velocity limit instead of yielding an
    empty, infeasible box.
    """
    lower: FloatArray | None = None
    upper: FloatArray | None = None
    for limit in limits:
        if not limit.has_box:
            continue
        lo, up = limit.compute_bounds(configuration, dt)
        if lower is None or upper is None:
            lower = np.array(lo, dtype=float)
            upper = np.array(up, dtype=float)
            continue
        np.maximum(lower, lo, out=lower)
        np.minimum(upper, up, out=upper)
        if (lower > upper).any():
            empty = lower > upper
            # keep the newer limit's box on empty joints, clipped toward the older one
            lower[empty] = np.minimum(np.maximum(lo[empty], upper[empty]), up[empty])
            upper[empty] = lower[empty]
    if lower is None or upper is None:
        n = configuration.robot.nq
        return Bounds(np.full(n, -np.inf), np.full(n, np.inf))
    return Bounds(lower, upper)


def inequality_rows(
    limits: list[Limit] | tuple[Limit, ...], configuration: Configuration, dt: float
) -> Rows | None:
    """Every limit's inequality rows stacked (None when no limit has any)."""
    found = [r for r in (limit.compute_rows(configuration, dt) for limit in limits) if r]
    if not found:
        return None
    if len(found) == 1:
        return found[0]
    return Rows(
        np.concatenate([r.C for r in found]),
        np.concatenate([r.lower for r in found]),
        np.concatenate([r.upper for r in found]),
    )


def join_rows(first: Rows | None, second: Rows | None) -> Rows | None:
    """Two sets of rows stacked (either may be None)."""
    if first is None:
        return second
    if second is None:
        return first
    return Rows(
        np.concatenate([first.C, second.C]),
        np.concatenate([first.lower, second.lower]),
        np.concatenate([first.upper, second.upper]),
    )
