"""daqp driven from C (`_daqp.Model`, taskctl/control/solvers/_daqp.c): the daqp backend's solver.

Checked against the daqp wheel's own binding (`daqp.Model`: the same algorithm, built and
called independently) on seeded random hierarchies and on warm-started sequences of them;
`solve_levels` (the levels filled in C) against `solve` (filled by Python); and the errors.
The backend against the other backends: test_solver_fuzz.py.
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest
from numpy.typing import NDArray

from taskctl.control.solvers._daqp import Model as CModel
from taskctl.control.solvers.daqp_backend import ITER_LIMIT, PRIMAL_TOL, DaqpBackend, _Model
from taskctl.control.solvers.problem import LevelProblem, StackProblem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intc]
AGREE = 1e-8
"""x agreement with the wheel [rad/s]: the two builds round differently (daqp's flags include
-fassociative-math), within daqp's primal tolerance (1e-9) times the level's conditioning;
measured worst 5.5e-9 over 2000 solves (|x| <= 2)."""


def _hierarchy(
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray]:
    """A random hierarchy: the box and hard rows, then 1-4 levels of equality task rows."""
    n = int(rng.integers(1, 13))
    hard = int(rng.integers(0, 3))
    sizes = [int(rng.integers(1, 7)) for _ in range(int(rng.integers(1, 5)))]
    rows = hard + sum(sizes)
    A = rng.normal(size=(rows, n))
    bu, bl = np.empty(n + rows), np.empty(n + rows)
    half = rng.uniform(0.2, 2.0, n)
    bu[:n], bl[:n] = half, -half
    bu[n : n + hard] = rng.uniform(0.1, 1.0, hard)
    bl[n : n + hard] = -1e30
    v = rng.normal(size=sum(sizes)) * rng.uniform(0.1, 3.0)
    bu[n + hard :] = bl[n + hard :] = v
    breaks = np.cumsum([n + hard, *sizes]).astype(np.intc)
    return A, bu, bl, np.zeros(n + rows, dtype=np.intc), breaks


def _wheel(A: FloatArray, bu: FloatArray, bl: FloatArray, breaks: IntArray) -> daqp.Model:
    """The daqp wheel's Model, set up with the backend's settings."""
    n = A.shape[1]
    model = daqp.Model()
    model.settings = {"primal_tol": PRIMAL_TOL, "iter_limit": ITER_LIMIT}
    sense = np.zeros(bu.size, dtype=np.intc)
    flag, _ = model.setup(np.eye(n), np.zeros(n), A, bu, bl, sense, breaks)
    assert flag >= 0
    return model


@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_the_daqp_wheel_warm_started(seed: int) -> None:
    """50 hierarchies, each re-solved 10 times after small changes: x and the flag agree."""
    rng = np.random.default_rng(seed)
    for _ in range(50):
        A, bu, bl, sense, breaks = _hierarchy(rng)
        n = A.shape[1]
        ours = CModel(A, bu, bl, sense, breaks, PRIMAL_TOL, ITER_LIMIT)
        wheel = _wheel(A, bu, bl, breaks)
        x = np.zeros(n)
        lam = np.zeros(bu.size)
        for step in range(10):
            if step:
                A += 0.05 * rng.normal(size=A.shape)
                tasks = slice(int(breaks[0]), None)  # the task rows' targets (bu = bl)
                bu[tasks] += 0.05 * rng.normal(size=bu[tasks].size)
                bl[tasks] = bu[tasks]
                assert wheel.update(A=A, bupper=bu, blower=bl) >= 0
            flag = ours.solve(x, lam)
            x_ref, _, flag_ref, info = wheel.solve()
            assert flag == flag_ref and flag > 0
            np.testing.assert_allclose(x, x_ref, rtol=0, atol=AGREE)
            np.testing.assert_allclose(lam, info["lam"], rtol=0, atol=1e-7)


def test_an_empty_box_fails_and_a_reset_recovers() -> None:
    """An empty box (lower > upper) fails; after a reset, a good box solves again."""
    rng = np.random.default_rng(7)
    A, bu, bl, sense, breaks = _hierarchy(rng)
    n = A.shape[1]
    ours = CModel(A, bu, bl, sense, breaks, PRIMAL_TOL, ITER_LIMIT)
    x = np.zeros(n)
    assert ours.solve(x) > 0
    good = x.copy()
    saved = bl[:n].copy()
    bl[0] = bu[0] + 1.0
    assert ours.solve(x) < 0
    ours.reset()
    bl[:n] = saved
    assert ours.solve(x) > 0
    np.testing.assert_allclose(x, good, rtol=0, atol=1e-9)


def _problem(rng: np.random.Generator, n: int, sizes: list[int]) -> StackProblem:
    """A StackProblem of equality levels over a finite box, the last one a posture (J = s·I)."""
    levels = [LevelProblem(rng.normal(size=(m, n)), rng.normal(size=m)) for m in sizes]
    levels.append(LevelProblem(0.3 * np.eye(n), rng.normal(size=n), identity=True))
    return StackProblem(tuple(levels), -np.full(n, 0.7), np.full(n, 0.8))


def test_solve_levels_fills_the_rows_as_solve_does() -> None:
    """C's fill of A, bu, bl (equalised rows) is Python's, to the bit; so is x."""
    rng = np.random.default_rng(3)
    for _ in range(30):
        n = int(rng.integers(2, 10))
        problem = _problem(rng, n, [3, 3])
        in_python = _Model(n, 0, tuple((lv.J.shape[0], 0) for lv in problem.levels))
        in_c = _Model(n, 0, tuple((lv.J.shape[0], 0) for lv in problem.levels))
        x, flag, _ = in_python.solve(problem)
        x_c, flag_c = in_c.solve_levels(problem)
        assert flag == flag_c and flag > 0
        assert np.array_equal(in_python.A, in_c.A)
        assert np.array_equal(in_python.bu, in_c.bu)
        assert np.array_equal(in_python.bl, in_c.bl)
        np.testing.assert_array_equal(x, x_c)


def test_the_backend_solves_a_bound_problem_refilled_in_place() -> None:
    """The fused tick refills its problem's arrays: each solve reads the new values."""
    rng = np.random.default_rng(5)
    problem = _problem(rng, 7, [3])
    fused, reference = DaqpBackend(certify=False), DaqpBackend(certify=False)
    for _ in range(20):
        for lv in problem.levels[:1]:
            lv.J[:] = rng.normal(size=lv.J.shape)
            lv.v[:] = rng.normal(size=lv.v.shape)
        x = fused.solve_levels(problem)
        assert x is not None
        copy = StackProblem(
            tuple(lv._replace(J=lv.J.copy(), v=lv.v.copy()) for lv in problem.levels),
            problem.lower.copy(),
            problem.upper.copy(),
        )
        np.testing.assert_allclose(x, reference.solve(copy).dq, rtol=0, atol=1e-9)


def test_bad_arguments_are_refused_with_a_message() -> None:
    A = np.zeros((2, 3))
    bu, bl = np.ones(5), -np.ones(5)
    sense, breaks = np.zeros(5, dtype=np.intc), np.array([3, 5], dtype=np.intc)
    with pytest.raises(ValueError, match="A: expected a C-contiguous float64"):
        CModel(np.zeros((3, 2)).T, bu, bl, sense, breaks, 1e-9, 100)
    with pytest.raises(ValueError, match="bu, bl and sense"):
        CModel(A, np.ones(4), bl, sense, breaks, 1e-9, 100)
    with pytest.raises(ValueError, match="sense: expected a 1-D int32"):
        CModel(A, bu, bl, np.zeros(5), breaks, 1e-9, 100)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="breaks must rise"):
        CModel(A, bu, bl, sense, np.array([5, 3], dtype=np.intc), 1e-9, 100)
    model = CModel(A, bu, bl, sense, breaks, 1e-9, 100)
    with pytest.raises(ValueError, match="x \\(n\\)"):
        model.solve(np.zeros(2))
    with pytest.raises(RuntimeError, match="bind the levels first"):
        model.solve_levels(np.zeros(3))
    with pytest.raises(ValueError, match="the levels' rows must be A's"):
        model.bind(np.ones(3), -np.ones(3), [(np.zeros((1, 3)), np.zeros(1), False)])
    with pytest.raises(ValueError, match="each level is"):
        model.bind(np.ones(3), -np.ones(3), [np.zeros((2, 3))])  # type: ignore[list-item]


def test_solve_levels_with_hard_rows_fills_them_as_solve_does() -> None:
    """Hard rows (the speed caps' C, c_lower, c_upper) first, clipped as Python clips them."""
    rng = np.random.default_rng(9)
    for _ in range(30):
        n, p = int(rng.integers(2, 10)), int(rng.integers(1, 7))
        base = _problem(rng, n, [3])
        C = rng.normal(size=(p, n))
        cap = rng.uniform(0.1, 1.0, p)
        c_upper = np.where(rng.random(p) < 0.2, np.inf, cap)  # some rows one-sided
        problem = base._replace(C=C, c_lower=-cap, c_upper=c_upper)
        shape = tuple((lv.J.shape[0], 0) for lv in problem.levels)
        in_python, in_c = _Model(n, p, shape), _Model(n, p, shape)
        x, flag, _ = in_python.solve(problem)
        x_c, flag_c = in_c.solve_levels(problem)
        assert flag == flag_c and flag > 0
        for ours, theirs in ((in_c.A, in_python.A), (in_c.bu, in_python.bu)):
            assert np.array_equal(ours, theirs)
        assert np.array_equal(in_c.bl, in_python.bl)
        np.testing.assert_array_equal(x, x_c)
        assert np.all(C @ x <= c_upper + 1e-9) and np.all(C @ x >= -cap - 1e-9)


def test_bind_takes_exactly_the_model_s_hard_rows() -> None:
    rng = np.random.default_rng(2)
    problem = _problem(rng, 4, [3])
    shape = tuple((lv.J.shape[0], 0) for lv in problem.levels)
    rows = (np.zeros((2, 4)), -np.ones(2), np.ones(2))
    levels = [(lv.J, lv.v, lv.identity) for lv in problem.levels]
    with pytest.raises(ValueError, match="this model has 0 hard rows"):
        _Model(4, 0, shape).model.bind(problem.upper, problem.lower, levels, rows)
    with_rows = _Model(4, 2, shape).model
    with pytest.raises(ValueError, match="this model has 2 hard rows"):
        with_rows.bind(problem.upper, problem.lower, levels)
    with pytest.raises(ValueError, match=r"C \(p, n\)"):
        with_rows.bind(problem.upper, problem.lower, levels, (np.zeros((3, 4)), *rows[1:]))
    with pytest.raises(ValueError, match="rows is"):
        with_rows.bind(problem.upper, problem.lower, levels, rows[:2])  # type: ignore[arg-type]
    with_rows.bind(problem.upper, problem.lower, levels, rows)
    assert with_rows.solve_levels(np.zeros(4)) > 0
