"""`_tick.result`: the fused tick's C bookkeeping against its Python reference.

The reference is FusedTick.settle, what the Controller does on the backends' path (and did on
the kernel's): `_tick.run`, the converged test, UnreachableWatch.update (unreachable.py) and
FusedTick.result. Every field must be the same bit for bit but the solve time, on random
sequences of states, tolerances and watch settings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taskctl.control import _tick
from taskctl.control.controller import Controller
from taskctl.control.fused_tick import FusedTick
from taskctl.control.tick_result import TickResult
from taskctl.control.unreachable import UnreachableWatch
from taskctl.link.messages import Goal
from taskctl.model.robot_model import load_robot
from urdf_gen.robot_file import RobotFile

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
    with pytest.raises(TypeError, match="kinds"):
        _tick.result(fused.plan, q, 0.002, False, True, (dict, "a", None, None), watch.state, 0, 0)
    with pytest.raises(ValueError, match="watch"):
        _tick.result(fused.plan, q, 0.002, False, True, fused.kinds, watch.state[:3], 0, 0)
    with pytest.raises(TypeError, match="result"):
        _tick.result(fused.plan, q, 0.002, False, True, fused.kinds, watch.state)  # type: ignore[call-arg]
    assert _tick.result(fused.plan, q, -1.0, False, True, fused.kinds, watch.state, 0, 0) is None
