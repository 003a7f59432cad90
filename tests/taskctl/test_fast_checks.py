"""The C helpers of the solver seam (taskctl.control.solvers._fast) against numpy references.

Each is compared with an independent numpy computation on random, strided, empty and
non-finite inputs: all_finite with np.isfinite, ordered with elementwise <=, residual with
np.linalg.norm, violation with rows_violation_reference, equalize_rows with the Python
equalize_rows (and with its defining properties: T orthogonal, equal row norms).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taskctl.control.solvers import _fast
from taskctl.control.solvers.daqp_backend import equalize_rows
from taskctl.control.solvers.problem import (
    LevelProblem,
    StackProblem,
    precheck,
    rows_violation,
    rows_violation_reference,
)

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def _poison(rng: np.random.Generator, a: np.ndarray) -> np.ndarray:
    """A copy of a with, at random, one entry made nan, +inf or -inf."""
    out = a.copy()
    if out.size and rng.random() < 0.5:
        out.flat[rng.integers(out.size)] = rng.choice([math.nan, math.inf, -math.inf])
    return out


@settings(max_examples=200, deadline=None)
@given(SEEDS)
def test_all_finite_matches_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    arrays = [
        _poison(rng, rng.normal(size=tuple(rng.integers(0, 5, size=rng.integers(1, 3)))))
        for _ in range(rng.integers(1, 4))
    ]
    strided = [a[::2] if a.ndim == 1 else a[:, ::2] for a in arrays]
    for group in (arrays, strided):
        expected = all(bool(np.isfinite(a).all()) for a in group)
        assert _fast.all_finite(*group, None) is expected


@settings(max_examples=200, deadline=None)
@given(SEEDS)
def test_ordered_matches_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(rng.integers(1, 4)):
        n = int(rng.integers(0, 6))
        lo = rng.normal(size=n)
        hi = lo + rng.uniform(-0.2, 1.0, size=n)
        if n and rng.random() < 0.3:
            (lo if rng.random() < 0.5 else hi)[rng.integers(n)] = math.nan
        if n and rng.random() < 0.3:
            lo[rng.integers(n)] = -math.inf
        pairs += [lo, hi]
    expected = all(
        not (np.isnan(lo).any() or np.isnan(hi).any()) and bool(np.all(lo <= hi))
        for lo, hi in zip(pairs[::2], pairs[1::2], strict=True)
    )
    assert _fast.ordered(*pairs, None, None) is expected


@settings(max_examples=200, deadline=None)
@given(SEEDS)
def test_residual_is_the_norm(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(0, 7)), int(rng.integers(1, 9))
    J = rng.normal(size=(m, 2 * n))[:, ::2]  # strided columns
    v, x = rng.normal(size=m), rng.normal(size=n)
    expected = float(np.linalg.norm(J @ x - v))
    assert _fast.residual(J, v, x) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def _problem(rng: np.random.Generator, n: int, p: int) -> StackProblem:
    lower = rng.normal(size=n) - 0.5
    upper = lower + rng.uniform(0.0, 2.0, size=n)
    lower[rng.random(n) < 0.2] = -math.inf
    upper[rng.random(n) < 0.2] = math.inf
    level = LevelProblem(J=rng.normal(size=(2, n)), v=rng.normal(size=2))
    if not p:
        return StackProblem((level,), lower, upper)
    C = rng.normal(size=(p, n)) * 10.0 ** rng.uniform(-3, 3)
    c_lower = rng.normal(size=p) * 10.0 ** rng.uniform(-3, 3)
    c_upper = c_lower + rng.uniform(0.0, 2.0, size=p)
    c_lower[rng.random(p) < 0.2] = -math.inf
    return StackProblem((level,), lower, upper, C, c_lower, c_upper)


@settings(max_examples=300, deadline=None)
@given(SEEDS)
def test_violation_matches_the_numpy_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, p = int(rng.integers(1, 9)), int(rng.integers(0, 5))
    problem = _problem(rng, n, p)
    x = rng.normal(size=n) * 2.0
    expected = rows_violation_reference(problem, x)
    assert rows_violation(problem, x) == pytest.approx(expected, rel=1e-12, abs=1e-15)
    inside = np.clip(np.zeros(n), problem.lower, problem.upper)
    if p == 0:
        assert rows_violation(problem, inside) == 0.0
    x[0] = math.nan
    assert rows_violation(problem, x) == math.inf


def test_precheck_fast_path_agrees_with_the_detailed_checks() -> None:
    """A clean problem passes; each fault is still named by the detailed checks."""
    rng = np.random.default_rng(3)
    problem = _problem(rng, 5, 3)
    assert precheck(problem) is None
    bad_j = StackProblem(
        (LevelProblem(J=np.full((2, 5), math.nan), v=np.zeros(2)),), problem.lower, problem.upper
    )
    verdict = precheck(bad_j)
    assert verdict is not None and "level 1" in verdict[1]
    empty = StackProblem(problem.levels, problem.upper + 1.0, problem.upper)
    verdict = precheck(empty)
    assert verdict is not None and "empty box" in verdict[1]
    assert problem.c_lower is not None and problem.c_upper is not None
    crossed = StackProblem(
        problem.levels,
        problem.lower,
        problem.upper,
        problem.C,
        problem.c_upper + 1.0,
        problem.c_upper,
    )
    verdict = precheck(crossed)
    assert verdict is not None and "hard row" in verdict[1]


@settings(max_examples=300, deadline=None)
@given(SEEDS)
def test_equalize_rows_matches_python_and_its_definition(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(1, 8)), int(rng.integers(1, 10))
    J = rng.normal(size=(m, n)) * 10.0 ** rng.uniform(-3, 3, size=(m, 1))
    v = rng.normal(size=m)
    TJ, Tv = np.empty((m, n)), np.empty(m)
    _fast.equalize_rows(J, v, TJ, Tv)
    ref_J, ref_v = equalize_rows(J, v)
    scale = float(np.max(np.abs(J))) + 1.0
    np.testing.assert_allclose(TJ, ref_J, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(Tv, ref_v, rtol=1e-9, atol=1e-9)
    # T = TJ J⁺ is orthogonal (same least squares), and the rows have one norm when m <= n
    T = np.linalg.lstsq(J.T, TJ.T, rcond=None)[0].T
    if np.linalg.matrix_rank(J) == m:
        np.testing.assert_allclose(T @ T.T, np.eye(m), atol=1e-6)
        np.testing.assert_allclose(T @ v, Tv, rtol=1e-6, atol=1e-9)
    norms = np.sum(TJ * TJ, axis=1)
    np.testing.assert_allclose(norms, np.full(m, norms.mean()), rtol=1e-8)


def test_equalize_rows_writes_into_views_of_a_larger_matrix() -> None:
    """The daqp backend writes T J straight into rows of its constraint matrix."""
    rng = np.random.default_rng(5)
    J, v = rng.normal(size=(3, 4)) * [[1.0], [10.0], [0.1]], rng.normal(size=3)
    A, b = np.zeros((7, 4)), np.zeros(9)
    _fast.equalize_rows(J, v, A[2:5], b[4:7])
    ref_J, ref_v = equalize_rows(J, v)
    np.testing.assert_allclose(A[2:5], ref_J, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(b[4:7], ref_v, rtol=1e-10, atol=1e-12)
    assert not A[:2].any() and not A[5:].any() and not b[:4].any() and not b[7:].any()


def test_bad_arguments_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="float64"):
        _fast.all_finite(np.zeros(3, dtype=np.int64))
    with pytest.raises(TypeError, match="pairs"):
        _fast.ordered(np.zeros(2))
    with pytest.raises(ValueError, match="residual"):
        _fast.residual(np.zeros((2, 3)), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="shapes"):
        _fast.equalize_rows(np.zeros((2, 3)), np.zeros(2), np.zeros((3, 3)), np.zeros(2))
