"""DH robot files to URDF: parse a robot file, emit a URDF. Never imports taskctl."""

from urdf_gen.dh import dh_transform, modified_dh_transform
from urdf_gen.emit import emit_urdf, robot_urdf
from urdf_gen.errors import RobotFileError, UrdfGenError
from urdf_gen.loader import load_robot_file
from urdf_gen.robot_file import KNOWN_TASKS, RobotFile

__all__ = [
    "KNOWN_TASKS",
    "RobotFile",
    "RobotFileError",
    "UrdfGenError",
    "dh_transform",
    "emit_urdf",
    "load_robot_file",
    "modified_dh_transform",
    "robot_urdf",
]
