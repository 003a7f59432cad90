"""The constrained LM step: the C closed form (`_lm.lm_closed`) and daqp's QP (`lm_step`).

Each is checked against an independent computation: the KKT system of the equality-
constrained least squares solved as one dense block system by numpy, and daqp's QP solve of
the same step with the box active.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from taskctl.control.solvers._lm import damp_closed, lm_closed
from taskctl.control.solvers.assemble import _bounded_prior, damp_levels, lm_step
from taskctl.control.solvers.problem import LevelProblem, StackProblem

FloatArray = NDArray[np.float64]


def _kkt(
    J: FloatArray, v: FloatArray, lam: float, p: FloatArray, A: FloatArray, b: FloatArray
) -> FloatArray:
    """The minimiser of ‖J x − v‖² + λ‖x − p‖² s.t. A x = b (block KKT system)."""
    n, k = J.shape[1], A.shape[0]
    K = np.zeros((n + k, n + k))
    K[:n, :n] = J.T @ J + lam * np.eye(n)
    K[:n, n:] = A.T
    K[n:, :n] = A
    rhs = np.concatenate([J.T @ v + lam * p, b])
    x: FloatArray = np.linalg.solve(K, rhs)[:n]
    return x


def _problem(n: int, lower: FloatArray, upper: FloatArray) -> StackProblem:
    return StackProblem((LevelProblem(np.eye(n), np.zeros(n), True),), lower, upper)


@pytest.mark.parametrize("seed", range(20))
def test_closed_form_is_the_kkt_solution_inside_a_wide_box(seed: int) -> None:
    """With no bound active, lm_closed returns True and the KKT block system's solution."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 12))
    m, k = int(rng.integers(1, n)), int(rng.integers(0, n - 1))
    J, v = rng.normal(size=(m, n)), rng.normal(size=m)
    A = rng.normal(size=(k, n))
    b = A @ rng.normal(size=n)  # consistent held rows
    p = 1e-3 * rng.normal(size=n)  # small: the prior bound does not scale it
    p = _bounded_prior(LevelProblem(J, v), p)
    lam = float(10.0 ** rng.uniform(-4, 0))
    out = np.full(n, np.nan)
    wide = np.full(n, 1e6)
    assert lm_closed(J, v, lam, p, A, b, -wide, wide, None, None, None, out)
    expected = _kkt(J, v, lam, p, A, b)
    assert np.allclose(out, expected, rtol=1e-9, atol=1e-11 * np.abs(expected).max())


def test_prior_is_bounded_as_assemble_bounds_it() -> None:
    """A prior whose task velocity exceeds ‖v‖ is scaled exactly as `_bounded_prior` scales it."""
    rng = np.random.default_rng(7)
    J, v = rng.normal(size=(3, 7)), 0.01 * rng.normal(size=3)
    p = rng.normal(size=7)  # ‖J p‖ ≫ ‖v‖
    A, b = np.zeros((0, 7)), np.zeros(0)
    wide = np.full(7, 1e6)
    raw, scaled = np.empty(7), np.empty(7)
    assert lm_closed(J, v, 0.1, p, A, b, -wide, wide, None, None, None, raw)
    bounded = _bounded_prior(LevelProblem(J, v), p)
    assert np.linalg.norm(J @ bounded) == pytest.approx(np.linalg.norm(v))
    assert lm_closed(J, v, 0.1, bounded, A, b, -wide, wide, None, None, None, scaled)
    assert np.allclose(raw, scaled, rtol=1e-12, atol=1e-15)
    assert np.allclose(raw, _kkt(J, v, 0.1, bounded, A, b), rtol=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_active_box_gives_daqps_constrained_step(seed: int) -> None:
    """With bounds active the C active set returns daqp's constrained step (or declines)."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(3, 10))
    J, v = rng.normal(size=(3, n)), 5.0 * rng.normal(size=3)
    k = int(rng.integers(0, 2))
    A = rng.normal(size=(k, n))
    b = A @ (0.01 * rng.normal(size=n))  # feasible inside the box below
    lam = 1e-3
    free = _kkt(J, v, lam, np.zeros(n), A, b)
    upper = np.full(n, 0.3 * np.abs(free).max())
    out = np.full(n, np.nan)
    held = ((A, b),) if k else ()
    step = lm_step(J, v, lam, _problem(n, -upper, upper), held)
    assert step is not None
    assert lm_closed(J, v, lam, None, A, b, -upper, upper, None, None, None, out)
    assert np.all(np.abs(out) <= upper)
    assert np.any(np.abs(out) == upper)  # the box is active
    assert np.allclose(out, step, rtol=1e-6, atol=1e-7 * upper[0])


def test_an_active_row_declines() -> None:
    """Rows are checked, not solved for: a row the step would violate leaves it to daqp."""
    rng = np.random.default_rng(3)
    J, v = rng.normal(size=(3, 6)), 5.0 * rng.normal(size=3)
    A, b = np.zeros((0, 6)), np.zeros(0)
    free = _kkt(J, v, 1e-3, np.zeros(6), A, b)
    i = int(np.argmax(np.abs(free)))
    C = np.zeros((1, 6))
    C[0, i] = 1.0
    c = np.array([0.5 * abs(free[i])])
    wide = np.full(6, 1e6)
    out = np.empty(6)
    assert not lm_closed(J, v, 1e-3, None, A, b, -wide, wide, C, -c, c, out)
    assert lm_closed(J, v, 1e-3, None, A, b, -wide, wide, C, -4 * c, 4 * c, out)
    assert np.allclose(out, free, rtol=1e-9)


def test_empty_or_nan_box_declines() -> None:
    """An empty or nan box is not the closed form's to answer (daqp reports infeasible)."""
    J, v = np.eye(3), np.ones(3)
    A, b = np.zeros((0, 3)), np.zeros(0)
    out = np.empty(3)
    lo, hi = np.array([0.5, -1.0, -1.0]), np.array([0.4, 1.0, 1.0])
    assert not lm_closed(J, v, 1e-3, None, A, b, lo, hi, None, None, None, out)
    hi[0] = np.nan
    assert not lm_closed(J, v, 1e-3, None, A, b, -np.ones(3), hi, None, None, None, out)


def test_dependent_held_rows_decline() -> None:
    """Held rows that are linearly dependent (S singular) are left to daqp."""
    rng = np.random.default_rng(4)
    J, v = rng.normal(size=(3, 7)), rng.normal(size=3)
    row = rng.normal(size=7)
    A = np.vstack([row, 2.0 * row])
    b = np.array([1.0, 2.0])
    wide = np.full(7, 1e6)
    assert not lm_closed(J, v, 1e-2, None, A, b, -wide, wide, None, None, None, np.empty(7))


def test_closed_form_agrees_with_daqp_on_random_damped_stacks() -> None:
    """damp_levels (closed form where it settles the step) = daqp's lm_step, level by level."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        n = 7
        J1, J2 = rng.normal(size=(3, n)), rng.normal(size=(3, n))
        v1, v2 = rng.normal(size=3), rng.normal(size=3)
        posture = LevelProblem(0.3 * np.eye(n), 0.3 * 0.1 * rng.normal(size=n), True)
        box = np.full(n, float(rng.choice([0.5, 100.0])))
        problem = StackProblem((LevelProblem(J1, v1), LevelProblem(J2, v2), posture), -box, box)
        lams = (float(10 ** rng.uniform(-4, -1)), float(10 ** rng.uniform(-4, -1)), 0.0)
        damped, exact = damp_levels(problem, lams)
        prior = posture.v / posture.J[0, 0]
        s1 = lm_step(J1, v1, lams[0], problem, (), _bounded_prior(problem.levels[0], prior))
        assert s1 is not None and exact[0]
        assert np.allclose(damped.levels[0].v, J1 @ s1, rtol=1e-6, atol=1e-8)
        s2 = lm_step(
            J2,
            v2,
            lams[1],
            problem,
            ((J1, damped.levels[0].v),),
            _bounded_prior(problem.levels[1], prior),
        )
        assert s2 is not None and exact[1]
        assert np.allclose(damped.levels[1].v, J2 @ s2, rtol=1e-6, atol=1e-8)


def test_bad_arguments_raise() -> None:
    """Wrong dtypes, shapes and argument counts raise clear errors, never a crash."""
    J, v, w = np.eye(3), np.zeros(3), np.ones(3)
    A, b = np.zeros((0, 3)), np.zeros(0)
    with pytest.raises(TypeError):
        lm_closed(J, v, 1.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="float64"):
        lm_closed(J.astype(np.float32), v, 1.0, None, A, b, -w, w, None, None, None, np.empty(3))
    with pytest.raises(ValueError, match="shapes"):
        lm_closed(J, v, 1.0, None, A, b, -w, w, None, None, None, np.empty(4))
    with pytest.raises(ValueError, match="C"):
        lm_closed(J, v, 1.0, None, A, b, -w, w, np.eye(3), None, None, np.empty(3))


def test_an_active_hard_row_hands_the_rest_to_daqp() -> None:
    """damp_closed stops at the first level a hard row cuts; damp_levels finishes on daqp."""
    rng = np.random.default_rng(21)
    n = 7
    J1, J2 = rng.normal(size=(3, n)), rng.normal(size=(3, n))
    v1, v2 = rng.normal(size=3), 20.0 * rng.normal(size=3)
    posture = LevelProblem(np.eye(n), np.zeros(n), True)
    wide = np.full(n, 1e6)
    levels = (LevelProblem(J1, v1), LevelProblem(J2, v2), posture)
    lams = (1e-3, 1e-3, 0.0)
    free = StackProblem(levels, -wide, wide)
    step1 = _kkt(J1, v1, 1e-3, np.zeros(n), np.zeros((0, n)), np.zeros(0))
    step2 = _kkt(J2, v2, 1e-3, np.zeros(n), J1, J1 @ step1)
    # a row that level 1's step meets and level 2's violates
    d = step2 - step1
    C = d.reshape(1, n)
    bound = float(d @ step1) + 0.1 * float(d @ d)
    cut = free._replace(C=C, c_lower=np.array([-1e9]), c_upper=np.array([bound]))
    vout = np.empty(3 + 3 + n)
    assert damp_closed(levels, lams, -wide, wide, None, None, None, vout) == 3
    assert damp_closed(levels, lams, -wide, wide, C, cut.c_lower, cut.c_upper, vout) == 1
    damped, exact = damp_levels(cut, lams)
    assert exact == (True, True, False)
    s2 = lm_step(J2, v2, 1e-3, cut, ((J1, damped.levels[0].v),))
    assert s2 is not None and float(d @ s2) <= bound + 1e-9
    assert np.allclose(damped.levels[1].v, J2 @ s2, rtol=1e-6, atol=1e-8)
    assert np.allclose(damped.levels[0].v, J1 @ step1, rtol=1e-9)


def test_damp_closed_rejects_bad_arguments() -> None:
    """Wrong level tuples, λ counts and buffers raise, never crash."""
    wide = np.full(3, 1e6)
    lv = LevelProblem(np.eye(3), np.ones(3))
    with pytest.raises(ValueError, match="one λ per level"):
        damp_closed((lv,), (), -wide, wide, None, None, None, np.empty(3))
    with pytest.raises(TypeError, match="LevelProblem"):
        damp_closed(([np.eye(3)],), (1.0,), -wide, wide, None, None, None, np.empty(3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="vout too short"):
        damp_closed((lv,), (1.0,), -wide, wide, None, None, None, np.empty(2))
    with pytest.raises(ValueError, match=r"J \(m, n\)"):
        damp_closed(
            (LevelProblem(np.eye(4), np.ones(4)),),
            (1.0,),
            -wide,
            wide,
            None,
            None,
            None,
            np.empty(4),
        )
