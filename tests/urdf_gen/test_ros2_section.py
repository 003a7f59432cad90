"""The TOML `[ros2]` table: parsed settings, and one-line file:line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file
from urdf_gen.ros2_section import Ros2Section

ARM = """
[robot]
name = "two"

[[joints]]
name = "a"
lower = -3
upper = 3

[[joints]]
name = "b"
lower = -3
upper = 3
"""


def _write(tmp_path: Path, ros2: str) -> Path:
    path = tmp_path / "two.toml"
    path.write_text(ARM + "\n[ros2]\n" + ros2, encoding="utf-8")
    return path


def test_ros2_table_is_parsed(tmp_path: Path) -> None:
    """Every key lands in Ros2Section; a relative zenoh_config is relative to the file."""
    path = _write(
        tmp_path,
        'joint_names = ["shoulder", "elbow"]\njoint_states = "/arm/joint_states"\n'
        'command_topic = "/forward_position_controller/commands"\ninterface = "position"\n'
        'domain_id = 3\ndistro = "humble"\nrouter = ["tcp/10.0.0.2:7447"]\n'
        'zenoh_config = "zenoh.json5"\nnode_name = "planner"\nstale_ms = 50\n',
    )
    assert load_robot_file(path).ros2 == Ros2Section(
        joint_names=("shoulder", "elbow"),
        joint_states="/arm/joint_states",
        command_topic="/forward_position_controller/commands",
        interface="position",
        domain_id=3,
        distro="humble",
        router=("tcp/10.0.0.2:7447",),
        zenoh_config=str(tmp_path / "zenoh.json5"),
        node_name="planner",
        stale_ms=50.0,
    )


def test_no_ros2_table_is_none(tmp_path: Path) -> None:
    """Without [ros2] the field is None (the driver's defaults apply)."""
    path = tmp_path / "two.toml"
    path.write_text(ARM, encoding="utf-8")
    assert load_robot_file(path).ros2 is None


@pytest.mark.parametrize(
    ("body", "line", "message"),
    [
        ('joint_names = ["a"]\n', 16, "joint_names has 1 names for 2 joints"),
        ('joint_names = ["a", "a"]\n', 16, "joint_names repeats a name"),
        ('interface = "torque"\n', 16, "interface must be velocity or position"),
        ("domain_id = 300\n", 16, r"domain_id must be an integer in \[0, 232\]"),
        ("stale_ms = 0\n", 16, "stale_ms must be a positive number of ms"),
        ("router = []\n", 16, "router must be a list of non-empty strings"),
        ('topic = "/x"\n', 16, "unknown key 'topic'"),
    ],
)
def test_bad_ros2_keys_name_file_and_line(
    tmp_path: Path, body: str, line: int, message: str
) -> None:
    """Each bad key is one RobotFileError at its own line."""
    path = _write(tmp_path, body)
    with pytest.raises(RobotFileError, match=rf"two\.toml:{line}: .*{message}"):
        load_robot_file(path)
