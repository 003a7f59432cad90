"""The fused tick on the daqp and osqp backends: C assembles the levels, the backend solves.

`_tick.levels` writes the levels the general tick would build, `_tick.finish` does the rest
of the tick for the backend's q̇ (taskctl/control/_tick.c; fused_tick.py `FusedTick._solved`).
Checked against the general tick through the solver seam, and the osqp backend's C assembly
(`_fast.osqp_level`, `_fast.null_space`) against its numpy statement.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray

from taskctl.control import _tick
from taskctl.control.controller import Controller
from taskctl.control.fused_tick import FusedTick
from taskctl.control.fused_tick import _work as fused_tick_work
from taskctl.control.solvers import osqp_backend
from taskctl.control.solvers._daqp import SOLVE_LEVELS
from taskctl.control.solvers._daqp import Model as CModel
from taskctl.control.solvers._fast import null_space, osqp_level
from taskctl.control.solvers.daqp_backend import DaqpBackend
from taskctl.control.solvers.kernel_backend import KernelBackend
from taskctl.control.solvers.problem import (
    LevelProblem,
    StackProblem,
    StackSolution,
    level_scale2,
)
from taskctl.link.messages import Goal
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"
TOLERANCE = {"kernel": 1e-8, "daqp": 1e-8, "osqp": 1e-5}
"""q̇ agreement [rad/s] between the fused and the general tick: the backend's own tolerance."""
FLAGS = {"kernel": 0.05, "daqp": 0.05, "osqp": 0.10}
"""Share of ticks whose active flags or convergence may differ: a flag is a joint within 1e-9
of its box side, which osqp's 1e-7 tolerance moves across (most on the acceleration box)."""


LIMITS: dict[str, dict[str, float]] = {
    "plain": {},
    "acceleration": {"max_joint_acceleration": 20.0},
    "serve": {  # deploy/serve.toml's envelope: the acceleration box and the speed caps' rows
        "max_joint_acceleration": 20.0,
        "max_ee_linear_speed": 1.0,
        "max_ee_angular_speed": 3.0,
    },
}
"""The limit options the fused tick takes beyond the position and velocity limits."""


def _controllers(
    name: str, qp: str, limits: dict[str, float] | None = None
) -> tuple[RobotModel, Controller, Controller]:
    robot, rf = load_robot(ROBOTS / name)
    assert isinstance(rf, RobotFile)
    options = limits or {}
    fused = Controller(robot, rf.tasks, qp=qp, **options)  # type: ignore[arg-type]
    general = Controller(robot, rf.tasks, qp=qp, fused=False, **options)  # type: ignore[arg-type]
    return robot, fused, general


def _goals(robot: RobotModel, rng: np.random.Generator) -> list[Goal]:
    """Two reachable poses, a point, and one out of reach with an orientation."""
    data = robot.model.createData()
    goals = []
    for _ in range(2):
        pin.framesForwardKinematics(robot.model, data, rng.uniform(robot.lower, robot.upper))
        M = data.oMf[robot.end_effector_id]
        quat = pin.Quaternion(M.rotation).coeffs()
        goals.append(Goal(position=np.array(M.translation), quat_xyzw=np.array(quat)))
    goals.append(Goal(position=np.array(M.translation) * 0.8))
    goals.append(Goal(position=np.array([0.2, -3.0, 0.5]), quat_xyzw=np.array([0, 0, 0, 1.0])))
    return goals


def _copy(problem: StackProblem) -> list[FloatArray]:
    """The problem's numbers (the fused levels are views the next tick overwrites)."""
    arrays = [problem.lower.copy(), problem.upper.copy()]
    if problem.C is not None and problem.c_lower is not None and problem.c_upper is not None:
        arrays += [problem.C.copy(), problem.c_lower.copy(), problem.c_upper.copy()]
    for level in problem.levels:
        arrays += [level.J.copy(), level.v.copy(), np.array([float(level.identity)])]
    return arrays


CASES = [
    *[(arm, qp, "plain") for arm in ("iiwa14.toml", "panda.toml", "ur5.dh", "zrobot.dh")
      for qp in ("daqp", "osqp")],
    *[("iiwa14.toml", qp, limits) for qp in ("kernel", "daqp", "osqp")
      for limits in ("acceleration", "serve")],
    ("ur5.dh", "kernel", "serve"),
]  # fmt: skip
"""(arm, backend, limits): the kernel with plain limits is test_fused_tick.py's (in C)."""


@pytest.mark.parametrize(("arm", "qp", "limits"), CASES)
def test_the_fused_levels_are_the_general_tick_s_problem_and_answer(
    arm: str, qp: str, limits: str
) -> None:
    """Same inputs: the backend gets the general tick's problem and answers it alike.

    Inputs: q, the goal and the acceleration limit's previous q̇.
    The problem to 1e-10 (the kinematics are ours against Pinocchio's, to 1e-16, and the
    damped targets amplify that), q̇ to the backend's tolerance; errors, pose, q_next and
    flags agree; nearly every tick is fused.
    """
    robot, fused, general = _controllers(arm, qp, LIMITS[limits])
    seen: dict[str, list[list[FloatArray]]] = {"fused": [], "general": []}
    levels_of = fused.ramp.solver.solve_levels
    solve = general.ramp.solver.solve

    def spy_levels(problem: StackProblem) -> FloatArray | None:
        seen["fused"].append(_copy(problem))
        return levels_of(problem)

    def spy_solve(problem: StackProblem) -> StackSolution:
        seen["general"].append(_copy(problem))
        return solve(problem)

    fused.ramp.solver.solve_levels = spy_levels  # type: ignore[method-assign]
    general.ramp.solver.solve = spy_solve  # type: ignore[method-assign]
    q = np.array(robot.initial_q, dtype=float)
    ticks = flags = 0
    for goal in _goals(robot, np.random.default_rng(5)):
        for _ in range(60):
            seen["fused"].clear()
            seen["general"].clear()
            if fused.acceleration_limit is not None and general.acceleration_limit is not None:
                # the same inputs: the acceleration box around the same previous q̇
                fused.acceleration_limit.previous[:] = general.acceleration_limit.previous
            before = fused.fused_ticks
            a, b = fused.tick(q, goal), general.tick(q, goal)
            ticks += 1
            assert a.found and b.found
            fused_tick = fused._fused_for(fused.ramp.current)
            assert fused_tick is not None
            if fused.fused_ticks > before and fused_tick._models is not None:
                # daqp in one C call (_tick.solved): the problem is in the work array's views
                assert not seen["fused"]
                seen["fused"].append(_copy(fused_tick.problems[fused_tick.work[0] != 0.0]))
            if seen["fused"]:  # a fused tick (else the general tick decided it)
                assert len(seen["general"]) == 1
                for x, y in zip(seen["fused"][0], seen["general"][0], strict=True):
                    np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-10)
            for name, error in b.task_errors.items():
                np.testing.assert_allclose(a.task_errors[name], error, atol=1e-9)
            np.testing.assert_allclose(a.end_effector, b.end_effector, atol=1e-12)
            np.testing.assert_allclose(a.qdot, b.qdot, rtol=0.0, atol=TOLERANCE[qp])
            q_next = np.clip(q + a.qdot * fused.dt, robot.lower, robot.upper)
            np.testing.assert_allclose(a.q_next, q_next, atol=1e-15)
            flags += (a.active_limits != b.active_limits).any() or a.converged != b.converged
            if fused.acceleration_limit is not None and general.acceleration_limit is not None:
                np.testing.assert_allclose(
                    fused.acceleration_limit.previous,
                    general.acceleration_limit.previous,
                    rtol=0.0,
                    atol=TOLERANCE.get(qp, 1e-8),
                )
            q = b.q_next
    if limits == "serve":  # a damped step past a speed cap is the general tick's (not C's)
        assert fused.fused_ticks >= 0.1 * ticks
    else:
        assert fused.fused_ticks >= 0.95 * ticks
    assert flags <= FLAGS[qp] * ticks


def _kernel_plan(name: str) -> tuple[RobotModel, FloatArray]:
    robot, rf = load_robot(ROBOTS / name)
    assert isinstance(rf, RobotFile)
    controller = Controller(robot, rf.tasks)
    fused = controller._fused_for(controller.ramp.current)
    assert fused is not None
    return robot, fused.plan


def test_levels_then_finish_on_run_s_q_dot_is_run() -> None:
    """`levels`, then `finish` at the kernel's own q̇, give exactly `run`'s tuple."""
    robot, plan = _kernel_plan("iiwa14.toml")
    n = robot.nq
    work = np.zeros(_tick.work_layout(n)["size"])
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(30):
        q = rng.uniform(robot.lower, robot.upper)
        for orientation in (False, True):
            settled = _tick.run(plan, q, 0.002, False, orientation)
            code = _tick.levels(plan, q, 0.002, False, orientation, work)
            if settled is None:
                continue
            assert code == 0
            assert work[0] == float(orientation)  # aligned: the robot file has an alignment
            again = _tick.finish(plan, q, 0.002, work, settled[0])
            assert again is not None
            for x, y in zip(settled, again, strict=True):
                np.testing.assert_array_equal(x, y)
            compared += 1
    assert compared >= 20


def test_run_s_hierarchy_is_the_kernel_backend_s_on_levels_bit_for_bit() -> None:
    """`run`'s q̇ is exactly `_hqp.solve`'s on the levels `levels` writes.

    run loads the posture level by _tick.c's `load_identity` (J = s·I known), the backend by
    _hqp.c's `load_level` (J read and checked): the same hierarchy to the last bit.
    """
    robot, plan = _kernel_plan("iiwa14.toml")
    n = robot.nq
    work, problems = fused_tick_work(plan, n, True, True, 0)
    backend = KernelBackend()
    rng = np.random.default_rng(9)
    compared = 0
    for _ in range(40):
        q = rng.uniform(robot.lower, robot.upper)
        for orientation in (False, True):
            settled = _tick.run(plan, q, 0.002, False, orientation)
            if settled is None or _tick.levels(plan, q, 0.002, False, orientation, work) != 0:
                continue
            solution = backend.solve(problems[orientation])
            assert solution.found and not any(backend.reasons.values())  # the kernel's own
            np.testing.assert_array_equal(settled[0], solution.dq)
            compared += 1
    assert compared >= 40


def test_finish_clips_into_the_box_and_refuses_a_non_finite_q_dot() -> None:
    """A q̇ past the box is clipped into it (the backend's round-off); nan/inf: None."""
    robot, plan = _kernel_plan("ur5.dh")
    n = robot.nq
    at = _tick.work_layout(n)
    work = np.zeros(at["size"])
    q = np.array(robot.initial_q, dtype=float)
    assert _tick.levels(plan, q, 0.002, False, False, work) == 0
    lower, upper = work[at["lower"] : at["upper"]], work[at["upper"] : at["C"]]
    assert np.all(lower < upper)
    settled = _tick.finish(plan, q, 0.002, work, upper + 1.0)
    assert settled is not None
    np.testing.assert_array_equal(settled[0], upper)
    np.testing.assert_array_equal(settled[1], np.clip(q + upper * 0.002, robot.lower, robot.upper))
    assert settled[6].all()  # every joint on its box side: active
    for bad in (np.nan, np.inf):
        qdot = np.zeros(n)
        qdot[2] = bad
        assert _tick.finish(plan, q, 0.002, work, qdot) is None
    with pytest.raises(ValueError, match="work"):
        _tick.levels(plan, q, 0.002, False, False, work[:-1])
    with pytest.raises(ValueError, match="qdot"):
        _tick.finish(plan, q, 0.002, work, np.zeros(n - 1))
    with pytest.raises(ValueError, match="joints"):
        _tick.work_layout(0)
    assert _tick.levels(plan, q, -1.0, False, False, work) == 1  # no dt: not settled


def test_the_null_space_matches_the_svd_s() -> None:
    """The pivoted QR's basis against the SVD's, for random, dependent and zero E.

    0-9 rows, 1-11 columns, scaled by 1e±3: the same rank, and the basis is orthonormal, in
    E's null space and spans the SVD's (equal projectors).
    """
    rng = np.random.default_rng(1)
    for _ in range(500):
        k, n = int(rng.integers(0, 9)), int(rng.integers(1, 12))
        E = rng.standard_normal((k, n)) * 10.0 ** rng.uniform(-3, 3)
        if k > 1 and rng.random() < 0.3:
            E[-1] = 2.0 * E[0]
        if rng.random() < 0.1:
            E[:] = 0.0
        out = np.empty((n, n))
        d = null_space(E, out)
        Z, ref = out[:, :d], osqp_backend.null_space_reference(E, n)
        assert d == ref.shape[1]
        if d:
            np.testing.assert_allclose(Z.T @ Z, np.eye(d), atol=1e-12)
            np.testing.assert_allclose(
                E @ Z, 0.0, atol=1e-12 * max(1.0, float(np.abs(E).max(initial=0.0)))
            )
            np.testing.assert_allclose(Z @ Z.T, ref @ ref.T, atol=1e-9)
    with pytest.raises(ValueError, match="out"):
        null_space(np.zeros((2, 3)), np.empty((3, 2)))


@pytest.mark.parametrize("first", [True, False])
def test_osqp_level_in_c_is_the_numpy_assembly(first: bool) -> None:
    """`_fast.osqp_level` writes the numbers the numpy assembly writes (`_assembled`)."""
    rng = np.random.default_rng(2 + first)
    backend = osqp_backend.OsqpBackend(certify=False)
    for _ in range(40):
        n, m = int(rng.integers(2, 9)), int(rng.integers(1, 7))
        J, v = rng.standard_normal((m, n)), rng.standard_normal(m)
        E = rng.standard_normal((int(rng.integers(0, n)), n))
        Z = osqp_backend.null_space_reference(E, n) if E.size else np.eye(n)
        x = rng.standard_normal(n) * 0.1
        lower, upper = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
        problem = StackProblem((), lower, upper, regularization=1e-9)
        qp = backend._qp((n, Z.shape[1], 0, 0), Z.shape[1], 0, n)
        level = LevelProblem(J, v)
        backend._assembled(qp, problem, level, level_scale2(J), Z, x, first, ([], [], []))
        numpy_side = [a.copy() for a in (qp.Px, qp.q, qp.Ax, qp.l, qp.u)]
        osqp_level(J, v, Z, x, lower, upper, 1e-9, level_scale2(J), first, *_outputs(qp))
        for c, ref in zip((qp.Px, qp.q, qp.Ax, qp.l, qp.u), numpy_side, strict=True):
            np.testing.assert_allclose(c, ref, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="sized"):
        osqp_level(J, v, Z, x, lower, upper, 1e-9, 1.0, first, qp.Px[:-1], *_outputs(qp)[1:])


def _outputs(qp: osqp_backend._LevelQP) -> tuple[FloatArray, ...]:
    return qp.Px, qp.q, qp.Ax, qp.l, qp.u


def _daqp_fused(name: str) -> tuple[RobotModel, FusedTick]:
    """The fused tick of `name` on the daqp backend (its C models: _tick.solved)."""
    robot, rf = load_robot(ROBOTS / name)
    assert isinstance(rf, RobotFile)
    controller = Controller(robot, rf.tasks, qp="daqp")
    fused = controller._fused_for(controller.ramp.current)
    assert fused is not None and fused._models is not None
    return robot, fused


def test_solved_is_levels_then_the_daqp_backend_then_finish() -> None:
    """`_tick.solved` (one C call) gives exactly levels + DaqpBackend.solve_levels + finish."""
    robot, fused = _daqp_fused("iiwa14.toml")
    backend = fused.backend
    assert isinstance(backend, DaqpBackend)
    reference = DaqpBackend(certify=False)
    plan, n, models = fused.plan, robot.nq, fused._models
    assert models is not None
    work, problems = fused_tick_work(plan, n, True, True, 0)  # a second work array
    rng = np.random.default_rng(11)
    compared = 0
    for _ in range(30):
        q = rng.uniform(robot.lower, robot.upper)
        for orientation in (False, True):
            settled = _tick.solved(
                plan, q, 0.002, False, orientation, fused.work, SOLVE_LEVELS, models
            )
            code = _tick.levels(plan, q, 0.002, False, orientation, work)
            if code:
                assert settled is None
                continue
            problem = problems[work[0] != 0.0]
            np.testing.assert_array_equal(fused.work, work)  # the same levels written
            qdot = reference.solve_levels(problem)
            assert qdot is not None and settled is not None
            again = _tick.finish(plan, q, 0.002, work, qdot)
            assert again is not None
            for x, y in zip(settled, again, strict=True):
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)  # type: ignore[call-overload]
            compared += 1
    assert compared >= 40


def test_solved_refuses_what_it_cannot_solve() -> None:
    """A foreign capsule or object, models that are not a pair of bound Models: errors."""
    robot, fused = _daqp_fused("ur5.dh")
    plan, work, models = fused.plan, fused.work, fused._models
    assert models is not None
    q = np.array(robot.initial_q, dtype=float)
    assert _tick.solved(plan, q, 0.002, False, False, work, SOLVE_LEVELS, models) is not None
    with pytest.raises(ValueError):  # not a capsule (or not SOLVE_LEVELS's)
        _tick.solved(plan, q, 0.002, False, False, work, object(), models)
    with pytest.raises(TypeError, match="tuple"):
        _tick.solved(plan, q, 0.002, False, False, work, SOLVE_LEVELS, list(models))  # type: ignore[arg-type]
    unbound = CModel(
        np.zeros((3, 6)), np.zeros(9), np.zeros(9), np.zeros(9, dtype=np.intc),
        np.array([6, 9], dtype=np.intc), 1e-9, 100,
    )  # fmt: skip
    with pytest.raises(TypeError, match=r"bound _daqp\.Model"):
        _tick.solved(plan, q, 0.002, False, False, work, SOLVE_LEVELS, (unbound, unbound))
    with pytest.raises(TypeError, match=r"bound _daqp\.Model"):
        _tick.solved(plan, q, 0.002, False, False, work, SOLVE_LEVELS, ("a", "b"))
    assert _tick.solved(plan, q, -1.0, False, False, work, SOLVE_LEVELS, models) is None


def test_solved_refuses_models_bound_without_the_levels_hard_rows() -> None:
    """Serve's speed caps give the levels hard rows: a model without them is an error."""
    robot, rf = load_robot(ROBOTS / "iiwa14.toml")
    assert isinstance(rf, RobotFile)
    capped = Controller(robot, rf.tasks, qp="daqp", **LIMITS["serve"])  # type: ignore[arg-type]
    fused = capped._fused_for(capped.ramp.current)
    assert fused is not None and fused._models is not None
    _, plain = _daqp_fused("iiwa14.toml")
    assert plain._models is not None
    q = np.array(robot.initial_q, dtype=float)
    args = (fused.plan, q, 0.002, False, False, fused.work, SOLVE_LEVELS)
    assert _tick.solved(*args, fused._models) is not None
    with pytest.raises(ValueError, match="the levels have 6 hard rows, the model 0"):
        _tick.solved(*args, plain._models)


def test_the_kernel_counts_the_ticks_its_daqp_solves_for_the_speed_caps() -> None:
    """Kernel + caps: every fused tick is one problem declined to daqp (in one C call)."""
    robot, rf = load_robot(ROBOTS / "ur5.dh")
    assert isinstance(rf, RobotFile)
    controller = Controller(robot, rf.tasks, qp="kernel", **LIMITS["serve"])  # type: ignore[arg-type]
    backend = controller.ramp.solver
    assert isinstance(backend, KernelBackend)
    q = np.array(robot.initial_q, dtype=float)
    goal = _goals(robot, np.random.default_rng(1))[0]
    for _ in range(40):
        q = controller.tick(q, goal).q_next
    assert controller.fused_ticks >= 10
    assert backend.reasons["declined (rows or sizes)"] >= controller.fused_ticks
    assert backend.fallbacks >= controller.fused_ticks
