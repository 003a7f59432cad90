"""`_tick.result`: the fused tick's C bookkeeping against its Python reference.

The reference is FusedTick.settle, what the Controller does on the backends' path (and did on
the kernel's): `_tick.run`, the converged test, UnreachableWatch.update (unreachable.py) and
FusedTick.result. Every field must be the same bit for bit but the solve time, on random
sequences of states, tolerances and watch settings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from _arms import iiwa
from numpy.typing import NDArray
from test_global_ik import POSE, _goal

from taskctl.control import _tick
from taskctl.control.controller import Controller
from taskctl.control.fused_tick import FusedTick
from taskctl.control.global_ik import ASK, StallRecovery
from taskctl.control.tick_result import TickResult
from taskctl.control.unreachable import UnreachableWatch
from taskctl.link.messages import Goal
from taskctl.model.robot_model import load_robot
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]
ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _fused(name: str) -> tuple[Controller, FusedTick]:
    robot, rf = load_robot(ROBOTS / name)
    assert isinstance(rf, RobotFile)
    controller = Controller(robot, rf.tasks, global_ik=False)
    controller.tick(np.array(robot.initial_q, dtype=float), Goal(position=np.zeros(3)))
    fused = controller._fused
    assert fused is not None and fused.in_c
    return controller, fused


def _same(a: TickResult, b: TickResult) -> None:
    assert type(a) is TickResult and len(a) == len(b)
    for name in TickResult._fields:
        x, y = getattr(a, name), getattr(b, name)
        if name == "solve_time_us":
            assert np.isfinite(x) and x > 0.0
        elif name == "task_errors":
            assert list(x) == list(y)
            for key in y:
                np.testing.assert_array_equal(x[key], y[key])
        elif isinstance(y, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y)
        else:
            assert type(x) is type(y) and (x == y or (x != x and y != y)), name


@pytest.mark.parametrize("arm", ["iiwa14.toml", "panda.toml", "ur5.dh"])
def test_result_is_run_then_the_python_bookkeeping(arm: str) -> None:
    """Random sequences: the same fields and the same watch state as FusedTick.settle."""
    controller, fused = _fused(arm)
    robot = controller.robot
    rng = np.random.default_rng(5)
    checked = unreachable = converged = aligned = 0
    for sequence in range(12):
        horizon, after = rng.uniform(0.3, 3.0), float(rng.choice([0.004, 0.01, 0.05]))
        ours, theirs = UnreachableWatch(horizon, after), UnreachableWatch(horizon, after)
        q = rng.uniform(robot.lower, robot.upper)
        for _ in range(40):
            if rng.random() < 0.15:
                q = rng.uniform(robot.lower, robot.upper)
            q = np.clip(q + rng.normal(0.0, 0.01, robot.nq), robot.lower, robot.upper)
            dt = float(rng.choice([0.001, 0.002, 0.004]))
            moving, orientation = bool(rng.random() < 0.3), bool(sequence % 3)
            big = rng.random() < 0.3  # then some ticks converge
            tolerances = (rng.uniform(0.0, 2.0 if big else 1e-3), rng.uniform(0.0, 3.0))
            a = _tick.result(
                fused.plan, q, dt, moving, orientation, fused.kinds, ours.state, *tolerances
            )
            b = fused.settle(q, dt, moving, orientation, theirs, *tolerances)
            assert (a is None) == (b is None)
            if a is None or b is None:
                continue
            np.testing.assert_array_equal(fused.seen_q, q)  # settle's copy, and result's
            _same(a, b)
            assert ours.slow_s == theirs.slow_s
            checked += 1
            unreachable += a.unreachable
            converged += a.converged
            aligned += a.orientation_error is not None
    assert checked > 200 and 10 < unreachable < checked and converged > 10 and aligned > 10


def test_undo_takes_back_the_tick_and_the_arguments_are_checked() -> None:
    """UnreachableWatch.undo restores slow_s before the C update; bad kinds or watch raise."""
    controller, fused = _fused("iiwa14.toml")
    q = np.array(controller.robot.initial_q, dtype=float)
    watch = UnreachableWatch(0.0, 1.0)  # every tick slow: 0 <= gain·‖η‖²
    for ticks in range(1, 4):
        before = watch.slow_s
        result = _tick.result(fused.plan, q, 0.002, False, True, fused.kinds, watch.state, 0, 0)
        assert result is not None and not result.unreachable
        assert watch.slow_s == pytest.approx(0.002 * ticks)
        watch.undo()
        assert watch.slow_s == before
        watch.update(1.0, 1.0, 1.0, 0.002)  # the reference's own tick instead
    for kinds in ((dict, *fused.kinds[1:]), fused.kinds[:4], (*fused.kinds[:4], q[:-1])):
        with pytest.raises(TypeError, match="kinds"):
            _tick.result(fused.plan, q, 0.002, False, True, kinds, watch.state, 0, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="watch"):
        _tick.result(fused.plan, q, 0.002, False, True, fused.kinds, watch.state[:3], 0, 0)
    with pytest.raises(TypeError, match="result"):
        _tick.result(fused.plan, q, 0.002, False, True, fused.kinds, watch.state)  # type: ignore[call-arg]
    assert _tick.result(fused.plan, q, -1.0, False, True, fused.kinds, watch.state, 0, 0) is None


def _never_quiet(recovery: StallRecovery) -> None:
    """Make `recovery` leave every tick's bookkeeping to its Python `target`."""
    target = recovery.target

    def python_only(*args: Any) -> FloatArray | None:
        out = target(*args)
        recovery.quiet = object()
        return out

    recovery.target = python_only  # type: ignore[method-assign,assignment]


def test_the_recovery_bookkeeping_in_c_is_stall_recovery_target() -> None:
    """Two fused controllers, one with the recovery's bookkeeping in C, one all in Python.

    From the same q and goals (first one that stalls the local stack, test_global_ik.py: the
    stall trips, the search runs, the arm is led to its answer and handed back; then reachable,
    5 m away, moving) every TickResult and every watch are the same bit for bit but the solve
    times.
    """
    robot = iiwa()
    kw: dict[str, Any] = {"dt": 0.01, "stall_time": 0.3}
    ours, theirs = Controller(robot, POSE, **kw), Controller(robot, POSE, **kw)
    assert ours.recovery is not None and theirs.recovery is not None
    _never_quiet(theirs.recovery)
    rng = np.random.default_rng(7)
    goals = [_goal(robot, rng.uniform(robot.lower, robot.upper)) for _ in range(26)]
    far = Goal(position=np.array([5.0, 0.0, 0.0]))
    moving = Goal(position=goals[0].position, linear_velocity=np.array([0.0, 0.0, 0.05]))
    q = np.array(robot.initial_q, dtype=float)
    quiet = approaching = 0
    reached = False
    for goal, ticks in (
        (goals[25], 1500),
        (goals[3], 60),
        (far, 60),
        (moving, 40),
        (goals[1], 60),
    ):
        for _ in range(ticks):
            quiet += ours.recovery.quiet is ours._goal.key
            a, b = ours.tick(q, goal), theirs.tick(q, goal)
            _same(a, b)
            assert a.message == b.message
            approaching += ours.recovery.approaching
            np.testing.assert_array_equal(ours.recovery.watch[:ASK], theirs.recovery.watch[:ASK])
            np.testing.assert_array_equal(ours._unreachable.state, theirs._unreachable.state)
            q = a.q_next
            if a.converged and goal is goals[25]:
                reached = True
                break
    assert ours.fused_ticks == theirs.fused_ticks > 300
    assert quiet > 300 and approaching > 0  # approaching: the search found an answer
    assert reached  # the stalling goal, through the recovery


class _Array(np.ndarray):
    """An ndarray subclass: the C entries read it through the buffer protocol."""


def test_arrays_are_read_directly_only_where_the_buffer_protocol_would_take_them() -> None:
    """_tick.c reads a fitting ndarray's data directly; every other array as before.

    The same numbers from a subclass (the buffer protocol's path); a byte-swapped, 2-D,
    strided or read-only-where-written array is refused as the buffer protocol refuses it.
    """
    controller, fused = _fused("panda.toml")
    plan, n = fused.plan, controller.robot.nq
    q = np.array(controller.robot.initial_q, dtype=float)
    out, active = np.empty(3 * n + 25), np.empty(n, dtype=bool)
    assert _tick.step(plan, q, 0.002, False, True, out, active) == 0
    again, flags = np.empty(3 * n + 25).view(_Array), np.empty(n, dtype=bool).view(_Array)
    assert _tick.step(plan, q.view(_Array), 0.002, False, True, again, flags) == 0
    np.testing.assert_array_equal(again, out)
    np.testing.assert_array_equal(flags, active)
    swapped = q.astype(q.dtype.newbyteorder())
    frozen = out.copy()
    frozen.setflags(write=False)
    for bad, error in (
        ((swapped, out), ValueError),
        ((q.reshape(1, n), out), ValueError),
        ((np.repeat(q, 2)[::2], out), TypeError),
        ((q, frozen), TypeError),
    ):
        with pytest.raises(error):
            _tick.step(plan, bad[0], 0.002, False, True, bad[1], active)


SETUPS = [
    ("iiwa14.toml", "daqp", {}),
    ("iiwa14.toml", "kernel", {"max_joint_acceleration": 20.0}),
    ("panda.toml", "daqp", {"max_joint_acceleration": 20.0}),
    ("iiwa14.toml", "daqp", SERVE := {
        "max_joint_acceleration": 20.0, "max_ee_linear_speed": 1.0, "max_ee_angular_speed": 3.0,
    }),
    ("ur5.dh", "kernel", SERVE),
]  # fmt: skip
"""(arm, backend, limits) where `_tick.result` takes `previous` or `solver` (or both)."""


@pytest.mark.parametrize(("arm", "qp", "limits"), SETUPS)
def test_result_with_the_acceleration_limit_and_daqp_is_settle(
    arm: str, qp: str, limits: dict[str, float]
) -> None:
    """Two controllers, one through `_tick.result`, one through settle: the same ticks.

    Bit for bit: every field, the acceleration limit's previous q̇ (also after `undo`), and
    the kernel's daqp counts with the speed caps.
    """
    robot, rf = load_robot(ROBOTS / arm)
    assert isinstance(rf, RobotFile)
    pair = [Controller(robot, rf.tasks, qp=qp, global_ik=False, **limits) for _ in range(2)]  # type: ignore[arg-type]
    q = np.array(robot.initial_q, dtype=float)
    in_c, python = pair
    for controller in pair:
        controller.tick(q, Goal(position=np.zeros(3)))
    fused_c, fused_py = in_c._fused, python._fused
    assert fused_c is not None and fused_py is not None and fused_c.in_c
    assert fused_c.previous is not None or fused_c.solver is not None
    fused_py.in_c = False  # the Python reference: FusedTick.settle
    rng = np.random.default_rng(8)
    data = robot.model.createData()
    ticks = 0
    for _ in range(4):
        pin.framesForwardKinematics(robot.model, data, rng.uniform(robot.lower, robot.upper))
        M = data.oMf[robot.end_effector_id]
        goal = Goal(position=M.translation.copy(), quat_xyzw=pin.Quaternion(M.rotation).coeffs())
        for _ in range(40):
            a, b = in_c.tick(q, goal), python.tick(q, goal)
            _same(a, b)
            if in_c.acceleration_limit is not None and python.acceleration_limit is not None:
                np.testing.assert_array_equal(
                    in_c.acceleration_limit.previous, python.acceleration_limit.previous
                )
                np.testing.assert_array_equal(in_c.acceleration_limit.previous, a.qdot)
            q = a.q_next
            ticks += 1
    assert in_c.fused_ticks >= 0.9 * ticks and python.fused_ticks == in_c.fused_ticks
    solvers = in_c.ramp.solver, python.ramp.solver
    assert getattr(solvers[0], "reasons", None) == getattr(solvers[1], "reasons", None)
    if fused_c.previous is not None:
        before = fused_c.previous.copy()
        assert in_c.tick(q, goal).found
        fused_c.undo()
        np.testing.assert_array_equal(fused_c.previous, before)
