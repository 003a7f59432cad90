"""`taskctl robot` flags of the ros2 driver, turned into its driver options.

Each flag given overrides the robot file's `[ros2]` key of the same meaning and any
`--driver-option` of the same key; flags not given leave both alone (see
taskctl.robot.drivers.ros2 for the defaults).
"""

from __future__ import annotations

import argparse

from taskctl.errors import ConfigError

FLAG_OPTIONS: tuple[tuple[str, str], ...] = (
    ("joint_states", "joint_states"),
    ("command_topic", "command_topic"),
    ("interface", "interface"),
    ("domain_id", "domain_id"),
    ("distro", "distro"),
    ("ros_router", "router"),
    ("ros_zenoh_config", "zenoh_config"),
)
"""argparse destination → ros2 driver option."""


def add_ros2_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ROS 2 flags (used with --driver ros2) to `parser`."""
    group = parser.add_argument_group(
        "ROS 2 arm (--driver ros2, rmw_zenoh; default: the robot file's [ros2] table)"
    )
    group.add_argument(
        "--joint-states",
        metavar="TOPIC",
        help="sensor_msgs/msg/JointState in (default /joint_states)",
    )
    group.add_argument(
        "--command-topic",
        metavar="TOPIC",
        help="std_msgs/msg/Float64MultiArray out, a forward_command_controller's input "
        "(default /forward_velocity_controller/commands)",
    )
    group.add_argument(
        "--interface",
        choices=("velocity", "position"),
        help="what the commands are: joint velocities or positions (default velocity)",
    )
    group.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID (default 0)")
    group.add_argument(
        "--distro",
        metavar="NAME",
        help="the robot's ROS 2 distribution: humble, jazzy, kilted, lyrical, rolling "
        "(default jazzy; Humble's keys carry no type hash)",
    )
    group.add_argument(
        "--ros-router",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint of the robot's rmw_zenohd (repeatable; default tcp/127.0.0.1:7447)",
    )
    group.add_argument(
        "--ros-zenoh-config",
        metavar="FILE",
        help="a Zenoh JSON5 file for the ROS 2 session (TLS, ...)",
    )


def ros2_driver_options(args: argparse.Namespace, driver: str) -> list[str]:
    """`KEY=VALUE` driver options for the ROS 2 flags given in `args`.

    --interface goes to any driver; the others only with --driver ros2 (ConfigError else).
    """
    out: list[str] = []
    for dest, option in FLAG_OPTIONS:
        value = getattr(args, dest, None)
        if value is None:
            continue
        if driver != "ros2" and option != "interface":
            flag = "--" + dest.replace("_", "-")
            raise ConfigError(f"{flag} is a setting of --driver ros2, not of {driver}")
        out.append(f"{option}={','.join(value) if isinstance(value, list) else value}")
    return out
