"""Where a taskctl recording puts things: entity paths, time lines, decimation periods, colours.

Time lines: `sim_time` (duration, the controller's time [s]) and `wall_time` (timestamp).

Entity paths (3-D entities use named coordinate frames; the URDF's link names are frames):

| path                              | what                                                    |
| --------------------------------- | ------------------------------------------------------- |
| world                             | CoordinateFrame = the URDF root link (static)           |
| world/<urdf name>/...             | the URDF's visual geometry (Rerun's URDF loader, static) |
| world/tf_static                   | the URDF's joint origins at q = 0 (static)              |
| world/joint_transforms            | Transform3D parent link → child link per moving joint   |
| world/skeleton                    | LineStrips3D through the joint origins (Pinocchio FK)   |
| world/ee                          | Transform3D root → `taskctl_ee`, with TransformAxes3D   |
| world/goal                        | Transform3D root → `taskctl_goal`, with axes + a point  |
| world/trail                       | LineStrips3D: recent end-effector positions             |
| joints/position[/lower, /upper]   | Scalars: measured q per joint [rad or m], limits        |
| joints/velocity[/lower, /upper]   | Scalars: commanded q̇ per joint, ±velocity limit         |
| joints/position/commanded         | Scalars: the q the previous tick commanded for this one  |
| joints/velocity/measured          | Scalars: the robot's measured q̇ (NaN if it sends none)   |
| errors/tracking/position          | Scalars: commanded − measured q per joint [rad or m]    |
| errors/tracking/velocity          | Scalars: commanded − measured q̇ per joint               |
| errors/position                   | Scalars: ‖p_goal − p_ee‖ [m]                            |
| errors/orientation                | Scalars: angle ee → goal [rad] (NaN without alignment)  |
| errors/task/<task name>           | Scalars: each task's error vector, per component        |
| solver/solve_time_us              | Scalars: solver wall time per tick [µs]                 |
| solver/active_limits              | Scalars: 1 where a joint's limit constraint is active   |
| solver/found                      | Scalars: 1 when the solver found a step, 0 on a hold    |
| events                            | TextLog: goal changes, limits reached, holds, messages  |
| info/robot, info/urdf             | TextDocument: robot name, joints, limits; the URDF text |
"""

from __future__ import annotations

SIM_TIME = "sim_time"
WALL_TIME = "wall_time"

WORLD = "world"
URDF_PREFIX = "world"  # Rerun's loader takes one path part: the URDF lands in world/<urdf name>
TF_STATIC = "world/tf_static"
JOINT_TRANSFORMS = "world/joint_transforms"
SKELETON = "world/skeleton"
EE = "world/ee"
GOAL = "world/goal"
TRAIL = "world/trail"
JOINT_POSITION = "joints/position"
JOINT_VELOCITY = "joints/velocity"
JOINT_POSITION_COMMANDED = "joints/position/commanded"
JOINT_VELOCITY_MEASURED = "joints/velocity/measured"
TRACKING = "errors/tracking"
TRACKING_POSITION = "errors/tracking/position"
TRACKING_VELOCITY = "errors/tracking/velocity"
POSITION_ERROR = "errors/position"
ORIENTATION_ERROR = "errors/orientation"
TASK_ERROR = "errors/task"
SOLVE_TIME = "solver/solve_time_us"
ACTIVE_LIMITS = "solver/active_limits"
FOUND = "solver/found"
EVENTS = "events"
INFO_ROBOT = "info/robot"
INFO_URDF = "info/urdf"

EE_FRAME = "taskctl_ee"
GOAL_FRAME = "taskctl_goal"

POSE_PERIOD_S = 0.01
"""3-D poses (URDF joints, skeleton) are logged at most once per this much sim time [s]."""
TRAIL_PERIOD_S = 0.02
"""The trail keeps one end-effector point per this much sim time [s]."""
TRAIL_POINTS = 300
"""The trail shows the last this many points."""
TRAIL_SEND_PERIOD_S = 0.25
"""The trail is re-sent at most once per this much sim time [s] (and on close)."""
LIMITS_PERIOD_S = 1.0
"""Limit lines get a point at the first tick, then at most once per this much sim time [s]."""

PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]
"""Series colours, one per joint (cycled)."""
