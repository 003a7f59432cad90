"""The optional per-joint `effort` key of TOML robot files: the actuator's torque limit."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from urdf_gen.emit import emit_urdf
from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file

TEMPLATE = """[robot]
name = "two"

[[joints]]
lower = -1.0
upper = 1.0
alpha = 1.5707963267948966
{first}

[[joints]]
lower = -1.0
upper = 1.0
a = 0.3
{second}
"""


def _efforts(urdf: str) -> dict[str, float]:
    root = ET.fromstring(urdf)
    return {
        j.get("name", ""): float(limit.get("effort", "nan"))
        for j in root.iter("joint")
        if (limit := j.find("limit")) is not None
    }


def test_effort_is_read_and_written_as_the_urdf_limit(tmp_path: Path) -> None:
    """`effort = 3.5` on joint 2 is its <limit effort>; joint 1 keeps the estimate."""
    without = tmp_path / "plain.toml"
    without.write_text(TEMPLATE.format(first="", second=""))
    path = tmp_path / "two.toml"
    path.write_text(TEMPLATE.format(first="", second="effort = 3.5"))
    rf = load_robot_file(path)
    assert rf.joints[0].effort_limit is None and rf.joints[1].effort_limit == 3.5
    estimated = _efforts(emit_urdf(load_robot_file(without)))
    given = _efforts(emit_urdf(rf))
    assert given["joint2"] == 3.5 != estimated["joint2"]
    assert given["joint1"] == estimated["joint1"]


@pytest.mark.parametrize(("value", "shown"), [("0.0", "0.0"), ("-3", "-3"), ('"strong"', "")])
def test_a_bad_effort_names_its_line(tmp_path: Path, value: str, shown: str) -> None:
    """Zero, negative or non-numbers: one line naming the file, the line and the key."""
    path = tmp_path / "two.toml"
    path.write_text(TEMPLATE.format(first=f"effort = {value}", second=""))
    with pytest.raises(RobotFileError, match=r"two\.toml:8: joint 1: effort") as info:
        load_robot_file(path)
    assert "\n" not in str(info.value) and shown in str(info.value)
