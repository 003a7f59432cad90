"""Limit and Constraint: inequalities on q̇ derived from the robot's limits (pink's Limit)."""

from __future__ import annotations

import abc
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.configuration import Configuration

FloatArray = NDArray[np.float64]


class Constraint(NamedTuple):
    """Linear inequality G q̇ <= h."""

    G: FloatArray
    h: FloatArray


class Bounds(NamedTuple):
    """Box lower <= q̇ <= upper [rad/s or m/s], one entry per joint."""

    lower: FloatArray
    upper: FloatArray


class Limit(abc.ABC):
    """A limit on q̇ at a configuration, as a box (every limit here is per joint)."""

    @abc.abstractmethod
    def compute_bounds(self, configuration: Configuration, dt: float) -> Bounds:
        """Box on q̇ for a step of dt [s] from the configuration."""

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
    n = configuration.robot.nq
    lower = np.full(n, -np.inf)
    upper = np.full(n, np.inf)
    for limit in limits:
        lo, up = limit.compute_bounds(configuration, dt)
        np.maximum(lower, lo, out=lower)
        np.minimum(upper, up, out=upper)
        empty = lower > upper
        if np.any(empty):
            # keep the newer limit's box on empty joints, clipped toward the older one
            lower[empty] = np.minimum(np.maximum(lo[empty], upper[empty]), up[empty])
            upper[empty] = lower[empty]
    return Bounds(lower, upper)
