"""URDF input: the robot's <collision> elements become its collision model (no DH capsules)."""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from taskctl.control.collision import build_collision_limit, obstacles_from_list
from taskctl.model.robot_model import load_robot

LIMIT = '<limit lower="-3" upper="3" velocity="2" effort="10"/>'
URDF = f"""<?xml version="1.0"?>
<robot name="tri">
  <link name="base"/>
  <link name="l1">
    <collision><origin xyz="0 0 0.15"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry></collision>
  </link>
  <link name="l2">
    <collision><origin xyz="0.2 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="l3">
    <collision><origin xyz="0.1 0 0" rpy="0 0 0.5"/>
      <geometry><box size="0.2 0.06 0.04"/></geometry></collision>
  </link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>{LIMIT}</joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <joint name="jt" type="fixed"><parent link="l3"/><child link="tool"/>
    <origin xyz="0.2 0 0"/></joint>
</robot>
"""

TOML = """[robot]
name = "tri"
mode = "sim"
urdf = "tri.urdf"
end_effector = "tool"

[[tasks]]
name = "distance"
gain = 1.0

[collision]
radius = 0.5
"""


def test_urdf_collision_elements_are_the_collision_model(tmp_path: Path) -> None:
    """Each <collision> is one part on its link, with its shape, size and origin.

    The file's capsule radius is not used; adjacent links are not paired; a link–obstacle
    distance equals the hand-computed one at q = 0.
    """
    (tmp_path / "tri.urdf").write_text(URDF)
    (tmp_path / "tri.toml").write_text(TOML)
    robot, rf = load_robot(tmp_path / "tri.toml")
    limit = build_collision_limit(robot, rf)
    cm = limit.collision_model
    assert [p.link for p in cm.parts] == ["l1", "l2", "l3"]
    cylinder, sphere, box = (p.shape for p in cm.parts)
    assert isinstance(cylinder, coal.Cylinder)
    assert (cylinder.radius, cylinder.halfLength) == pytest.approx((0.04, 0.15))
    assert isinstance(sphere, coal.Sphere) and sphere.radius == pytest.approx(0.05)
    assert isinstance(box, coal.Box)
    np.testing.assert_allclose(box.halfSide, [0.1, 0.03, 0.02])
    np.testing.assert_allclose(cm.parts[0].placement.translation, [0, 0, 0.15])
    np.testing.assert_allclose(cm.parts[1].placement.translation, [0.2, 0, 0])
    yaw = pin.rpy.rpyToMatrix(0.0, 0.0, 0.5)
    np.testing.assert_allclose(cm.parts[2].placement.rotation, yaw, atol=1e-12)
    assert [cm.pair_names(k) for k in range(len(cm.pairs))] == [("l1", "l3")]

    ball = {"name": "ball", "shape": "sphere", "position": [0.2, 0.0, 0.6], "radius": 0.1}
    limit.set_obstacles(obstacles_from_list([ball]))
    cm = limit.collision_model
    names = [cm.pair_names(k) for k in range(len(cm.pairs))]
    k = names.index(("l2", "ball"))
    data = robot.model.createData()
    q = np.zeros(robot.nq)
    pin.framesForwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, cm.geometry, cm.data)
    got = pin.computeDistance(cm.geometry, cm.data, k).min_distance
    # at q = 0 the sphere's centre is at (0.2, 0, 0.3): 0.3 m below the ball's, radii 0.05 + 0.1
    assert got == pytest.approx(0.3 - 0.05 - 0.1, abs=1e-9)
