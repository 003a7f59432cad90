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
    J: FloatArray,
    v: FloatArray,
    lam: float,
    p: FloatArray,
    A: FloatArray,
    b: FloatArray,
    Q: FloatArray | None = None,
    x0: FloatArray | None = None,
) -> FloatArray:
    """The minimiser of ‖J x − v‖² + λ‖x − p‖² + (x − x0)ᵀQ(x − x0) s.t. A x = b (KKT)."""
    n, k = J.shape[1], A.shape[0]
    K = np.zeros((n + k, n + k))
    K[:n, :n] = J.T @ J + lam * np.eye(n)
    K[:n, n:] = A.T
    K[n:, :n] = A
    rhs = np.concatenate([J.T @ v + lam * p, b])
    if Q is not None and x0 is not None:
        K[:n, :n] += Q
        rhs[:n] += Q @ x0
    x: FloatArray = np.linalg.solve(K, rhs)[:n]
    return x


def _soft_hold(J: FloatArray, total: float) -> FloatArray:
    """The hold damp_levels must use, written out: w (JᵀJ)², w = min(1/Λ², 1e6/tr(JᵀJ))."""
    G = J.T @ J
    return np.asarray(G @ G * min(1.0 / total**2, 1e6 / np.trace(G)))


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
    assert lm_closed(J, v, lam, p, A, b, None, None, -wide, wide, None, None, None, out)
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
    assert lm_closed(J, v, 0.1, p, A, b, None, None, -wide, wide, None, None, None, raw)
    bounded = _bounded_prior(LevelProblem(J, v), p)
    assert np.linalg.norm(J @ bounded) == pytest.approx(np.linalg.norm(v))
    assert lm_closed(J, v, 0.1, bounded, A, b, None, None, -wide, wide, None, None, None, scaled)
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
    assert lm_closed(J, v, lam, None, A, b, None, None, -upper, upper, None, None, None, out)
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
    assert not lm_closed(J, v, 1e-3, None, A, b, None, None, -wide, wide, C, -c, c, out)
    assert lm_closed(J, v, 1e-3, None, A, b, None, None, -wide, wide, C, -4 * c, 4 * c, out)
    assert np.allclose(out, free, rtol=1e-9)


def test_empty_or_nan_box_declines() -> None:
    """An empty or nan box is not the closed form's to answer (daqp reports infeasible)."""
    J, v = np.eye(3), np.ones(3)
    A, b = np.zeros((0, 3)), np.zeros(0)
    out = np.empty(3)
    lo, hi = np.array([0.5, -1.0, -1.0]), np.array([0.4, 1.0, 1.0])
    assert not lm_closed(J, v, 1e-3, None, A, b, None, None, lo, hi, None, None, None, out)
    hi[0] = np.nan
    assert not lm_closed(
        J, v, 1e-3, None, A, b, None, None, -np.ones(3), hi, None, None, None, out
    )


def test_dependent_held_rows_decline() -> None:
    """Held rows that are linearly dependent (S singular) are left to daqp."""
    rng = np.random.default_rng(4)
    J, v = rng.normal(size=(3, 7)), rng.normal(size=3)
    row = rng.normal(size=7)
    A = np.vstack([row, 2.0 * row])
    b = np.array([1.0, 2.0])
    wide = np.full(7, 1e6)
    assert not lm_closed(
        J, v, 1e-2, None, A, b, None, None, -wide, wide, None, None, None, np.empty(7)
    )


@pytest.mark.parametrize("seed", range(10))
def test_soft_hold_is_the_kkt_solution(seed: int) -> None:
    """With a hold (Q, x0) lm_closed returns the KKT solution of the held objective."""
    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(3, 10))
    J, v = rng.normal(size=(3, n)), rng.normal(size=3)
    J1 = rng.normal(size=(2, n))
    Q, x0 = _soft_hold(J1, 0.05), rng.normal(size=n)
    A, b = np.zeros((0, n)), np.zeros(0)
    wide = np.full(n, 1e6)
    out = np.empty(n)
    assert lm_closed(J, v, 0.01, None, A, b, Q, x0, -wide, wide, None, None, None, out)
    expected = _kkt(J, v, 0.01, np.zeros(n), A, b, Q, x0)
    # H's condition number is up to ~1e6 here (Q ~ σ⁴/Λ² against λ = 0.01): both solves
    # carry ~1e-10 relative error, so 1e-7 is agreement, not tolerance of a wrong answer
    assert np.allclose(out, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())


def test_soft_hold_keeps_the_strong_directions_and_releases_the_weak_one() -> None:
    """Level 1 (σ = 1, 1, 1e-3; Λ = 1e-2) is kept where σ² >> Λ, given up where σ² << Λ.

    Level 2 asks for motion along level 1's weak joint direction and its strong ones: the held
    step changes level 1's task velocity along its strong directions by less than 1% of what
    an unheld step would, and moves along the weak direction almost as freely as unheld.
    """
    rng = np.random.default_rng(5)
    n = 7
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    J1 = U @ np.diag([1.0, 1.0, 1e-3]) @ V[:, :3].T
    J2 = rng.normal(size=(3, n))
    v2 = J2 @ (V[:, 0] + V[:, 2])  # along a strong and the weak direction of J1
    A, b, wide = np.zeros((0, n)), np.zeros(0), np.full(n, 1e6)
    x0 = np.zeros(n)  # level 1's step: at rest
    held, free = np.empty(n), np.empty(n)
    Q = _soft_hold(J1, 1e-2)
    assert lm_closed(J2, v2, 2e-2, None, A, b, Q, x0, -wide, wide, None, None, None, held)
    assert lm_closed(J2, v2, 2e-2, None, A, b, None, None, -wide, wide, None, None, None, free)
    strong = U[:, :2].T  # the task directions of σ = 1
    assert np.linalg.norm(strong @ J1 @ held) <= 0.01 * np.linalg.norm(strong @ J1 @ free)
    assert abs(V[:, 2] @ held) >= 0.5 * abs(V[:, 2] @ free) > 0.1


def test_closed_form_agrees_with_daqp_on_random_damped_stacks() -> None:
    """damp_levels = daqp's lm_step level by level: Λ accumulates, level 1 held softly.

    Both damped levels' targets are J q̇₂ of the second step, q̇₂ = argmin ‖J₂q̇ − v₂‖² +
    (λ₁ + λ₂)‖q̇ − p‖² + ‖J₁ᵀJ₁(q̇ − q̇₁)‖²/λ₁², q̇₁ the first level's step (p: the posture's).
    """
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
        assert s1 is not None
        hold = (_soft_hold(J1, lams[0]), s1)
        bounded = _bounded_prior(problem.levels[1], prior)
        s2 = lm_step(J2, v2, lams[0] + lams[1], problem, (), bounded, hold)
        assert s2 is not None and exact == (True, True, False)
        for level, J in zip(damped.levels[:2], (J1, J2), strict=True):
            assert np.allclose(level.v, J @ s2, rtol=1e-5, atol=1e-7)
        assert damped.levels[2] is posture


def test_bad_arguments_raise() -> None:
    """Wrong dtypes, shapes and argument counts raise clear errors, never a crash."""
    J, v, w = np.eye(3), np.zeros(3), np.ones(3)
    A, b = np.zeros((0, 3)), np.zeros(0)
    with pytest.raises(TypeError):
        lm_closed(J, v, 1.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="float64"):
        lm_closed(
            J.astype(np.float32),
            v,
            1.0,
            None,
            A,
            b,
            None,
            None,
            -w,
            w,
            None,
            None,
            None,
            np.empty(3),
        )
    with pytest.raises(ValueError, match="shapes"):
        lm_closed(J, v, 1.0, None, A, b, None, None, -w, w, None, None, None, np.empty(4))
    with pytest.raises(ValueError, match="C"):
        lm_closed(J, v, 1.0, None, A, b, None, None, -w, w, np.eye(3), None, None, np.empty(3))


def test_an_active_hard_row_hands_the_stack_to_daqp() -> None:
    """damp_closed declines a stack whose second step a hard row cuts; daqp then does it."""
    rng = np.random.default_rng(21)
    n = 7
    J1, J2 = rng.normal(size=(3, n)), rng.normal(size=(3, n))
    v1, v2 = rng.normal(size=3), 20.0 * rng.normal(size=3)
    posture = LevelProblem(np.eye(n), np.zeros(n), True)
    wide = np.full(n, 1e6)
    levels = (LevelProblem(J1, v1), LevelProblem(J2, v2), posture)
    lams = (1e-3, 1e-3, 0.0)
    free = StackProblem(levels, -wide, wide)
    none = np.zeros((0, n)), np.zeros(0)
    step1 = _kkt(J1, v1, 1e-3, np.zeros(n), *none)
    hold = _soft_hold(J1, 1e-3)
    step2 = _kkt(J2, v2, 2e-3, np.zeros(n), *none, hold, step1)
    # a row that level 1's step meets and level 2's violates
    d = step2 - step1
    C = d.reshape(1, n)
    bound = float(d @ step1) + 0.1 * float(d @ d)
    cut = free._replace(C=C, c_lower=np.array([-1e9]), c_upper=np.array([bound]))
    vout = np.empty(3 + 3 + n)
    assert damp_closed(levels, lams, 1.0, 1e6, -wide, wide, None, None, None, vout)
    assert np.allclose(vout[:6], np.concatenate([J1 @ step2, J2 @ step2]), rtol=1e-8)
    assert np.array_equal(vout[6:], posture.v)
    assert not damp_closed(levels, lams, 1.0, 1e6, -wide, wide, C, cut.c_lower, cut.c_upper, vout)
    damped, exact = damp_levels(cut, lams)
    assert exact == (True, True, False)
    s2 = lm_step(J2, v2, 2e-3, cut, (), None, (hold, step1))
    assert s2 is not None and float(d @ s2) <= bound + 1e-9
    assert np.allclose(damped.levels[1].v, J2 @ s2, rtol=1e-6, atol=1e-8)
    assert np.allclose(damped.levels[0].v, J1 @ s2, rtol=1e-6, atol=1e-8)


def test_damp_closed_rejects_bad_arguments() -> None:
    """Wrong level tuples, λ counts and buffers raise, never crash."""
    wide = np.full(3, 1e6)
    lv = LevelProblem(np.eye(3), np.ones(3))
    with pytest.raises(ValueError, match="one λ per level"):
        damp_closed((lv,), (), 1.0, 1e6, -wide, wide, None, None, None, np.empty(3))
    with pytest.raises(TypeError, match="LevelProblem"):
        damp_closed(([np.eye(3)],), (1.0,), 1.0, 1e6, -wide, wide, None, None, None, np.empty(3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="release"):
        damp_closed((lv,), (1.0,), 0.0, 1e6, -wide, wide, None, None, None, np.empty(3))
    with pytest.raises(ValueError, match="vout too short"):
        damp_closed((lv,), (1.0,), 1.0, 1e6, -wide, wide, None, None, None, np.empty(2))
    with pytest.raises(ValueError, match=r"J \(m, n\)"):
        damp_closed(
            (LevelProblem(np.eye(4), np.ones(4)),),
            (1.0,),
            1.0,
            1e6,
            -wide,
            wide,
            None,
            None,
            None,
            np.empty(4),
        )
