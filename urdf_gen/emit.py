"""RobotFile (DH table) to URDF text: one serial chain whose link frames are the DH frames.

Naming contract (other modules and tests rely on it):

- `base_link` is DH frame 0. With a base transform the root is `world`, joined to `base_link`
  by the fixed joint `base_joint`; without one `base_link` is the root.
- `link{i}` (i = 1..n) is exactly DH frame i.
- Movable joint i is named from the robot file (default `joint{i}`), in chain order, type
  revolute or prismatic (never continuous), with <limit lower upper effort velocity>.
- Standard DH: ^{i-1}T_i = Rz(θ)Tz(d)Tx(a)Rx(α) is split as Motion(q)·Post. Joint i moves
  `link{i}_motion` relative to `link{i-1}` (origin identity, axis z: Rz(q) for revolute, Tz(q)
  for prismatic); the fixed joint `joint{i}_fixed` carries Post (Tz(d)Tx(a)Rx(α) for revolute,
  Rz(θ)Tx(a)Rx(α) for prismatic) from `link{i}_motion` to `link{i}`.
- Modified (Craig) DH: joint i's origin is Rx(α)Tx(a)Tz(d) (revolute) or Rx(α)Tx(a)Rz(θ)
  (prismatic) from `link{i-1}`, motion about z, child `link{i}` directly.
- The end effector is the leaf link rf.end_effector_frame (default `ee_link`), fixed to
  `link{n}` by `ee_joint` with origin = end-effector DH transform (same convention) · tool.

Floats are written with repr(), so the URDF reproduces the transforms to the last bit of the
xyz/rpy values. Visuals are simple: a cylinder along each joint axis and a cylinder along
each segment between successive frame origins. Inertials (urdf_gen.inertia): a DH link given
one in the robot file gets it on `link{i}` (then nothing else of that moving body weighs);
every other link that draws a visual gets the estimate of its visuals, solid at
ESTIMATE_DENSITY, so each moving body has mass and inertia for a dynamics engine.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from urdf_gen.dh import dh_transform, modified_dh_transform, rpy_from_rotation
from urdf_gen.errors import UrdfGenError
from urdf_gen.inertia import ESTIMATE_DENSITY, Inertial, box, combine, cylinder
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]

DEFAULT_VELOCITY = 2.0
"""Velocity limit [rad/s or m/s] written when the robot file gives none."""
EFFORT_MARGIN = 2.0
"""<limit effort> [N·m or N] = EFFORT_MARGIN × the joint's gravity bound (see effort_limits);
the controller does not use it, the MuJoCo robot takes it as the joint's torque limit."""
MIN_EFFORT = 10.0
"""The smallest <limit effort> written [N·m or N]: a wrist with little to hold still drives its
rotor inertia, damping and friction (armature 0.1 kg·m² at 20 rad/s² alone takes 2 N·m)."""
GRAVITY = 9.81


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of the emitted chain: parent → child with a fixed origin, motion about z."""

    name: str
    type: str
    """'revolute', 'prismatic' or 'fixed'."""
    parent: str
    child: str
    origin: FloatArray
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = DEFAULT_VELOCITY


def chain(rf: RobotFile) -> tuple[list[str], list[UrdfJoint]]:
    """Return the links (root first) and joints (chain order) of the URDF for `rf`."""
    if rf.urdf is not None:
        raise UrdfGenError(f"{rf.path}: is urdf input ({rf.urdf}); there is no dh table to emit")
    links: list[str] = []
    joints: list[UrdfJoint] = []
    if rf.base is not None:
        links.append("world")
        joints.append(UrdfJoint("base_joint", "fixed", "world", "base_link", np.array(rf.base)))
    links.append("base_link")
    parent = "base_link"
    for i, spec in enumerate(rf.joints, start=1):
        dh = spec.dh
        velocity = DEFAULT_VELOCITY if spec.velocity_limit is None else spec.velocity_limit
        limits = {"lower": spec.lower, "upper": spec.upper, "velocity": velocity}
        link = f"link{i}"
        if rf.convention == "standard":
            motion = f"link{i}_motion"
            if spec.type == "revolute":
                post = dh_transform(0.0, dh.d, dh.a, dh.alpha)
            else:
                post = dh_transform(dh.theta, 0.0, dh.a, dh.alpha)
            joints.append(UrdfJoint(spec.name, spec.type, parent, motion, np.eye(4), **limits))
            joints.append(UrdfJoint(f"joint{i}_fixed", "fixed", motion, link, post))
            links += [motion, link]
        else:
            if spec.type == "revolute":
                origin = modified_dh_transform(0.0, dh.d, dh.a, dh.alpha)
            else:
                origin = modified_dh_transform(dh.theta, 0.0, dh.a, dh.alpha)
            joints.append(UrdfJoint(spec.name, spec.type, parent, link, origin, **limits))
            links.append(link)
        parent = link
    ee = rf.end_effector
    transform = dh_transform if rf.convention == "standard" else modified_dh_transform
    ee_origin = transform(ee.theta, ee.d, ee.a, ee.alpha)
    if rf.tool is not None:
        ee_origin = ee_origin @ np.array(rf.tool)
    joints.append(UrdfJoint("ee_joint", "fixed", parent, rf.end_effector_frame, ee_origin))
    links.append(rf.end_effector_frame)
    return links, joints


SEGMENT_RADIUS_RANGE = (0.005, 0.04)
"""Smallest and largest radius [m] of the drawn segments (and of the default capsules)."""


def segment_radius(reach: float) -> float:
    """Radius [m] of the drawn segments of an arm whose segments add up to `reach` [m].

    reach/40, clamped to SEGMENT_RADIUS_RANGE; taskctl's default collision capsules use it too,
    so that the capsules are the segments the viewer shows.
    """
    low, high = SEGMENT_RADIUS_RANGE
    return min(max(reach / 40.0, low), high)


def emit_urdf(rf: RobotFile) -> str:
    """Return the URDF (XML text) of the DH robot `rf`; see the module docstring for names."""
    links, joints = chain(rf)
    radius = segment_radius(sum(float(np.linalg.norm(j.origin[:3, 3])) for j in joints))

    robot = ET.Element("robot", name=rf.name)
    for name, rgba in (("joint", "0.9 0.5 0.1 1"), ("segment", "0.6 0.6 0.65 1")):
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=rgba)
    link_elements = {}
    parts: dict[str, list[Inertial]] = {}
    for name in links:
        link_elements[name] = ET.SubElement(robot, "link", name=name)
        parts[name] = []
    for joint in joints:
        offset = joint.origin[:3, 3]
        if float(np.linalg.norm(offset)) > 1e-6:
            parts[joint.parent].append(_segment(link_elements[joint.parent], offset, radius))
        if joint.type != "fixed":
            parts[joint.child].append(
                _joint_cylinder(link_elements[joint.child], radius, joint.type)
            )
    inertials = link_inertials(rf, parts)
    for name, inertial in inertials.items():
        _inertial(link_elements[name], inertial)
    efforts = effort_limits(joints, inertials)
    efforts.update({j.name: j.effort_limit for j in rf.joints if j.effort_limit is not None})
    for joint in joints:
        element = ET.SubElement(robot, "joint", name=joint.name, type=joint.type)
        ET.SubElement(element, "parent", link=joint.parent)
        ET.SubElement(element, "child", link=joint.child)
        _origin(element, joint.origin)
        if joint.type != "fixed":
            ET.SubElement(element, "axis", xyz="0 0 1")
            ET.SubElement(
                element,
                "limit",
                lower=_f(joint.lower),
                upper=_f(joint.upper),
                effort=_f(efforts[joint.name]),
                velocity=_f(joint.velocity),
            )
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _f(value: float) -> str:
    """A float as text that parses back to the same float."""
    return repr(float(value) + 0.0)  # + 0.0 turns -0.0 into 0.0


def _origin(parent: ET.Element, T: FloatArray) -> None:
    roll, pitch, yaw = rpy_from_rotation(T)
    ET.SubElement(
        parent,
        "origin",
        xyz=" ".join(_f(v) for v in T[:3, 3]),
        rpy=" ".join(_f(v) for v in (roll, pitch, yaw)),
    )


def link_inertials(rf: RobotFile, parts: dict[str, list[Inertial]]) -> dict[str, Inertial]:
    """The inertial of each link: given ones on `link{i}`, estimates from `parts` elsewhere.

    A moving body whose DH link has a given inertial takes it whole: the estimated parts of
    its links (`link{i}_motion` and `link{i}`) are dropped.
    """
    out: dict[str, Inertial] = {}
    replaced: set[str] = set()
    for i, spec in enumerate(rf.joints, start=1):
        if spec.inertial is not None:
            out[f"link{i}"] = spec.inertial
            replaced |= {f"link{i}", f"link{i}_motion"}
    for name, pieces in parts.items():
        if pieces and name not in replaced:
            out[name] = combine(pieces)
    return out


def effort_limits(joints: list[UrdfJoint], inertials: dict[str, Inertial]) -> dict[str, float]:
    """<limit effort> of each movable joint: EFFORT_MARGIN × its gravity bound, rounded up.

    The gravity bound of a revolute joint j is g·Σ m_k·(L_jk + E_jk + |c_k|) [N·m] over the
    links k after it: L_jk is the length of the chain of frame origins from joint j to link k,
    E_jk the sum of max(|lower|, |upper|) [m] over the prismatic joints after j that move link
    k (each moves it that far along its axis) and c_k the link's centre of mass. By the
    triangle inequality the centre of mass lies within L_jk + E_jk + |c_k| of joint j's frame
    origin, a point of its axis, so no configuration within the joint limits loads the joint
    with more torque. A prismatic joint: g·Σ m_k [N].
    """
    out: dict[str, float] = {}
    for j, joint in enumerate(joints):
        if joint.type == "fixed":
            continue
        bound = 0.0
        path = 0.0
        for later in joints[j:]:
            if later is not joint:
                path += float(np.linalg.norm(later.origin[:3, 3]))
                if later.type == "prismatic":
                    path += max(abs(later.lower), abs(later.upper))
            inertial = inertials.get(later.child)
            if inertial is not None:
                lever = (
                    1.0
                    if joint.type == "prismatic"
                    else path + float(np.linalg.norm(inertial.com))
                )
                bound += inertial.mass * lever
        out[joint.name] = float(max(MIN_EFFORT, np.ceil(EFFORT_MARGIN * GRAVITY * bound)))
    return out


def estimated_joints(rf: RobotFile) -> list[str]:
    """The names of the DH joints whose moving link gets the estimated inertial."""
    if rf.urdf is not None:
        return []
    return [spec.name for spec in rf.joints if spec.inertial is None]


def inertial_note(rf: RobotFile) -> str | None:
    """One line saying which links got the estimated inertial, or None if none did."""
    names = estimated_joints(rf)
    if not names:
        return None
    which = "any joint" if len(names) == len(rf.joints) else f"joints {', '.join(names)}"
    return (
        f"{rf.path}: no inertial given for {which}: estimated from the drawn links, solid at "
        f"{ESTIMATE_DENSITY:g} kg/m³ (docs/robot-files.md, 'Inertials')"
    )


def _inertial(link: ET.Element, value: Inertial) -> None:
    inertial = ET.Element("inertial")
    link.insert(0, inertial)
    ET.SubElement(inertial, "origin", xyz=" ".join(_f(v) for v in value.com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_f(value.mass))
    ixx, iyy, izz, ixy, ixz, iyz = (_f(v) for v in value.inertia)
    ET.SubElement(inertial, "inertia", ixx=ixx, ixy=ixy, ixz=ixz, iyy=iyy, iyz=iyz, izz=izz)


def _joint_cylinder(link: ET.Element, radius: float, kind: str) -> Inertial:
    """A cylinder (box if prismatic) along the joint axis (z of `link`); return its estimate."""
    visual = ET.SubElement(link, "visual", name=f"{link.get('name')}_axis")
    T = np.eye(4)
    _origin(visual, T)
    geometry = ET.SubElement(visual, "geometry")
    if kind == "revolute":
        ET.SubElement(geometry, "cylinder", radius=_f(1.6 * radius), length=_f(4.0 * radius))
        estimate = cylinder(1.6 * radius, 4.0 * radius, ESTIMATE_DENSITY, T)
    else:
        side = 2.4 * radius
        ET.SubElement(geometry, "box", size=f"{_f(side)} {_f(side)} {_f(5.0 * radius)}")
        estimate = box((side, side, 5.0 * radius), ESTIMATE_DENSITY, T)
    ET.SubElement(visual, "material", name="joint")
    return estimate


def _segment(link: ET.Element, offset: FloatArray, radius: float) -> Inertial:
    """A cylinder in `link` from its origin to the point `offset` [m]; return its estimate."""
    length = float(np.linalg.norm(offset))
    z = offset / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = offset / 2.0
    visual = ET.SubElement(link, "visual")
    _origin(visual, T)
    geometry = ET.SubElement(visual, "geometry")
    ET.SubElement(geometry, "cylinder", radius=_f(radius), length=_f(length))
    ET.SubElement(visual, "material", name="segment")
    return cylinder(radius, length, ESTIMATE_DENSITY, T)


def robot_urdf(rf: RobotFile) -> str:
    """The URDF of any robot file: emitted for a DH table, read from disk for URDF input."""
    if rf.urdf is None:
        return emit_urdf(rf)
    try:
        return rf.urdf.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UrdfGenError(f"{rf.path}: cannot read urdf {rf.urdf}: {exc}") from exc


__all__ = [
    "SEGMENT_RADIUS_RANGE",
    "UrdfJoint",
    "chain",
    "emit_urdf",
    "estimated_joints",
    "inertial_note",
    "link_inertials",
    "robot_urdf",
    "segment_radius",
]
