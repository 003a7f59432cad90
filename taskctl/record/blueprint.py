"""The recording's viewer layout (a Rerun blueprint), the seed's: errors beside the 3-D view."""

from __future__ import annotations

import rerun.blueprint as rrb

from taskctl.model.robot_model import RobotModel
from taskctl.record.entities import (
    EVENTS,
    JOINT_POSITION,
    JOINT_VELOCITY,
    ORIENTATION_ERROR,
    POSITION_ERROR,
    TASK_ERROR,
    TRACKING,
    WORLD,
)


def blueprint(robot: RobotModel, root_frame: str) -> rrb.Blueprint:
    """The seed's layout: task errors beside the 3-D robot; joint positions and velocities below.

    The 3-D view is drawn in `root_frame`, the URDF's root link.
    """
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    origin="errors",
                    contents=[f"+ /{POSITION_ERROR}", f"+ /{ORIENTATION_ERROR}"],
                    name="Task error",
                ),
                rrb.Spatial3DView(
                    origin=WORLD,
                    name=f"{robot.name} in 3-D",
                    spatial_information=rrb.SpatialInformation(target_frame=root_frame),
                ),
                column_shares=[1.0, 1.0],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    origin=JOINT_POSITION,
                    name="Joint positions: measured, commanded (thick), limits (thin)",
                ),
                rrb.TimeSeriesView(
                    origin=JOINT_VELOCITY,
                    name="Joint velocities: commanded, measured (thick), limits (thin)",
                ),
                rrb.Tabs(
                    rrb.TimeSeriesView(
                        origin=TRACKING, name="Tracking error (commanded − measured)"
                    ),
                    rrb.TimeSeriesView(origin=TASK_ERROR, name="Task error components"),
                    rrb.TimeSeriesView(origin="solver", name="Solver"),
                    rrb.TextLogView(origin=EVENTS, name="Events"),
                    rrb.TextDocumentView(origin="info", name="Robot"),
                ),
            ),
            row_shares=[3.0, 2.0],
        ),
        collapse_panels=False,
    )
