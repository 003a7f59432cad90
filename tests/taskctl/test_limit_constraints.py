"""LimitConstraints: the C box of the default limits equals `limit_constraints`' numpy box."""

from __future__ import annotations

import numpy as np
import pytest
from _arms import iiwa

from taskctl.control.limits import AccelerationLimit, JointPositionLimit, VelocityLimit
from taskctl.control.solvers.assemble import LimitConstraints, limit_constraints
from taskctl.model.configuration import Configuration


@pytest.mark.parametrize("dt", [0.001, 0.002, 0.01])
def test_c_box_equals_the_numpy_box_inside_at_and_beyond_the_limits(dt: float) -> None:
    """Random q in, at and up to 0.5 rad beyond the range: the same box (1e-12 relative)."""
    robot = iiwa()
    limits = (JointPositionLimit(robot, gain=0.5), VelocityLimit(robot))
    fast = LimitConstraints(limits)
    assert fast._pair is not None  # the C path is the one taken
    rng = np.random.default_rng(int(dt * 1e4))
    cfg = Configuration(robot)
    for _ in range(200):
        q = rng.uniform(robot.lower - 0.5, robot.upper + 0.5)
        q[rng.random(robot.nq) < 0.1] = robot.upper[0]  # some joints exactly at a limit
        cfg.update(q)
        lo, up, C, _, _ = fast(cfg, dt)
        ref_lo, ref_up, ref_C, _, _ = limit_constraints(limits, cfg, dt)
        assert C is None and ref_C is None
        assert np.allclose(lo, ref_lo, rtol=1e-12, atol=1e-12)
        assert np.allclose(up, ref_up, rtol=1e-12, atol=1e-12)
        assert np.all(lo <= up)


def test_nan_q_and_other_limits_take_the_general_path() -> None:
    """A nan in q, a bad dt, or other limits than position + velocity: the general answer."""
    robot = iiwa()
    limits = (JointPositionLimit(robot), VelocityLimit(robot))
    cfg = Configuration(robot)
    cfg.update(robot.initial_q)
    cfg.q = cfg.q.copy()
    cfg.q[2] = np.nan
    lo, up, *_ = LimitConstraints(limits)(cfg, 0.01)
    ref_lo, ref_up, *_ = limit_constraints(limits, cfg, 0.01)
    assert np.array_equal(lo, ref_lo, equal_nan=True) and np.array_equal(
        up, ref_up, equal_nan=True
    )
    with pytest.raises(Exception, match="dt must be a positive"):
        LimitConstraints(limits)(cfg, 0.0)
    accel = (AccelerationLimit(robot, 10.0), *limits)
    assert LimitConstraints(accel)._pair is None
    cfg.update(robot.initial_q)
    lo, up, *_ = LimitConstraints(accel)(cfg, 0.01)
    assert np.allclose(up, 0.1) and np.allclose(lo, -0.1)  # a_max·dt from rest
