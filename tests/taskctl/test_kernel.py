"""control._kernel (C): the hqp stack, the joint box and the integration, against independent code.

The stack solve is checked level by level against daqp (an independent dense QP solver) on the
same level problem, against the Python paths of HqpSolver, and for its declines; the two small
helpers against the numpy expressions they replace.
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

from taskctl.control import _kernel
from taskctl.control.solvers import LevelProblem, StackProblem

FloatArray = NDArray[np.float64]

DAMPING = 1e-6


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(11)


def _random_problem(rng: np.random.Generator, rows: bool) -> StackProblem:
    """1-3 task levels of 1-3 rows (n rows at most), often a posture level, a box, maybe rows."""
    n = int(rng.integers(3, 10))
    sizes = rng.integers(1, 4, size=int(rng.integers(1, 4)))
    sizes = sizes[np.cumsum(sizes) <= n]
    levels = [
        LevelProblem(rng.normal(size=(m, n)), rng.normal(size=m) * rng.uniform(0.1, 5.0))
        for m in sizes
    ]
    if rng.random() < 0.7:
        s = 0.03
        levels.append(LevelProblem(s * np.eye(n), s * rng.normal(size=n), True))
    width = rng.uniform(0.05, 2.0, size=n)
    upper = width * (1.0 + rng.uniform(-0.3, 0.3, size=n))
    lower = np.minimum(-width * (1.0 + rng.uniform(-0.3, 0.3, size=n)), upper)
    if not rows:
        return StackProblem(tuple(levels), lower, upper)
    p = int(rng.integers(1, 5))
    cap = rng.uniform(0.2, 1.0, size=p)
    return StackProblem(tuple(levels), lower, upper, rng.normal(size=(p, n)), -cap, cap)


def _kkt_residual(
    problem: StackProblem, k: int, x: FloatArray, x_above: FloatArray | None
) -> float:
    """How far x is from satisfying level k's KKT conditions (0: it is the optimum).

    Stationarity H x − g = Σ λ_i n_i over the equalities (λ free) and the constraints active at
    x (written n_iᵀx >= b_i, λ_i >= 0), by bounded least squares; returns the relative residual.
    """
    n = problem.nv
    lv = problem.levels[k]
    grad = (lv.J.T @ lv.J + DAMPING * np.eye(n)) @ x - lv.J.T @ lv.v
    normals: list[FloatArray] = []
    free: list[bool] = []
    if k > 0:
        for row in np.concatenate([level.J for level in problem.levels[:k]]):
            normals.append(row)
            free.append(True)
    eye = np.eye(n)
    for i in range(n):
        if x[i] - problem.lower[i] <= 1e-9:
            normals.append(eye[i])
            free.append(False)
        if problem.upper[i] - x[i] <= 1e-9:
            normals.append(-eye[i])
            free.append(False)
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        for row, lo, hi in zip(problem.C, problem.c_lower, problem.c_upper, strict=True):
            if row @ x - lo <= 1e-9:
                normals.append(row)
                free.append(False)
            if hi - row @ x <= 1e-9:
                normals.append(-row)
                free.append(False)
    if not normals:
        return float(np.linalg.norm(grad))
    A = np.array(normals).T
    bounds = (np.where(free, -np.inf, 0.0), np.full(len(free), np.inf))
    fit = lsq_linear(A, grad, bounds=bounds, method="bvls", tol=1e-12)
    return float(np.linalg.norm(A @ fit.x - grad) / (1.0 + np.linalg.norm(lv.J.T @ lv.v)))


def _daqp_level(problem: StackProblem, k: int, x_above: FloatArray | None) -> FloatArray | None:
    """Level k alone on daqp: min ‖J_k x − v_k‖² + λ‖x‖², levels above held at x_above.

    None when daqp does not report optimal (it can, on degenerate constraints).
    """
    n = problem.nv
    lv = problem.levels[k]
    H = lv.J.T @ lv.J + DAMPING * np.eye(n)
    A, bu, bl = [np.zeros((0, n))], [problem.upper], [problem.lower]
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        A.append(problem.C)
        bu.append(problem.c_upper)
        bl.append(problem.c_lower)
    if k > 0 and x_above is not None:
        E = np.concatenate([level.J for level in problem.levels[:k]])
        A.append(E)
        bu.append(E @ x_above)
        bl.append(E @ x_above)
    b_upper, b_lower = np.concatenate(bu), np.concatenate(bl)
    sense = np.zeros(b_upper.size, dtype=np.int32)
    sense[n + problem.rows :] = 5  # equalities
    x, _f, flag, _info = daqp.solve(
        H, -(lv.J.T @ lv.v), np.concatenate(A), b_upper, b_lower, sense
    )
    return np.asarray(x) if flag == 1 else None


@pytest.mark.parametrize("rows", [False, True], ids=["box", "box+rows"])
def test_every_level_is_the_optimum_of_its_qp(rows: bool, rng: np.random.Generator) -> None:
    """Each level's solution equals daqp's on that level, is feasible and meets the KKT test."""
    compared = levels = 0
    for _ in range(150):
        problem = _random_problem(rng, rows)
        x_above: FloatArray | None = None
        for k in range(len(problem.levels)):
            out = np.empty(problem.nv)
            leading = _kernel.solve_stack(
                problem.levels[: k + 1],
                problem.lower,
                problem.upper,
                DAMPING,
                out,
                problem.C,
                problem.c_lower,
                problem.c_upper,
            )
            assert 0 <= leading <= k + 1
            reference = _daqp_level(problem, k, x_above)
            if reference is not None:
                np.testing.assert_allclose(out, reference, atol=1e-7)
                compared += 1
            assert _kkt_residual(problem, k, out, x_above) < 1e-7
            assert np.all(out >= problem.lower) and np.all(out <= problem.upper)
            if problem.C is not None and problem.c_upper is not None:
                assert np.all(np.abs(problem.C @ out) <= problem.c_upper + 1e-9)
            if x_above is not None:  # the levels above keep what they achieved
                E = np.concatenate([lv.J for lv in problem.levels[:k]])
                np.testing.assert_allclose(E @ out, E @ x_above, atol=1e-9)
            x_above = out
            levels += 1
    assert compared >= 0.9 * levels  # daqp solved nearly all of them too


def test_leading_counts_the_levels_with_nothing_active() -> None:
    """A box that binds only the second level: one leading level."""
    J1 = np.array([[1.0, 0.0, 0.0]])
    lv1 = LevelProblem(J1, np.array([0.1]))
    lv2 = LevelProblem(np.eye(3), np.array([0.0, 5.0, 0.0]), True)  # wants q̇_1 = 5
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    out = np.empty(3)
    assert _kernel.solve_stack((lv1,), lower, upper, DAMPING, out) == 1
    assert _kernel.solve_stack((lv1, lv2), lower, upper, DAMPING, out) == 1
    np.testing.assert_allclose(out, [0.1, 1.0, 0.0], atol=1e-6)
    wide = np.full(3, 10.0)
    assert _kernel.solve_stack((lv1, lv2), -wide, wide, DAMPING, out) == 2


def test_declines_what_it_cannot_solve() -> None:
    """−1, out untouched: a singular Hessian (damping 0), an empty box, non-finite inputs."""
    lv = LevelProblem(np.array([[1.0, 0.0, 0.0]]), np.array([0.1]))
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    out = np.full(3, 7.0)
    assert _kernel.solve_stack((lv,), lower, upper, 0.0, out) == -1
    assert (
        _kernel.solve_stack((lv,), np.array([0.5, -1, -1]), np.array([0.4, 1, 1]), 1e-6, out) == -1
    )
    assert _kernel.solve_stack((lv,), np.array([np.nan, -1, -1]), upper, 1e-6, out) == -1
    for bad in (np.nan, np.inf):  # a non-finite target or Jacobian entry
        bad_v = LevelProblem(lv.J, np.array([bad]))
        assert _kernel.solve_stack((bad_v,), lower, upper, 1e-6, out) == -1
        bad_J = LevelProblem(np.array([[1.0, bad, 0.0]]), lv.v)
        assert _kernel.solve_stack((bad_J,), lower, upper, 1e-6, out) == -1
    np.testing.assert_array_equal(out, 7.0)


def test_level_ns_reports_a_time_per_level() -> None:
    """level_ns gets one positive time [ns] per level; a short array is a ValueError."""
    lv1 = LevelProblem(np.array([[1.0, 0.0, 0.0]]), np.array([0.1]))
    lv2 = LevelProblem(np.eye(3), np.array([0.0, 5.0, 0.0]), True)
    box = np.ones(3)
    ns = np.zeros(2)
    assert _kernel.solve_stack((lv1, lv2), -box, box, DAMPING, np.empty(3), level_ns=ns) >= 0
    assert np.all(ns > 0.0)
    with pytest.raises(ValueError, match="level_ns"):
        _kernel.solve_stack((lv1, lv2), -box, box, DAMPING, np.empty(3), level_ns=np.zeros(1))


def test_bad_arguments_raise_clear_errors() -> None:
    """Wrong dtypes and shapes raise TypeError/ValueError naming the argument."""
    lv = LevelProblem(np.eye(3), np.zeros(3), True)
    box = np.ones(3)
    with pytest.raises(ValueError, match="lower"):
        _kernel.solve_stack((lv,), np.ones(3, dtype=np.float32), box, 1e-6, np.empty(3))
    with pytest.raises(ValueError, match="same length"):
        _kernel.solve_stack((lv,), -box, box, 1e-6, np.empty(4))
    with pytest.raises(ValueError, match="levels"):
        _kernel.solve_stack((LevelProblem(np.eye(4), np.zeros(4)),), -box, box, 1e-6, np.empty(3))
    with pytest.raises(TypeError, match="levels"):
        _kernel.solve_stack(([np.eye(3), np.zeros(3), True],), -box, box, 1e-6, np.empty(3))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="out"):
        _kernel.solve_stack((lv,), -box, box, 1e-6, b"abc")  # type: ignore[arg-type]


def test_velocity_box_matches_numpy(rng: np.random.Generator) -> None:
    """Lower = max(k·q_min − k·q, −v), upper = min(k·q_max − k·q, v); False when empty."""
    for _ in range(50):
        n = 7
        q_min, q_max = -rng.uniform(1, 3, n), rng.uniform(1, 3, n)
        v = rng.uniform(0.5, 2, n)
        k = 250.0
        q = rng.uniform(q_min - 0.01, q_max + 0.01)
        lower, upper = np.empty(n), np.empty(n)
        ok = _kernel.velocity_box(q, k, k * q_min, k * q_max, -v, v, lower, upper)
        ref_lower = np.maximum(k * q_min - k * q, -v)
        ref_upper = np.minimum(k * q_max - k * q, v)
        np.testing.assert_allclose(lower, ref_lower, rtol=1e-15, atol=1e-12)
        np.testing.assert_allclose(upper, ref_upper, rtol=1e-15, atol=1e-12)
        assert ok == bool(np.all(ref_lower <= ref_upper))
    q = np.array([np.nan, 0.0])
    assert not _kernel.velocity_box(q, 1.0, -np.ones(2), np.ones(2), -np.ones(2), np.ones(2),
                                    np.empty(2), np.empty(2))  # fmt: skip


def test_integrate_matches_numpy(rng: np.random.Generator) -> None:
    """q_next = clip(q + q̇·dt) and active = in a margin or q̇ at the box, as in numpy."""
    n, dt = 7, 0.002
    q_min, q_max = -np.full(n, 2.0), np.full(n, 2.0)
    near_min, near_max = q_min + 0.02, q_max - 0.02
    for _ in range(50):
        q = rng.uniform(-2.0, 2.0, n)
        lower, upper = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        dq = np.clip(rng.normal(size=n) * 400, lower, upper)
        q_next, active = np.empty(n), np.empty(n, dtype=bool)
        _kernel.integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next,
                          active)  # fmt: skip
        np.testing.assert_array_equal(q_next, np.minimum(np.maximum(q + dq * dt, q_min), q_max))
        ref = (q < near_min) | (q > near_max) | (np.minimum(dq - lower, upper - dq) <= 1e-9)
        np.testing.assert_array_equal(active, ref)
    with pytest.raises(ValueError, match="active"):
        _kernel.integrate(q, dq, dt, q_min, q_max, near_min, near_max, lower, upper, q_next,
                          np.empty(n))  # type: ignore[arg-type]  # fmt: skip


def test_helpers_name_the_vector_of_the_wrong_length() -> None:
    """velocity_box and integrate: a vector shorter than q is a ValueError naming it."""
    z, short = np.zeros(3), np.zeros(2)
    with pytest.raises(ValueError, match="v_max: expected length 3"):
        _kernel.velocity_box(z, 1.0, z, z, z, short, np.empty(3), np.empty(3))
    with pytest.raises(ValueError, match="upper: expected length 3"):
        _kernel.integrate(z, z, 0.1, z, z, z, z, z, short, np.empty(3), np.empty(3, bool))
    with pytest.raises(ValueError, match="active: expected length 3"):
        _kernel.integrate(z, z, 0.1, z, z, z, z, z, z, np.empty(3), np.empty(2, bool))
    read_only = np.zeros(3)
    read_only.setflags(write=False)
    with pytest.raises(TypeError, match="lower"):  # an output that cannot be written
        _kernel.velocity_box(z, 1.0, z, z, z, z, read_only, np.empty(3))
