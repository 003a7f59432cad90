"""Property: random DH tables → URDF → Pinocchio and yourdfpy reproduce the DH product."""

from __future__ import annotations

import io
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yourdfpy
from _dh_reference import Rz, Tz, dh_frames, origin
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from urdf_gen.emit import emit_urdf
from urdf_gen.robot_file import DhParameters, JointSpec, JointType, Matrix4, RobotFile

TOL = 1e-9
angles = st.floats(-math.pi, math.pi, allow_nan=False)
lengths = st.floats(-1.0, 1.0, allow_nan=False)


def _matrix4(T: NDArray[np.float64]) -> Matrix4:
    return tuple((float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in T)


@st.composite
def placements(draw: st.DrawFn) -> Matrix4 | None:
    """An optional base or tool transform from xyz + rpy."""
    if not draw(st.booleans()):
        return None
    xyz = draw(st.tuples(lengths, lengths, lengths))
    rpy = draw(st.tuples(angles, angles, angles))
    return _matrix4(origin(xyz, rpy))


@st.composite
def robot_files(draw: st.DrawFn) -> tuple[RobotFile, list[list[float]]]:
    """A random DH robot (1-8 joints, both conventions) and 3 in-limit configurations."""
    n = draw(st.integers(1, 8))
    joints = []
    for i in range(n):
        kind: JointType = draw(st.sampled_from(["revolute", "prismatic"]))
        row = DhParameters(draw(angles), draw(lengths), draw(lengths), draw(angles))
        lower = draw(st.floats(-3.0, 0.0))
        upper = draw(st.floats(0.0, 3.0))
        if kind == "revolute":
            row = DhParameters(0.0, row.d, row.a, row.alpha)
        else:
            row = DhParameters(row.theta, 0.0, row.a, row.alpha)
        joints.append(JointSpec(f"j{i + 1}", kind, row, lower, upper))
    rf = RobotFile(
        path=Path("random.toml"),
        name="random",
        joints=tuple(joints),
        end_effector=DhParameters(draw(angles), draw(lengths), draw(lengths), draw(angles)),
        tasks=(),
        mode="run",
        convention=draw(st.sampled_from(["standard", "modified"])),
        base=draw(placements()),
        tool=draw(placements()),
    )
    qs = [[draw(st.floats(j.lower, j.upper, allow_nan=False)) for j in joints] for _ in range(3)]
    return rf, qs


def _yourdfpy_pose(
    by_child: dict[str, Any], link: str, root: str, q: dict[str, float]
) -> NDArray[np.float64]:
    """Pose of `link` in `root`: product of yourdfpy's parsed origins and joint motions."""
    T = np.eye(4)
    while link != root:
        joint = by_child[link]
        motion = np.eye(4)
        if joint.type != "fixed":
            np.testing.assert_array_equal(joint.axis, [0.0, 0.0, 1.0])
            motion = Rz(q[joint.name]) if joint.type == "revolute" else Tz(q[joint.name])
        T = joint.origin @ motion @ T
        link = joint.parent
    return T


@settings(max_examples=50, deadline=None)
@given(robot_files())
def test_urdf_round_trip_is_exact(case: tuple[RobotFile, list[list[float]]]) -> None:
    """Pinocchio and yourdfpy on the emitted URDF give every DH frame and the EE to 1e-9."""
    rf, qs = case
    text = emit_urdf(rf)
    model = pin.buildModelFromXML(text)
    data = model.createData()
    assert model.nq == rf.n_joints
    assert [model.names[i] for i in range(1, model.njoints)] == [j.name for j in rf.joints]
    # yourdfpy parses; the chain is composed here (its trimesh scene graph skips updates
    # smaller than ~1e-8, too coarse for this test).
    parsed = yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=False, load_meshes=False)
    root = "world" if rf.base is not None else "base_link"
    by_child = {j.child: j for j in parsed.robot.joints}
    assert [link.name for link in parsed.robot.links if link.name not in by_child] == [root]
    frames = [f"link{i}" for i in range(1, rf.n_joints + 1)] + ["ee_link"]
    for q in qs:
        frames_expected, ee_expected = dh_frames(rf, q)
        expected = [*frames_expected, ee_expected]
        pin.framesForwardKinematics(model, data, np.array(q))
        values = {j.name: qi for j, qi in zip(rf.joints, q, strict=True)}
        for name, T in zip(frames, expected, strict=True):
            by_pin = data.oMf[model.getFrameId(name)].homogeneous
            np.testing.assert_allclose(by_pin, T, rtol=0, atol=TOL, err_msg=name)
            by_yourdfpy = _yourdfpy_pose(by_child, name, root, values)
            np.testing.assert_allclose(by_yourdfpy, T, rtol=0, atol=TOL, err_msg=name)


@settings(max_examples=50, deadline=None)
@given(robot_files())
def test_urdf_is_one_chain_with_one_leaf_and_valid_inertials(
    case: tuple[RobotFile, list[list[float]]],
) -> None:
    """Each link has one parent (root excepted), ee is the only leaf, every moving body weighs.

    Every <inertial> written has mass > 0 and a positive-definite inertia; Pinocchio's body
    of every movable joint (its links merged) has mass > 0 and a positive-definite inertia.
    """
    rf, _ = case
    text = emit_urdf(rf)
    root = ET.fromstring(text)
    links = [link.get("name") for link in root.iter("link")]
    parents = {j.find("parent").get("link") for j in root.iter("joint")}  # type: ignore[union-attr]
    children = [j.find("child").get("link") for j in root.iter("joint")]  # type: ignore[union-attr]
    assert len(children) == len(set(children)) == len(links) - 1
    assert [name for name in links if name not in parents] == ["ee_link"]
    assert {j.get("type") for j in root.iter("joint")} <= {"revolute", "prismatic", "fixed"}
    for inertial in root.iter("inertial"):
        mass = float(inertial.find("mass").get("value"))  # type: ignore[union-attr, arg-type]
        inertia = inertial.find("inertia")
        assert mass > 0 and inertia is not None
        inertia_matrix = np.array(
            [
                [float(inertia.get(f"i{a}{b}" if a <= b else f"i{b}{a}", "nan")) for b in "xyz"]
                for a in "xyz"
            ]
        )
        assert np.all(np.linalg.eigvalsh(inertia_matrix) > 0)
    model = pin.buildModelFromXML(text)
    for body in list(model.inertias)[1:]:
        assert body.mass > 0
        assert np.all(np.linalg.eigvalsh(body.inertia) > 0)
