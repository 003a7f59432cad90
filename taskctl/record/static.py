"""The static part of a recording: coordinate frames, series styles, the robot's description."""

from __future__ import annotations

import rerun as rr

from taskctl.model.robot_model import RobotModel
from taskctl.record.entities import (
    ACTIVE_LIMITS,
    EE,
    EE_FRAME,
    FOUND,
    GOAL,
    GOAL_FRAME,
    INFO_ROBOT,
    INFO_URDF,
    JOINT_POSITION,
    JOINT_POSITION_COMMANDED,
    JOINT_VELOCITY,
    JOINT_VELOCITY_MEASURED,
    ORIENTATION_ERROR,
    PALETTE,
    POSITION_ERROR,
    SKELETON,
    SOLVE_TIME,
    TRACKING_POSITION,
    TRACKING_VELOCITY,
    TRAIL,
    WORLD,
)


def log_static(rec: rr.RecordingStream, robot: RobotModel, root: str) -> None:
    """Static entities: frames, axes, series styles, the robot's description and URDF.

    root: the URDF's root link, the frame the 3-D entities are drawn in.
    """
    names = list(robot.joint_names)
    colors = [PALETTE[i % len(PALETTE)] for i in range(robot.nq)]
    rec.log(WORLD, rr.CoordinateFrame(root), static=True)
    rec.log(SKELETON, rr.CoordinateFrame(root), static=True)
    rec.log(TRAIL, rr.CoordinateFrame(root), static=True)
    rec.log(EE, rr.CoordinateFrame(EE_FRAME), rr.TransformAxes3D(0.1), static=True)
    rec.log(
        GOAL,
        rr.CoordinateFrame(GOAL_FRAME),
        rr.Points3D([[0.0, 0.0, 0.0]], radii=0.012, colors=[(230, 60, 60)], labels=["goal"]),
        static=True,
    )
    rec.log(JOINT_POSITION, rr.SeriesLines(names=names, colors=colors), static=True)
    rec.log(JOINT_VELOCITY, rr.SeriesLines(names=names, colors=colors), static=True)
    for base in (JOINT_POSITION, JOINT_VELOCITY):
        for side in ("lower", "upper"):
            rec.log(
                f"{base}/{side}",
                rr.SeriesLines(
                    names=[f"{n} {side}" for n in names],
                    colors=colors,
                    widths=[0.5] * len(names),
                ),
                static=True,
            )
    for path, label in (
        (JOINT_POSITION_COMMANDED, "commanded"),
        (JOINT_VELOCITY_MEASURED, "measured"),
    ):
        rec.log(
            path,
            rr.SeriesLines(
                names=[f"{n} {label}" for n in names], colors=colors, widths=[3.0] * len(names)
            ),
            static=True,
        )
    for path, unit in ((TRACKING_POSITION, "rad or m"), (TRACKING_VELOCITY, "rad/s or m/s")):
        rec.log(
            path,
            rr.SeriesLines(names=[f"{n} [{unit}]" for n in names], colors=colors),
            static=True,
        )
    rec.log(
        POSITION_ERROR,
        rr.SeriesLines(names=["distance [m]"], colors=[(214, 39, 40)]),
        static=True,
    )
    rec.log(
        ORIENTATION_ERROR,
        rr.SeriesLines(names=["alignment [rad]"], colors=[(31, 119, 180)]),
        static=True,
    )
    rec.log(SOLVE_TIME, rr.SeriesLines(names=["solve time [µs]"]), static=True)
    rec.log(ACTIVE_LIMITS, rr.SeriesLines(names=names, colors=colors), static=True)
    rec.log(FOUND, rr.SeriesLines(names=["found"]), static=True)
    rows = "\n".join(
        f"| {n} | {'revolute' if r else 'prismatic'} | {lo:.4g} | {up:.4g} | {v:.4g} |"
        for n, r, lo, up, v in zip(
            names, robot.revolute, robot.lower, robot.upper, robot.velocity_limit, strict=True
        )
    )
    doc = (
        f"# {robot.name}\n\nend effector: `{robot.end_effector_frame}`, root frame: "
        f"`{root}`\n\n| joint | type | lower | upper | max speed |\n"
        f"| --- | --- | --- | --- | --- |\n{rows}\n"
    )
    rec.log(INFO_ROBOT, rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(INFO_URDF, rr.TextDocument(robot.urdf, media_type=rr.MediaType.TEXT), static=True)
