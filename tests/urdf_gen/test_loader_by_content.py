"""Robot files by content: the seed's line format under any name, a .urdf used directly."""

from __future__ import annotations

from pathlib import Path

import pytest

from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file

REPO = Path(__file__).resolve().parents[2]
SEED_FILE = REPO / "robots" / "zrobot.dh"
UR5_URDF = REPO / "robots" / "ur5_urdf" / "ur5.urdf"

TWO_JOINT_URDF = """<?xml version="1.0"?>
<robot name="{name}">
  <link name="base"/><link name="upper"/><link name="lower"/><link name="tip"/>
  <link name="camera"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1.5"/></joint>
  <joint name="camera_mount" type="fixed"><parent link="upper"/><child link="camera"/></joint>
  <joint name="elbow" type="prismatic"><parent link="upper"/><child link="lower"/>
    <origin xyz="0 0 0.3"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="1" velocity="0.5"/></joint>
  <joint name="tool" type="fixed"><parent link="lower"/><child link="tip"/></joint>
</robot>
"""


@pytest.mark.parametrize("name", ["zrobot.txt", "zrobot", "zrobot.rob"])
def test_seed_format_is_read_whatever_the_name(tmp_path: Path, name: str) -> None:
    """The seed's file under .txt, no extension or any other name parses as the .dh does."""
    path = tmp_path / name
    path.write_bytes(SEED_FILE.read_bytes())
    got, want = load_robot_file(path), load_robot_file(SEED_FILE)
    assert got.path == path
    assert (got.name, got.joints, got.end_effector, got.tasks, got.mode) == (
        want.name,
        want.joints,
        want.end_effector,
        want.tasks,
        want.mode,
    )


def test_toml_content_under_another_name_is_read_as_toml(tmp_path: Path) -> None:
    """A TOML robot file named .txt is recognised by its [robot] table."""
    toml = REPO / "robots" / "panda.toml"
    path = tmp_path / "panda.txt"
    path.write_bytes(toml.read_bytes())
    got, want = load_robot_file(path), load_robot_file(toml)
    assert (got.name, got.joints, got.tasks) == (want.name, want.joints, want.tasks)


def test_a_urdf_is_a_robot_file(tmp_path: Path) -> None:
    """A .urdf: named by <robot name>, its deepest leaf the end effector, distance + alignment."""
    path = tmp_path / "arm.urdf"
    path.write_text(TWO_JOINT_URDF.format(name="two_link"))
    rf = load_robot_file(path)
    assert rf.name == "two_link"
    assert rf.urdf == path
    assert rf.end_effector_frame == "tip"  # camera hangs below one movable joint, tip two
    assert [(t.name, t.gain) for t in rf.tasks] == [("distance", 1.0), ("alignment", 1.0)]
    assert rf.mode == "run"
    assert rf.joints == ()
    assert rf.initial_q is None


def test_the_ur5_urdf_picks_its_first_deepest_leaf(tmp_path: Path) -> None:
    """UR5: ee_link and tool0 both hang below six joints; the first in the file is taken."""
    rf = load_robot_file(UR5_URDF)
    assert rf.name == "ur5"
    assert rf.end_effector_frame == "ee_link"


def test_urdf_content_without_the_suffix_is_read_as_urdf(tmp_path: Path) -> None:
    """A URDF named without .urdf is not the seed format, so its content decides."""
    path = tmp_path / "arm"
    path.write_text(TWO_JOINT_URDF.format(name="two_link"))
    assert load_robot_file(path).urdf == path


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (TWO_JOINT_URDF.format(name="two link"), "urdf robot name"),
        ("<robot name='x'><link name='a'/></robot>", "no revolute or prismatic joint"),
        ("<robot name='x'><link", "cannot read urdf"),
        ("<?xml version='1.0'?><model/>", "expected a <robot> element"),
    ],
    ids=["bad-name", "no-joints", "not-xml", "not-robot"],
)
def test_bad_urdf_files_are_one_line_errors(tmp_path: Path, text: str, fragment: str) -> None:
    """A .urdf that cannot be a robot file: one RobotFileError naming the file."""
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(RobotFileError, match=rf"bad\.urdf: .*{fragment}") as err:
        load_robot_file(path)
    assert "\n" not in str(err.value)
