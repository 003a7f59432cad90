"""`taskctl robot`'s ROS 2 flags become the ros2 driver's options (the issue's flag list)."""

from __future__ import annotations

import pytest

from taskctl.cli.main import build_parser
from taskctl.cli.ros2_flags import ros2_driver_options
from taskctl.errors import ConfigError


def _options(*argv: str) -> list[str]:
    args = build_parser().parse_args(["robot", "arm.toml", *argv])
    return ros2_driver_options(args, args.driver or "kinematic")


def test_every_ros2_flag_becomes_its_driver_option() -> None:
    """Each flag of the issue, --ros-router twice (joined), and --ros-zenoh-config."""
    got = _options(
        "--driver", "ros2", "--joint-states", "/arm/joint_states",
        "--command-topic", "/forward_position_controller/commands", "--interface", "position",
        "--domain-id", "7", "--distro", "humble", "--ros-router", "tcp/10.0.0.2:7447",
        "--ros-router", "tls/robot:7447", "--ros-zenoh-config", "ros.json5",
    )  # fmt: skip
    assert got == [
        "joint_states=/arm/joint_states",
        "command_topic=/forward_position_controller/commands",
        "interface=position",
        "domain_id=7",
        "distro=humble",
        "router=tcp/10.0.0.2:7447,tls/robot:7447",
        "zenoh_config=ros.json5",
    ]


def test_flags_not_given_leave_the_robot_files_table_alone() -> None:
    """No ROS 2 flag: no option, so the [ros2] table (or the default) decides."""
    assert _options("--driver", "ros2") == []


@pytest.mark.parametrize(
    "argv",
    [("--distro", "humble"), ("--ros-router", "tcp/1.2.3.4:7447"), ("--domain-id", "3")],
)
def test_ros2_flags_with_another_driver_are_refused(argv: tuple[str, str]) -> None:
    """A ROS 2 setting without --driver ros2 is a mistake, named in one line."""
    with pytest.raises(ConfigError, match=r"is a setting of --driver ros2, not of kinematic"):
        _options(*argv)
