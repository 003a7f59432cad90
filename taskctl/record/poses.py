"""The robot's 3-D poses for a recording: URDF joint transforms and the FK skeleton (Pinocchio).

Rotations come from Pinocchio (`pin.Quaternion`, `pin.AngleAxis`, `pin.rpy`); nothing here
writes quaternion algebra by hand. Quaternions are (x, y, z, w), Rerun's and Pinocchio's
coefficient order.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from rerun.urdf import UrdfTree

from taskctl.model.robot_model import RobotModel
from taskctl.record.entities import POSE_PERIOD_S

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)


def quat_xyzw_from_matrices(R: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w) of rotation matrices R (..., 3, 3) (Pinocchio)."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((len(flat), 4))
    for i, m in enumerate(flat):
        out[i] = pin.Quaternion(m).normalized().coeffs()
    return out.reshape(*R.shape[:-2], 4)


@dataclass(frozen=True)
class UrdfJoint:
    """What the recorder needs of one moving URDF joint to pose its child link.

    origin_rotation, origin_xyz: the joint frame in the parent link at q = 0 [m];
    axis: unit axis in the joint frame; revolute: rotate about it (else slide along it).
    """

    index: int  # position in q
    parent: str
    child: str
    origin_xyz: FloatArray
    origin_rotation: FloatArray
    axis: FloatArray
    revolute: bool


def urdf_joints(tree: UrdfTree, robot: RobotModel) -> list[UrdfJoint]:
    """The moving joints of `robot` as Rerun's URDF loader names them (warn about the rest)."""
    joints: list[UrdfJoint] = []
    for index, name in enumerate(robot.joint_names):
        joint = tree.get_joint_by_name(name)
        if joint is None or joint.joint_type not in ("revolute", "continuous", "prismatic"):
            logger.warning("URDF joint %r is not drawn: not a moving joint in the URDF", name)
            continue
        axis = np.asarray(joint.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        joints.append(
            UrdfJoint(
                index=index,
                parent=joint.parent_link,
                child=joint.child_link,
                origin_xyz=np.asarray(joint.origin_xyz, dtype=float),
                origin_rotation=pin.rpy.rpyToMatrix(*(float(v) for v in joint.origin_rpy)),
                axis=axis / norm if norm > 0 else np.array([0.0, 0.0, 1.0]),
                revolute=joint.joint_type != "prismatic",
            )
        )
    return joints


def joint_transforms(joints: list[UrdfJoint], q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Child link in parent link for every row of q (m, nq): translations (m, k, 3) [m], quats.

    Quaternions (m, k, 4) are (x, y, z, w); k = len(joints).
    """
    m, k = len(q), len(joints)
    translations = np.empty((m, k, 3))
    quats = np.empty((m, k, 4))
    for j, joint in enumerate(joints):
        for r in range(m):
            value = float(q[r, joint.index])
            if joint.revolute:
                rotation = joint.origin_rotation @ pin.AngleAxis(value, joint.axis).matrix()
                translations[r, j] = joint.origin_xyz
            else:
                rotation = joint.origin_rotation
                slide = joint.origin_rotation @ joint.axis
                translations[r, j] = joint.origin_xyz + value * slide
            quats[r, j] = pin.Quaternion(rotation).normalized().coeffs()
    return translations, quats


def skeleton_points(robot: RobotModel, data: pin.Data, q: FloatArray) -> NDArray[np.float32]:
    """Joint origins then the end effector, in the root frame [m], per row of q: (m, njoints+1, 3).

    data: a Pinocchio Data of robot.model, used as scratch.
    """
    model = robot.model
    m, njoints = len(q), model.njoints
    points = np.empty((m, njoints + 1, 3), dtype=np.float32)
    ee_id = robot.end_effector_id
    for r in range(m):
        pin.forwardKinematics(model, data, q[r])
        pin.updateFramePlacement(model, data, ee_id)
        for j in range(njoints):
            points[r, j] = data.oMi[j].translation
        points[r, njoints] = data.oMf[ee_id].translation
    return points


class PoseBins:
    """Decimation of 3-D poses: at most one pose per POSE_PERIOD_S of sim time, across batches."""

    def __init__(self, period_s: float = POSE_PERIOD_S) -> None:
        self.period_s = period_s
        self._last_bin = -np.inf

    def rows(self, t: FloatArray) -> NDArray[np.intp]:
        """Rows of sim times t [s] that start a new bin (the first tick of each period)."""
        if len(t) == 0:
            return np.empty(0, dtype=np.intp)
        bins = (
            np.floor(t / self.period_s + 1e-6)
            if self.period_s > 0
            else np.arange(len(t), dtype=float)
        )
        prev = np.concatenate([[self._last_bin], bins[:-1]])
        rows = np.nonzero(bins != prev)[0]
        self._last_bin = float(bins[-1])
        return rows
