"""The optional per-joint `acceleration` key of TOML robot files."""

from __future__ import annotations

from pathlib import Path

import pytest

from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file

TEMPLATE = """[robot]
name = "two"

[[joints]]
lower = -1.0
upper = 1.0
{first}

[[joints]]
lower = -1.0
upper = 1.0
a = 0.3
"""


def test_acceleration_is_read_per_joint(tmp_path: Path) -> None:
    """`acceleration = 7.5` on joint 1 gives 7.5 rad/s²; joint 2 without it gives None."""
    path = tmp_path / "two.toml"
    path.write_text(TEMPLATE.format(first="acceleration = 7.5"))
    joints = load_robot_file(path).joints
    assert joints[0].acceleration_limit == 7.5 and joints[1].acceleration_limit is None


@pytest.mark.parametrize("value", ["0.0", "-3", '"fast"'])
def test_a_bad_acceleration_names_its_line(tmp_path: Path, value: str) -> None:
    """Zero, negative or non-numbers: one line naming the file and the line of the key."""
    path = tmp_path / "two.toml"
    path.write_text(TEMPLATE.format(first=f"acceleration = {value}"))
    with pytest.raises(RobotFileError, match=r"two\.toml:7: joint 1: acceleration"):
        load_robot_file(path)
