"""_hqp.c's certificate, reusing a QR, decides and bounds exactly as its full path.

A level whose held rows are the level above's alone (no two-sided bound active) takes that
level's QR of J instead of factorising its held rows. The full path is forced by an empty level
(J = 0, v = 0) between the first two levels: it holds nothing and is certified with bound 0,
but it stands between the level whose QR the next one would reuse, so that level factorises its
held rows itself. Every other level's (bound, allowed) and the return code must be the same
floats. Problems: random stacks (dependent rows, rows scaled 10^±3, posture levels, tight,
one-sided and empty boxes) and arm-like stacks with a box tight enough that bounds are active,
at the kernel's answer and at moved points.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from taskctl.control.solvers import LevelProblem, StackProblem
from taskctl.control.solvers._hqp import certify as c_certify
from taskctl.control.solvers.certificate import ACTIVE_RTOL, KKT_RTOL
from taskctl.control.solvers.fuzz import random_stack
from taskctl.control.solvers.kernel_backend import KernelBackend
from taskctl.control.solvers.problem import RESIDUAL_RTOL

FloatArray = NDArray[np.float64]


def _certify(
    levels: tuple[LevelProblem, ...], problem: StackProblem, x: FloatArray
) -> tuple[int, FloatArray]:
    """_hqp.certify's code and info (info[1]: first uncertified level; (bound, allowed)s)."""
    info = np.zeros(2 + 2 * len(levels))
    args = (RESIDUAL_RTOL, KKT_RTOL, ACTIVE_RTOL)
    return c_certify(levels, problem.lower, problem.upper, x, info, *args), info


def _with_empty_level(problem: StackProblem) -> tuple[LevelProblem, ...]:
    """The levels with an all-zero level (as many rows as the first) after the first."""
    first = problem.levels[0]
    empty = LevelProblem(np.zeros_like(first.J), np.zeros_like(first.v))
    return (first, empty, *problem.levels[1:])


def _arm_problem(rng: np.random.Generator, box: float) -> StackProblem:
    """7 joints: 3 + 3 task rows, then a posture level s·I, over the box ±box.

    The second level's first row is, at random, a copy of the first's (a dependent held row).
    """
    J1, J2 = rng.normal(size=(3, 7)), rng.normal(size=(3, 7))
    if rng.random() < 0.3:
        J2[0] = J1[0]
    posture = LevelProblem(0.3 * np.eye(7), 0.3 * rng.normal(size=7), identity=True)
    levels = (LevelProblem(J1, rng.normal(size=3)), LevelProblem(J2, rng.normal(size=3)), posture)
    return StackProblem(levels, np.full(7, -box), np.full(7, box))


def _problems() -> list[StackProblem]:
    """Stacks of at least two levels without hard or inequality rows (the C path's)."""
    rng = np.random.default_rng(20261224)
    out = [_arm_problem(rng, box) for box in (10.0, 0.3, 0.05) for _ in range(15)]
    while len(out) < 150:
        p = random_stack(rng, max_joints=10, max_levels=4, harsh=bool(rng.random() < 0.5))
        if len(p.levels) >= 2 and p.C is None and all(lv.G is None for lv in p.levels):
            out.append(p)
    return out


def test_the_reused_qr_certifies_exactly_as_the_full_path() -> None:
    """Same code, same (bound, allowed) floats per level, at the kernel's answer and moved."""
    backend = KernelBackend(certify=False)
    rng = np.random.default_rng(7)
    reused = certified = uncertified = 0
    for problem in _problems():
        s = backend.solve(problem)
        if not s.found or np.any(problem.lower > problem.upper):
            continue
        moved = np.clip(s.dq + 1e-3 * rng.normal(size=s.dq.shape), problem.lower, problem.upper)
        padded = _with_empty_level(problem)
        for x in (s.dq, moved):
            code, info = _certify(problem.levels, problem, x)
            code_full, info_full = _certify(padded, problem, x)
            assert code == code_full
            first = info[1] if info[1] < 1 else info[1] + 1  # level k >= 1 is k + 1 padded
            assert info_full[1] == first
            assert np.array_equal(info[2:4], info_full[2:4])
            assert info_full[4] == 0.0  # the empty level's bound
            assert np.array_equal(info[4:], info_full[6:])
            certified += code == 0
            uncertified += code == 1
        first = problem.levels[0]
        reused += not first.identity and bool(np.any(first.J != 0.0))
    # the shortcut was there to take, and both decisions were made
    assert reused >= 100 and certified >= 50 and uncertified >= 50
