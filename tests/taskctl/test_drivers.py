"""Robot drivers: the registry (built-ins, entry points) and the kinematic driver."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _arms import UR5_DH, iiwa, make_arm

from taskctl.errors import ConfigError
from taskctl.robot.drivers import DriverContext, RobotDriver, driver_names, load_driver
from taskctl.robot.drivers.kinematic import KinematicDriver
from taskctl.robot.drivers.options import parse_option_pairs
from taskctl.robot.sim import SimulatedRobot

PLUGIN = """
from taskctl.robot.drivers.kinematic import KinematicDriver


class EchoDriver(KinematicDriver):
    name = "echo"


NotADriver = object
"""


@pytest.fixture
def plugin_path(tmp_path: Path) -> Iterator[Path]:
    """A distribution on sys.path registering 'echo' and 'bogus' in taskctl.robot_drivers."""
    (tmp_path / "echo_plugin.py").write_text(PLUGIN, encoding="utf-8")
    info = tmp_path / "echo_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: echo-plugin\nVersion: 1.0\n", encoding="utf-8"
    )
    (info / "entry_points.txt").write_text(
        "[taskctl.robot_drivers]\necho = echo_plugin:EchoDriver\n"
        "bogus = echo_plugin:NotADriver\nbroken = no_such_module_xyz:Driver\n",
        encoding="utf-8",
    )
    sys.path.insert(0, str(tmp_path))
    yield tmp_path
    sys.path.remove(str(tmp_path))
    sys.modules.pop("echo_plugin", None)


def test_builtin_kinematic_is_found_and_unknown_names_list_the_known() -> None:
    """load_driver('kinematic') is KinematicDriver; an unknown name lists every known one."""
    assert load_driver("kinematic") is KinematicDriver
    assert {"kinematic", "mujoco"} <= set(driver_names())
    with pytest.raises(ConfigError, match=r"unknown robot driver 'nope'; known drivers: .*kin"):
        load_driver("nope")


def test_entry_point_registers_a_third_party_driver(plugin_path: Path) -> None:
    """An entry point in taskctl.robot_drivers is loaded; a non-driver or broken one refused."""
    assert "echo" in driver_names()
    cls = load_driver("echo")
    assert issubclass(cls, RobotDriver) and cls.name == "echo"
    with pytest.raises(ConfigError, match="'bogus' is not a taskctl RobotDriver subclass"):
        load_driver("bogus")
    with pytest.raises(ConfigError, match=r"'broken' .* cannot be loaded"):
        load_driver("broken")


def test_kinematic_velocity_matches_the_simulated_robot_step_for_step() -> None:
    """Velocity commands integrate exactly as SimulatedRobot does; q̇ measured is the step's."""
    robot = iiwa()
    driver = KinematicDriver(DriverContext(robot))
    reference = SimulatedRobot(robot)
    rng = np.random.default_rng(3)
    assert driver.interface == "velocity"
    for _ in range(50):
        qdot = rng.uniform(-1.0, 1.0, robot.nq)
        driver.command_velocity(qdot)
        driver.step(0.01)
        expected = reference.step(qdot, 0.01)
        state = driver.read()
        np.testing.assert_array_equal(state.q, expected)
        assert state.effort is None
    driver.command_velocity(np.full(robot.nq, 0.3))
    driver.step(0.02)
    inside = np.abs(driver.read().q - robot.upper) > 1e-6
    np.testing.assert_allclose(driver.read().qdot[inside], 0.3)


def test_kinematic_measured_velocity_is_zero_at_a_limit_and_across_a_wrap() -> None:
    """At a limit the measured q̇ is 0; a wrapped joint measures the short way round."""
    limits = [(-2 * math.pi, 2 * math.pi)] + [(-math.pi, math.pi)] * 5
    robot = make_arm("wrap", UR5_DH, limits, [3.1, math.pi, 0.0, 0.0, 0.0, 0.0])
    driver = KinematicDriver(DriverContext(robot))
    driver.command_velocity(np.array([1.0, 1.0, 0, 0, 0, 0]))
    driver.step(0.1)
    state = driver.read()
    assert state.q[0] == pytest.approx(3.2 - 2 * math.pi)  # wrapped
    assert state.qdot[0] == pytest.approx(1.0)
    assert state.qdot[1] == pytest.approx(0.0)  # held at the +π limit


def test_kinematic_position_mode_moves_at_the_velocity_limit_then_holds() -> None:
    """Position commands are approached at velocity_limit·dt per step, then held exactly."""
    robot = iiwa()
    driver = KinematicDriver(DriverContext(robot, options={"interface": "position"}))
    assert driver.interface == "position"
    q0 = driver.read().q
    target = q0 + 0.5
    driver.command_position(target)
    driver.step(0.1)
    np.testing.assert_allclose(driver.read().q, q0 + robot.velocity_limit * 0.1)
    for _ in range(10):
        driver.step(0.1)
    np.testing.assert_allclose(driver.read().q, target)
    driver.stop()
    driver.step(0.1)
    np.testing.assert_allclose(driver.read().q, target)
    np.testing.assert_allclose(driver.read().qdot, 0.0)


def test_driver_options_are_checked() -> None:
    """Bad values and unknown keys are one-line ConfigErrors naming the option."""
    robot = iiwa()
    with pytest.raises(ConfigError, match=r"option 'interface': expected one of velocity"):
        KinematicDriver(DriverContext(robot, options={"interface": "torque"}))
    with pytest.raises(ConfigError, match=r"unknown option 'kp'; options: interface"):
        KinematicDriver(DriverContext(robot, options={"kp": "1"}))
    assert parse_option_pairs(["kp=400", "mode = position"]) == {"kp": "400", "mode": "position"}
    with pytest.raises(ConfigError, match="--driver-option expects KEY=VALUE, got 'kp'"):
        parse_option_pairs(["kp"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sim", "mujoco", "--driver", "kinematic"], "--sim mujoco and --driver kinematic name"),
        (["--sim", "nope"], "unknown robot driver 'nope'; known drivers: kinematic, mujoco"),
        (["--driver", "kinematic", "--driver-option", "kp=1"], "unknown option 'kp'"),
    ],
)
def test_robot_cli_refuses_bad_driver_choices_with_exit_2(
    args: list[str],
    message: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """`taskctl robot` names a driver conflict, an unknown driver or option in one line."""
    from taskctl.cli.main import main

    monkeypatch.setenv("TASKCTL_STATE_DIR", str(tmp_path))
    robot_file = Path(__file__).resolve().parents[2] / "robots" / "zrobot.dh"
    listen = ["--listen", "tcp/127.0.0.1:0"]
    assert main(["robot", str(robot_file), *args, *listen]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
