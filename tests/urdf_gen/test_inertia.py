"""Inertials: shapes against integration, combination, checks, the estimate and TOML input."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from urdf_gen.cli import main as urdf_gen_main
from urdf_gen.dh import dh_transform
from urdf_gen.emit import emit_urdf, inertial_note
from urdf_gen.errors import RobotFileError
from urdf_gen.inertia import (
    ESTIMATE_DENSITY,
    Inertial,
    box,
    combine,
    cylinder,
    inertial_problem,
    transformed,
)
from urdf_gen.loader import load_robot_file

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _rot_x(angle: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def test_cylinder_matches_numerical_integration() -> None:
    """A solid cylinder's mass and inertia equal a midpoint-rule integral of ρ·(|r|²E − r rᵀ)."""
    radius, length, density = 0.05, 0.3, 1500.0
    n = 60
    rs = (np.arange(n) + 0.5) / n * radius
    phis = (np.arange(n) + 0.5) / n * 2 * math.pi
    zs = (np.arange(n) + 0.5) / n * length - length / 2
    R, P, Z = np.meshgrid(rs, phis, zs, indexing="ij")
    dV = R * (radius / n) * (2 * math.pi / n) * (length / n)
    x, y, z = R * np.cos(P), R * np.sin(P), Z
    mass = density * dV.sum()
    ixx = density * ((y**2 + z**2) * dV).sum()
    izz = density * ((x**2 + y**2) * dV).sum()
    got = cylinder(radius, length, density, np.eye(4))
    assert got.mass == pytest.approx(mass, rel=1e-9)
    assert got.inertia[0] == pytest.approx(ixx, rel=1e-3)
    assert got.inertia[1] == pytest.approx(ixx, rel=1e-3)
    assert got.inertia[2] == pytest.approx(izz, rel=1e-3)


def test_two_half_boxes_combine_into_the_whole_box() -> None:
    """Combining (parallel axis) two halves placed side by side equals the whole box."""
    half = (0.1, 0.2, 0.3)
    left = np.eye(4)
    left[:3, 3] = [-0.05, 0.0, 0.0]
    right = np.eye(4)
    right[:3, 3] = [0.05, 0.0, 0.0]
    whole = box((0.2, 0.2, 0.3), 1000.0, np.eye(4))
    both = combine([box(half, 1000.0, left), box(half, 1000.0, right)])
    assert both.mass == pytest.approx(whole.mass)
    np.testing.assert_allclose(both.com, 0.0, atol=1e-15)
    np.testing.assert_allclose(both.matrix(), whole.matrix(), rtol=1e-12)


def test_transformed_rotates_and_moves_and_inverts() -> None:
    """A 90° turn about x swaps iyy and izz and moves the com; the inverse restores it."""
    body = box((0.1, 0.2, 0.4), 800.0, np.eye(4))
    T = _rot_x(math.pi / 2)
    T[:3, 3] = [1.0, 2.0, 3.0]
    moved = transformed(body, T)
    np.testing.assert_allclose(moved.com, [1.0, 2.0, 3.0])
    assert moved.inertia[1] == pytest.approx(body.inertia[2])
    assert moved.inertia[2] == pytest.approx(body.inertia[1])
    back = transformed(moved, np.linalg.inv(T))
    np.testing.assert_allclose(back.matrix(), body.matrix(), atol=1e-15)
    np.testing.assert_allclose(back.com, 0.0, atol=1e-15)


def test_inertial_problem_names_what_is_not_physical() -> None:
    """Mass ≤ 0, an indefinite tensor and a triangle violation are named; a box passes."""
    assert inertial_problem(1.0, box((0.1, 0.2, 0.3), 1.0, np.eye(4)).inertia) is None
    assert "mass must be > 0" in str(inertial_problem(0.0, (1, 1, 1, 0, 0, 0)))
    assert "not positive definite" in str(inertial_problem(1.0, (1, 1, -1, 0, 0, 0)))
    assert "not positive definite" in str(inertial_problem(1.0, (1, 1, 1, 2, 0, 0)))
    assert "triangle inequality" in str(inertial_problem(1.0, (0.1, 0.1, 0.3, 0, 0, 0)))


def _visual_volume(visual: ET.Element) -> float:
    cyl = visual.find("geometry/cylinder")
    if cyl is not None:
        return math.pi * float(cyl.get("radius", "nan")) ** 2 * float(cyl.get("length", "nan"))
    size = [float(v) for v in visual.find("geometry/box").get("size", "").split()]  # type: ignore[union-attr]
    return size[0] * size[1] * size[2]


def test_dh_file_gets_the_visual_estimate_and_a_note() -> None:
    """ur5.dh: each moving body weighs ρ × the volume of its visuals; a note says so."""
    rf = load_robot_file(ROBOTS / "ur5.dh")
    text = emit_urdf(rf)
    root = ET.fromstring(text)
    volume = {
        link.get("name"): sum(_visual_volume(v) for v in link.iter("visual"))
        for link in root.iter("link")
    }
    model = pin.buildModelFromXML(text)
    for i in range(1, 7):
        expected = ESTIMATE_DENSITY * (volume[f"link{i}_motion"] + volume[f"link{i}"])
        assert model.inertias[i].mass == pytest.approx(expected, rel=1e-12)
    note = inertial_note(rf)
    assert note is not None and "ur5.dh: no inertial given for any joint" in note


GIVEN = """[robot]
name = "two"

[[joints]]
d = 0.3
alpha = 1.5707963267948966
lower = -3.0
upper = 3.0

[[joints]]
a = 0.4
lower = -3.0
upper = 3.0
mass = 2.5
com = [-0.2, 0.0, 0.01]
inertia = {inertia}
"""


def test_toml_inertial_is_written_on_its_link_and_is_the_whole_body(tmp_path: Path) -> None:
    """A given inertial sits on link2; Pinocchio's body 2 is exactly it, placed by the DH Post."""
    path = tmp_path / "two.toml"
    path.write_text(GIVEN.format(inertia="[0.01, 0.04, 0.04, 0.0, 0.001, 0.0]"), "utf-8")
    rf = load_robot_file(path)
    text = emit_urdf(rf)
    link2 = next(link for link in ET.fromstring(text).iter("link") if link.get("name") == "link2")
    assert float(link2.find("inertial/mass").get("value", "nan")) == 2.5  # type: ignore[union-attr]
    body = pin.buildModelFromXML(text).inertias[2]
    post = dh_transform(0.0, 0.0, 0.4, 0.0)  # joint 2's frame to link2: Tx(a)
    expected = transformed(Inertial(2.5, (-0.2, 0.0, 0.01), (0.01, 0.04, 0.04, 0, 0.001, 0)), post)
    assert body.mass == pytest.approx(2.5)
    np.testing.assert_allclose(body.lever, expected.com, atol=1e-12)
    np.testing.assert_allclose(body.inertia, expected.matrix(), atol=1e-12)
    note = inertial_note(rf)
    assert note is not None and "no inertial given for joints joint1:" in note


@pytest.mark.parametrize(
    ("inertia", "message"),
    [
        ("[0.01, 0.01, 0.05, 0.0, 0.0, 0.0]", "inertia violates the triangle inequality"),
        ("[0.01, 0.01, 0.01, 0.02, 0.0, 0.0]", "inertia is not positive definite"),
        ("[0.01, 0.01]", "inertia .* must be 6 finite numbers"),
    ],
)
def test_invalid_toml_inertial_exits_2_with_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], inertia: str, message: str
) -> None:
    """A non-physical inertia is refused at the line of its `inertia` key, exit code 2."""
    path = tmp_path / "bad.toml"
    path.write_text(GIVEN.format(inertia=inertia), "utf-8")
    with pytest.raises(RobotFileError, match=rf"bad\.toml:16: joint 2: {message}"):
        load_robot_file(path)
    assert urdf_gen_main([str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml:16: joint 2:" in err[0]


def test_mass_without_inertia_is_refused(tmp_path: Path) -> None:
    """Mass and inertia come together: mass alone names the missing key at the mass line."""
    path = tmp_path / "half.toml"
    text = GIVEN.format(inertia="[0.01, 0.04, 0.04, 0.0, 0.001, 0.0]")
    path.write_text(text.replace("inertia = [0.01, 0.04, 0.04, 0.0, 0.001, 0.0]\n", ""), "utf-8")
    with pytest.raises(RobotFileError, match=r"half\.toml:14: joint 2: 'inertia' is missing"):
        load_robot_file(path)
