"""`taskctl urdf` and `taskctl info`: write a robot's URDF, print its model and initial pose."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from taskctl.errors import TaskctlError
from taskctl.model.configuration import Configuration
from taskctl.model.robot_model import RobotModel, load_robot
from urdf_gen.dh import rpy_from_rotation
from urdf_gen.emit import inertial_note


def urdf_command(args: argparse.Namespace) -> int:
    """Write the URDF of `args.robot_file` to `args.output` (stdout if None); return 0.

    The URDF is built into a Pinocchio model first, so a file that prints here also loads.
    """
    robot, robot_file = load_robot(args.robot_file)
    note = inertial_note(robot_file)
    if note is not None:
        print(f"taskctl urdf: note: {note}", file=sys.stderr)
    if args.output:
        try:
            Path(args.output).write_text(robot.urdf, encoding="utf-8")
        except OSError as exc:
            raise TaskctlError(f"cannot write {args.output}: {exc.strerror or exc}") from exc
    else:
        sys.stdout.write(robot.urdf)
    return 0


def robot_info(path: str | Path) -> dict[str, Any]:
    """Describe a robot file: joints, limits, tasks, mode and the initial end-effector pose."""
    robot, rf = load_robot(path)
    configuration = Configuration(robot)
    pose = configuration.end_effector_transform
    T = np.array(pose.homogeneous, dtype=float)
    return {
        "name": robot.name,
        "file": str(rf.path),
        "source": "urdf" if rf.urdf is not None else f"dh ({rf.convention})",
        "urdf": None if rf.urdf is None else str(rf.urdf),
        "mode": rf.mode,
        "nq": robot.nq,
        "joints": [
            {
                "name": name,
                "type": "revolute" if robot.revolute[i] else "prismatic",
                "lower": float(robot.lower[i]),
                "upper": float(robot.upper[i]),
                "velocity_limit": float(robot.velocity_limit[i]),
                "initial": float(robot.initial_q[i]),
            }
            for i, name in enumerate(robot.joint_names)
        ],
        "tasks": [{"name": t.name, "gain": t.gain, "weight": t.weight} for t in rf.tasks],
        "end_effector": {
            "frame": robot.end_effector_frame,
            "xyz": [float(v) for v in T[:3, 3]],
            "rpy": _rpy(T),
            "matrix": [[float(v) for v in row] for row in T],
        },
    }


def info_command(args: argparse.Namespace) -> int:
    """Print `robot_info` of `args.robot_file`, as text or (with --json) one JSON object."""
    info = robot_info(args.robot_file)
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"robot {info['name']} ({info['file']}, {info['source']}), mode {info['mode']}")
    print(f"{info['nq']} joints:")
    for j in info["joints"]:
        unit = "rad" if j["type"] == "revolute" else "m"
        print(
            f"  {j['name']:<16} {j['type']:<9} [{j['lower']:+.4f}, {j['upper']:+.4f}] {unit}"
            f"  |v| <= {j['velocity_limit']:.4g} {unit}/s  q0 = {j['initial']:+.4f}"
        )
    tasks = ", ".join(f"{t['name']} (gain {t['gain']:g})" for t in info["tasks"]) or "none"
    print(f"tasks: {tasks}")
    ee = info["end_effector"]
    print(f"end effector {ee['frame']!r} at the initial configuration:")
    print("  xyz [m]   = " + " ".join(f"{v:+.6f}" for v in ee["xyz"]))
    print("  rpy [rad] = " + " ".join(f"{v:+.6f}" for v in ee["rpy"]))
    for row in ee["matrix"]:
        print("  " + " ".join(f"{v:+.6f}" for v in row))
    return 0


def _rpy(T: np.ndarray[Any, np.dtype[np.float64]]) -> list[float]:
    """Fixed-axis XYZ angles (roll, pitch, yaw): R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    return [float(v) for v in rpy_from_rotation(T)]


__all__ = ["RobotModel", "info_command", "robot_info", "urdf_command"]
