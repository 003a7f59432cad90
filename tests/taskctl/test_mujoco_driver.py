"""The MuJoCo robot: servo tracking, holding under gravity, torque saturation, stopping.

Times here are simulated seconds (the driver is stepped in-process), never wall-clock.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from taskctl.errors import ConfigError, ModelError
from taskctl.model.robot_model import RobotModel, load_robot
from taskctl.robot.drivers import DriverContext, load_driver
from taskctl.robot.drivers.kinematic import KinematicDriver

pytest.importorskip("mujoco")

from taskctl.robot.drivers.mujoco import MujocoDriver

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
TICK = 0.002  # the robot process's default period [s]


def _driver(path: str, **options: str) -> MujocoDriver:
    robot, rf = load_robot(ROBOTS / path)
    return MujocoDriver(DriverContext(robot, rf, options=options))


def test_registry_gives_the_mujoco_driver() -> None:
    """load_driver('mujoco') is MujocoDriver."""
    assert load_driver("mujoco") is MujocoDriver


def test_stiff_servos_without_gravity_track_like_the_kinematic_robot() -> None:
    """Gravity off, bandwidth 100 rad/s: within 5 mrad of the exact integrator at every tick.

    The command sequence is 10 random joint-velocity steps (|q̇| ≤ 0.5 rad/s) held 0.2 s
    each; 0.2 s after each step the error is below 1 mrad (the servo's transient is over).
    """
    robot, rf = load_robot(ROBOTS / "iiwa14.toml")
    options = {"gravity": "off", "bandwidth": "100", "torque_limit": "1000", "friction": "0"}
    physics = MujocoDriver(DriverContext(robot, rf, options=options))
    exact = KinematicDriver(DriverContext(robot, rf))
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(10):
        qdot = rng.uniform(-0.5, 0.5, robot.nq)
        for _ in range(100):
            physics.command_velocity(qdot)
            exact.command_velocity(qdot)
            physics.step(TICK)
            exact.step(TICK)
            worst = max(worst, float(np.abs(physics.read().q - exact.read().q).max()))
        assert np.abs(physics.read().q - exact.read().q).max() < 1e-3
        np.testing.assert_allclose(physics.read().qdot, qdot, atol=2e-3)
    assert worst < 5e-3
    assert physics.health()["saturated"] == []


@pytest.mark.parametrize("arm", ["ur5.dh", "iiwa14.toml"])
def test_zero_velocity_holds_the_pose_under_gravity(arm: str) -> None:
    """Gravity on, zero velocity for 3 s: the pose drifts less than 1e-4 rad.

    Without gravity compensation the arm first sags by at most τ_g/kp per joint, then stays
    (less than 1e-4 rad more between 1 s and 3 s).
    """
    held = _driver(arm)
    q0 = held.read().q
    held.command_velocity(np.zeros(len(q0)))
    held.step(3.0)
    assert np.abs(held.read().q - q0).max() < 1e-4
    assert np.abs(held.read().qdot).max() < 1e-3

    sagging = _driver(arm, gravity_compensation="off")
    sagging.command_velocity(np.zeros(len(q0)))
    sagging.step(1.0)
    q1 = sagging.read().q
    effort = held.read().effort
    assert effort is not None
    gravity_torque = np.abs(effort)  # what the compensated arm spends on gravity
    assert np.all(np.abs(q1 - q0) <= gravity_torque / sagging.kp * 1.5 + 1e-5)
    sagging.step(2.0)
    assert np.abs(sagging.read().q - q1).max() < 1e-4


def test_torque_limits_saturate_and_are_reported() -> None:
    """torque_limit=5 N·m: efforts stay within ±5 N·m; health names the saturated joints."""
    arm = _driver("iiwa14.toml", torque_limit="5")
    arm.command_velocity(np.full(7, 1.0))
    for _ in range(100):
        arm.step(TICK)
        effort = arm.read().effort
        assert effort is not None and np.all(np.abs(effort) <= 5.0 + 1e-9)
    report = arm.health()
    assert {"a2", "a4"} <= set(report["saturated"])  # shoulder and elbow cannot hold the arm
    assert report["saturation"][1] > 0.9 and report["saturation"][3] > 0.9
    assert max(report["tracking_error_qdot"]) > 0.5  # the arm falls instead of following
    assert arm.health()["saturation"] == [0.0] * 7  # each report covers the steps since the last


def test_toml_effort_key_is_the_torque_limit_and_saturates(tmp_path: Path) -> None:
    """iiwa14.toml with `effort = 5.0` on a2: its torque limit; holding the arm saturates it.

    The other joints keep the estimated limit (the file without the key) and do not saturate;
    a2's effort never exceeds 5 N·m and the health report names it.
    """
    text = (ROBOTS / "iiwa14.toml").read_text()
    marker = 'name = "a2"\n'
    assert text.count(marker) == 1
    path = tmp_path / "iiwa14.toml"
    path.write_text(text.replace(marker, marker + "effort = 5.0\n"))
    plain = _driver("iiwa14.toml")
    robot, rf = load_robot(path)
    arm = MujocoDriver(DriverContext(robot, rf))
    assert arm.torque_limit[1] == 5.0 < plain.torque_limit[1]
    np.testing.assert_array_equal(np.delete(arm.torque_limit, 1), np.delete(plain.torque_limit, 1))
    arm.command_velocity(np.zeros(7))
    for _ in range(100):
        arm.step(TICK)
        effort = arm.read().effort
        assert effort is not None and abs(effort[1]) <= 5.0 + 1e-9
    report = arm.health()
    assert report["saturated"] == ["a2"], report
    assert report["saturation"][1] > 0.9
    assert report["tracking_error_q"][1] > 1e-3  # a2 cannot hold the arm up: it sags


def test_stop_brakes_within_100_ms_and_then_holds() -> None:
    """Moving at 0.5 rad/s per joint, stop(): |q̇| < 0.02 rad/s after 0.1 s, then the arm stays."""
    arm = _driver("iiwa14.toml")
    rate = np.full(7, 0.5)
    for k in range(1, 101):
        arm.command_velocity(rate * min(1.0, k / 50))  # ramp up over 0.1 s, as the guard would
        arm.step(TICK)
    assert np.abs(arm.read().qdot).min() > 0.3
    arm.stop()
    arm.step(0.1)
    assert np.abs(arm.read().qdot).max() < 0.02
    arm.step(0.5)
    q = arm.read().q
    arm.step(1.0)
    assert np.abs(arm.read().q - q).max() < 1e-4


def test_position_mode_reaches_the_target() -> None:
    """interface=position: a 0.2 rad offset is reached within 1 mrad after 1 s."""
    arm = _driver("ur5.dh", interface="position")
    assert arm.interface == "position"
    target = arm.read().q + 0.2
    arm.command_position(target)
    arm.step(1.0)
    assert np.abs(arm.read().q - target).max() < 1e-3
    assert arm.health()["mode"] == "position"


def test_state_is_measured_not_commanded() -> None:
    """Right after a velocity step the measured q̇ lags the command; effort is reported."""
    arm = _driver("ur5.dh")
    arm.command_velocity(np.full(6, 0.5))
    arm.step(TICK)
    state = arm.read()
    assert state.effort is not None and np.abs(state.effort).max() > 0.0
    assert np.all(np.abs(state.qdot - 0.5) > 0.01)


def test_bad_options_and_a_massless_urdf_are_refused(tmp_path: Path) -> None:
    """A timestep over 1 ms, an unknown option and a URDF without inertials are one-line errors."""
    with pytest.raises(ConfigError, match=r"option 'timestep': expected at most 0.001 s"):
        _driver("ur5.dh", timestep="0.002")
    with pytest.raises(ConfigError, match=r"unknown option 'stiffness'; options: .*bandwidth"):
        _driver("ur5.dh", stiffness="3")
    urdf = (
        '<robot name="bare"><link name="base"/><link name="tip"/>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="tip"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>'
        "</robot>"
    )
    robot = RobotModel.from_urdf(urdf, end_effector_frame="tip")
    with pytest.raises(ModelError, match=r"MuJoCo cannot compile .* needs mass and inertia"):
        MujocoDriver(DriverContext(robot))
