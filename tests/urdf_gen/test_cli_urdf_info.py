"""`taskctl urdf`, `taskctl info --json` and `urdf-gen` on the shipped robots."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from taskctl.cli.main import main
from urdf_gen.cli import main as urdf_gen_main
from urdf_gen.emit import emit_urdf
from urdf_gen.loader import load_robot_file


def test_urdf_to_stdout_is_the_emitted_urdf(
    zrobot_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`taskctl urdf zrobot.dh` prints exactly emit_urdf's text, and it loads in Pinocchio."""
    assert main(["urdf", str(zrobot_path)]) == 0
    out = capsys.readouterr().out
    assert out == emit_urdf(load_robot_file(zrobot_path))
    assert pin.buildModelFromXML(out).nq == 3


def test_urdf_to_file(
    zrobot_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`taskctl urdf -o out.urdf` writes the URDF there and nothing to stdout."""
    out = tmp_path / "out.urdf"
    assert main(["urdf", str(zrobot_path), "-o", str(out)]) == 0
    assert capsys.readouterr().out == ""
    root = ET.fromstring(out.read_text())
    assert root.get("name") == "zrobot"
    assert [j.get("name") for j in root.iter("joint") if j.get("type") != "fixed"] == [
        "joint1",
        "joint2",
        "joint3",
    ]


def test_urdf_gen_matches_taskctl_urdf(
    robots_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`urdf-gen panda.toml -o` writes the same URDF as `taskctl urdf panda.toml`."""
    path = robots_dir / "panda.toml"
    assert urdf_gen_main([str(path), "-o", str(tmp_path / "a.urdf")]) == 0
    assert main(["urdf", str(path)]) == 0
    assert capsys.readouterr().out == (tmp_path / "a.urdf").read_text()


def test_urdf_gen_bad_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`urdf-gen` reports a bad file in one line and exits 2."""
    path = tmp_path / "bad.dh"
    path.write_text("0\n")
    assert urdf_gen_main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("urdf-gen: error: ") and "bad.dh:1: " in err
    assert err.count("\n") == 1


def test_info_json_describes_the_seed(
    zrobot_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`taskctl info --json` gives joints, limits, tasks, mode and the initial EE pose."""
    assert main(["info", "--json", str(zrobot_path)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["name"] == "zrobot" and info["mode"] == "sim" and info["nq"] == 3
    assert [j["type"] for j in info["joints"]] == ["revolute"] * 3
    assert [(j["lower"], j["upper"]) for j in info["joints"]] == [(-3.14, 3.14), (-3, 3), (-3, 3)]
    assert info["tasks"] == [{"name": "distance", "gain": 1.0, "weight": 1.0}]
    # Seed at q0 = (1.5708, 0, 0): the arm (0.15 + 0.21 m) points along +y at height 0.08 m.
    ee = info["end_effector"]
    np.testing.assert_allclose(ee["xyz"], [0.0, 0.36, 0.08], atol=1e-5)
    T = np.array(ee["matrix"])
    np.testing.assert_allclose(T[:3, 3], ee["xyz"], atol=0)
    R = pin.rpy.rpyToMatrix(*ee["rpy"])
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)


def test_info_text_lists_joints_and_tasks(
    robots_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The text form names every joint, the velocity limits and the tasks with gains."""
    assert main(["info", str(robots_dir / "panda.toml")]) == 0
    out = capsys.readouterr().out
    for i in range(1, 8):
        assert f"panda_joint{i}" in out
    assert "2.61 rad/s" in out and "posture (gain 0.1)" in out and "'tcp'" in out


def test_info_urdf_input(robots_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """URDF input: joint names and velocity limits come from the URDF, q0 from the TOML."""
    assert main(["info", "--json", str(robots_dir / "ur5_urdf.toml")]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["source"] == "urdf" and info["end_effector"]["frame"] == "tool0"
    assert info["joints"][0]["name"] == "shoulder_pan_joint"
    assert info["joints"][3]["velocity_limit"] == 3.2
    assert [j["initial"] for j in info["joints"]] == [0.3, -1.2, 1.4, -1.8, -1.4, 0.5]
