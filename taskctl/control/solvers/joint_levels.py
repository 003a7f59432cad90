"""Joint-space levels in the damped hierarchy: the prior they give, the share they are granted.

A joint-space level is one whose Jacobian rows are each a scaled unit row, J_r = s_r·e_{j_r}ᵀ
(posture, posture and joint targets, joint centring: `joint_rows`). Such a level has no
kinematic singularity of its own, but below a damped Cartesian level (`damp_levels`) it is
where sign alternation came from: with a far joint target under a distance task whose goal
is out of reach, iiwa14's joints alternated at up to ±v_max every tick. Two causes, one rule
each, both Chiaverini's damped null-space projection (IEEE T-RA 1997):

- the prior. The Cartesian level was damped toward 0 unless a level below had J = s·I, so
  its step moved the wrist freely and the joint level then had to undo that in the exact null
  space. Its prior q̇_p is now built from every joint-space level below (`joint_prior`):
  joint j takes the least-squares velocity Σ s_r v_r / Σ s_r² of the highest such level that
  drives it, 0 where none does. A posture (J = s·I) gives the same prior as before.
- the exact null space. A level driving only some joints (a subset: S q̇ = v) that the level
  above also moves can only be met in that level's exact null space N, through S·N, which is
  near-singular where the arm is (the wrist's motion absorbed by an almost stretched elbow):
  the least-squares step there amplifies by 1/σ(S·N) and flips with the pose. Such a level
  is granted instead the share the damped step q̇_LM above already carries
  (`JointLevels.target`):

      v ← β·S q̇_LM + (1 − β)·v,     β = min(1, ‖v_above‖ / ‖J_above q̇_p‖),

  β the scale `_bounded_prior` gave the prior. With β = 1 (far from the goal, the workspace
  boundary) the whole joint velocity is the damped step's, smooth through the singularity,
  and q̇_LM ∈ row(J_above) + row(S), so the exact hierarchy returns q̇_LM itself; as the
  level above converges (β → 0) the level gets its own demand back and the exact null space
  (well conditioned away from singular poses). The joint level's rest points are the exact
  hierarchy's: q̇ = 0 needs q̇_p ∈ row(J_above), i.e. the joint error has no component the
  null space of the levels above could reduce (Nᵀ Sᵀ e = 0); the level above gives way to
  the prior by O(λ) there, as it does to a posture.

A level covering every joint (J = diag(s), e.g. a posture target) is well conditioned in any
null space (S·N = diag(s)·N) and keeps its own demand.

Measured (closed loop through SimulatedRobot, 10 s at dt 0.01 s, 11 out-of-reach goals x 4
stacks with a far joint target below the distance task: a wrist, one wrist joint, all joints,
a wrist over a posture; a sign flip counts where |q̇| > 1e-6): iiwa14 44/44 runs alternated
(up to 1.7 rad/s), 4/44 after, panda 42/44 (up to 2.6 rad/s), 2/44 after; what is left is a
period-2 residue of at most 2e-3 rad/s at rests with the elbow stretched (iiwa14 q4 ≈ 0).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers.problem import LevelProblem, StackProblem

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]


class JointRows(NamedTuple):
    """A joint-space level's rows: J_r = scales_r·e_{cols_r}ᵀ [rad/s or m/s per task unit].

    unique: no joint has two rows; full: every joint has exactly one row (J = diag, a
    posture or a posture target).
    """

    cols: IndexArray
    scales: FloatArray
    unique: bool
    full: bool


def joint_rows(level: LevelProblem) -> JointRows | None:
    """The joint and scale of each row when every row of J has exactly one non-zero entry."""
    J = level.J
    m, n = J.shape
    if level.identity:
        return JointRows(np.arange(n), J.diagonal().copy(), True, True)
    if m == 0 or m > n or np.count_nonzero(J) != m:  # a Cartesian level fails here
        return None
    nonzero = J != 0.0
    if not bool((np.count_nonzero(nonzero, axis=1) == 1).all()):
        return None
    cols = np.argmax(nonzero, axis=1)
    unique = len(set(cols.tolist())) == m
    return JointRows(cols, J[np.arange(m), cols], unique, unique and m == n)


def joint_prior(
    levels: Iterable[tuple[LevelProblem, JointRows | None]], n: int
) -> FloatArray | None:
    """q̇_p from the joint-space levels (highest first) [rad/s or m/s]; None: there are none.

    levels: (level, its `joint_rows`), read lazily up to the first level that settles every
    joint. Joint j: Σ s_r v_r / Σ s_r² over the rows of the first joint-space level that
    drives it (its least-squares velocity), 0 where no level does.
    """
    prior: FloatArray | None = None
    taken: NDArray[np.bool_] | None = None
    for level, joint in levels:
        if joint is None:
            continue
        if prior is None and joint.full:  # the usual case: a posture below
            out: FloatArray = np.zeros(n)
            out[joint.cols] = level.v / joint.scales
            return out
        if prior is None or taken is None:
            prior, taken = np.zeros(n), np.zeros(n, dtype=bool)
        cols, s = joint.cols, joint.scales
        if joint.unique:
            new = ~taken[cols]
            prior[cols[new]] = level.v[new] / s[new]
            taken[cols] = True
        else:
            num = np.bincount(cols, weights=s * level.v, minlength=n)
            den = np.bincount(cols, weights=s * s, minlength=n)
            fresh = (den > 0.0) & ~taken
            prior[fresh] = num[fresh] / den[fresh]
            taken |= den > 0.0
        if bool(taken.all()):
            break
    return prior


def prior_share(level: LevelProblem, prior: FloatArray) -> float:
    """β = min(1, ‖v‖ / ‖J q̇_p‖): the share of q̇_p that `_bounded_prior` lets into the step."""
    leak = level.J @ prior
    size = math.sqrt(float(leak @ leak))
    demand = math.sqrt(float(level.v @ level.v))
    return 1.0 if size <= demand else demand / size


class JointLevels:
    """One problem's joint-space levels, found lazily, and the grants of its damped steps.

    `prior(k)`: q̇_p for level k's step (`joint_prior` of the levels below k); `record(k, dq)`:
    level k's exact damped step; `target(k, v)`: the granted target of level k (None: keep
    its own), `whole`: whether that target is met by the step above (β = 1).
    """

    def __init__(self, problem: StackProblem) -> None:
        self.levels = problem.levels
        self.n = problem.nv
        self._rows: dict[int, JointRows | None] = {}
        self.dq: FloatArray | None = None
        self._step: tuple[LevelProblem, FloatArray] | None = None
        self._share: float | None = None

    def rows(self, k: int) -> JointRows | None:
        """`joint_rows` of level k (computed once)."""
        if k not in self._rows:
            self._rows[k] = joint_rows(self.levels[k])
        return self._rows[k]

    @property
    def postures_only(self) -> bool:
        """No joint-space level but J = s·I ones (the priors are then the posture's)."""
        return all(lv.identity or self.rows(k) is None for k, lv in enumerate(self.levels))

    def prior(self, k: int) -> FloatArray | None:
        """q̇_p of level k's damped step: `joint_prior` of the levels below k."""
        below = range(k + 1, len(self.levels))
        return joint_prior(((self.levels[j], self.rows(j)) for j in below), self.n)

    def record(self, k: int, dq: FloatArray, prior: FloatArray | None) -> None:
        """Level k's exact damped step dq, taken toward `prior` (None: toward 0)."""
        self.dq, self._share = dq, None
        self._step = None if prior is None else (self.levels[k], prior)

    @property
    def share(self) -> float:
        """β of the latest step (0: none, or no prior)."""
        if self._share is None:
            self._share = 0.0 if self._step is None else prior_share(*self._step)
        return self._share

    def target(self, k: int, v: FloatArray) -> FloatArray | None:
        """β·S q̇_LM + (1 − β)·v for a level driving some joints only; None: keep its own."""
        if self.dq is None or self._step is None:
            return None
        joint = self.rows(k)
        if joint is None or joint.full or self.share <= 0.0:
            return None
        granted: FloatArray = joint.scales * self.dq[joint.cols]
        if self.share >= 1.0:
            return granted
        out: FloatArray = self.share * granted + (1.0 - self.share) * v
        return out

    @property
    def whole(self) -> bool:
        """Whether the damped step carries the whole prior (β = 1: the target is met by it)."""
        return self.share >= 1.0


__all__ = ["JointLevels", "JointRows", "joint_prior", "joint_rows", "prior_share"]
