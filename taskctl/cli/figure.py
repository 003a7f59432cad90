"""The README picture: a recorded session read back from its .rrd and drawn as a PNG.

    make demo && python -m taskctl.cli.figure --from out/demo.rrd -o docs/session.png  # README's
    python -m taskctl.cli.figure                  # records its own UR5 session: out/session.png
    python -m taskctl.cli.figure --record ur5.rrd -o /tmp/session.png

The default output is out/session.png (untracked): docs/session.png changes only when named.

Every number in the picture comes from the recording (read with Rerun's reader through
taskctl.record.recording.RecordingData), not from the loop that wrote it. The layout is the seed's:
the task error over time beside the robot in 3-D, joint positions and velocities below. A
session with several goals (`make demo` sends three) shows each goal, the goal changes on the
error plot and the robot just before each change. The native viewer does not render headless
here (Xvfb + llvmpipe gives a black window), so this is a matplotlib plot; it needs the `docs`
extra: pip install -e ".[docs]".
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from taskctl.cli.run import run_loop
from taskctl.control.controller import Controller
from taskctl.errors import ConfigError, TaskctlError
from taskctl.exit_codes import EXIT_BAD_INPUT
from taskctl.link.messages import Goal
from taskctl.model.robot_model import load_robot
from taskctl.record.entities import (
    EE,
    GOAL,
    JOINT_POSITION,
    JOINT_VELOCITY,
    ORIENTATION_ERROR,
    POSITION_ERROR,
    SKELETON,
)
from taskctl.record.reader import RecordingData
from taskctl.record.recording import Recorder
from taskctl.robot.sim import SimulatedRobot
from urdf_gen.errors import UrdfGenError

FloatArray = NDArray[np.float64]

DEFAULT_OUTPUT = Path("out/session.png")
"""Where the picture goes unless -o says: never the tracked docs/session.png by default."""
GOAL_OFFSET = np.array([0.10, -0.15, 0.10])
"""Goal position = initial end-effector position + this [m], base frame."""
GOAL_ROTATION = np.array([0.3, 0.0, 0.4])
"""Goal orientation = initial orientation · exp(this) (a rotation vector [rad], ee frame)."""


def record_session(robot_path: Path, rrd: Path, *, dt: float, duration: float) -> int:
    """Run the controller on the simulated robot to a goal, recording to `rrd`; return ticks."""
    robot, robot_file = load_robot(robot_path)
    controller = Controller.from_robot_file(robot_file, robot, dt=dt)
    sim = SimulatedRobot(robot)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.initial_q)
    start = data.oMf[robot.end_effector_id]
    rotation = start.rotation @ pin.exp3(GOAL_ROTATION)
    goal = Goal(
        position=np.array(start.translation) + GOAL_OFFSET,
        quat_xyzw=np.array(pin.Quaternion(rotation).coeffs()),
    )
    with Recorder(robot, path=rrd, recording_name=f"{robot.name} figure session") as recorder:
        recorder.log_goal(0.0, goal)
        result = run_loop(controller, sim, goal, dt, duration, on_tick=recorder.log_tick)
        verdict = "converged" if result.converged else "not converged"
        recorder.log_event(result.time, "INFO", f"session ends: {verdict}")
    return result.steps


def _limit_lines(
    ax: Any, t: FloatArray, lo: FloatArray, hi: FloatArray, colors: list[Any]
) -> None:
    """Dashed limit lines, only where they fall inside the plotted data range (padded)."""
    ymin, ymax = ax.get_ylim()
    for j, color in enumerate(colors):
        for value in (lo[j], hi[j]):
            if ymin <= value <= ymax:
                ax.hlines(value, t[0], t[-1], colors=[color], linestyles="dashed", lw=0.8)
    ax.set_ylim(ymin, ymax)


def render(rrd: Path, output: Path) -> None:
    """Draw the recording `rrd` to `output` (PNG), from the recording's own data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = RecordingData(rrd)
    names = rec.static(JOINT_POSITION, "SeriesLines:names")
    doc = rec.static("info/robot", "TextDocument:text")
    robot_name = doc[0].splitlines()[0].lstrip("# ") if doc else "robot"
    t, q = rec.scalars(JOINT_POSITION)
    _, qdot = rec.scalars(JOINT_VELOCITY)
    te, dist = rec.scalars(POSITION_ERROR)
    _, ori = rec.scalars(ORIENTATION_ERROR)
    _, lower = rec.scalars(f"{JOINT_POSITION}/lower")
    _, upper = rec.scalars(f"{JOINT_POSITION}/upper")
    _, vmax = rec.scalars(f"{JOINT_VELOCITY}/upper")
    ts, strips = rec.column(SKELETON, "LineStrips3D:strips")
    _, ee = rec.column(EE, "Transform3D:translation")
    tg, goal = rec.column(GOAL, "Transform3D:translation")
    ee_xyz = np.array([row[0] for row in ee], dtype=float)
    skeletons = [np.array(s[0], dtype=float) for s in strips]
    if len(t) == 0 or not skeletons:
        raise SystemExit(f"{rrd}: no ticks recorded")
    goals = [np.array(g[0], dtype=float) for g in goal]

    fig = plt.figure(figsize=(14, 9), dpi=110)
    grid = fig.add_gridspec(2, 2, height_ratios=[3, 2], hspace=0.28, wspace=0.18)
    n_goals = f"{len(goals)} goal{'s' if len(goals) != 1 else ''}"
    fig.suptitle(
        f"taskctl session: {robot_name}, {n_goals}, {len(t)} ticks over {t[-1]:.2f} s "
        f"(read back from {rrd.name})",
        fontsize=13,
    )

    ax_err = fig.add_subplot(grid[0, 0])
    ax_err.semilogy(te, dist[:, 0], color="tab:red", label="distance ‖η‖ [m]")
    if np.any(np.isfinite(ori)):
        ax_err.semilogy(te, ori[:, 0], color="tab:blue", label="alignment ‖ρ‖ [rad]")
    if len(goals) > 1:
        for k, time_k in enumerate(tg, 1):
            ax_err.axvline(time_k, color="gray", ls=":", lw=1.0)
            ax_err.annotate(
                f"goal {k}", (time_k, 0.0), xycoords=("data", "axes fraction"),
                xytext=(3, 4), textcoords="offset points", fontsize=8, color="gray",
            )  # fmt: skip
    ax_err.set_title("Task error")
    ax_err.set_xlabel("sim_time [s]")
    ax_err.grid(True, which="both", alpha=0.3)
    ax_err.legend(loc="upper right")

    ax3d = fig.add_subplot(grid[0, 1], projection="3d")
    if len(goals) > 1:  # the start, the robot just before each goal change, the end
        before = [int(np.searchsorted(ts, time_k)) - 1 for time_k in tg[1:]]
        picks = np.unique(np.clip([0, *before, len(skeletons) - 1], 0, len(skeletons) - 1))
    else:
        picks = np.unique(np.linspace(0, len(skeletons) - 1, 5).round().astype(int))
    cmap = plt.get_cmap("viridis")
    for k, idx in enumerate(picks):
        pts = skeletons[idx]
        edge = k in (0, len(picks) - 1)
        ax3d.plot(
            *pts.T,
            "-o",
            color=cmap(k / max(1, len(picks) - 1)),
            alpha=1.0 if edge else 0.45,
            lw=3.0 if edge else 1.2,
            ms=4 if edge else 2,
            label=f"robot at t = {ts[idx]:.2f} s" if edge else None,
        )
    ax3d.plot(*ee_xyz.T, color="tab:orange", lw=2.5, label="end-effector trail")
    for k, g in enumerate(goals, 1):
        ax3d.scatter(*g, color="tab:red", s=60, marker="x", label="goal" if k == 1 else None)
        if len(goals) > 1:
            ax3d.text(*g, f" {k}", color="tab:red", fontsize=9)
    allpts = np.vstack([*skeletons, ee_xyz])
    center = (allpts.max(0) + allpts.min(0)) / 2
    half = float((allpts.max(0) - allpts.min(0)).max() / 2) * 1.05
    ax3d.set_xlim(center[0] - half, center[0] + half)
    ax3d.set_ylim(center[1] - half, center[1] + half)
    ax3d.set_zlim(center[2] - half, center[2] + half)
    ax3d.set_box_aspect((1, 1, 1))
    ax3d.view_init(elev=24, azim=-125)
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("z [m]")
    ax3d.set_title(f"{robot_name} in 3-D (world/skeleton, world/ee)")
    ax3d.legend(loc="upper left", fontsize=8)

    colors = [plt.get_cmap("tab10")(j % 10) for j in range(q.shape[1])]
    ax_q = fig.add_subplot(grid[1, 0])
    for j, color in enumerate(colors):
        ax_q.plot(t, q[:, j], color=color, label=names[j] if j < len(names) else f"q{j}")
    _limit_lines(ax_q, t, lower[-1], upper[-1], colors)
    ax_q.set_title("Joint positions [rad or m] (limits dashed where in range)")
    ax_q.set_xlabel("sim_time [s]")
    ax_q.grid(True, alpha=0.3)
    ax_q.legend(ncol=3, fontsize=8)

    ax_v = fig.add_subplot(grid[1, 1])
    for j, color in enumerate(colors):
        ax_v.plot(t, qdot[:, j], color=color)
    _limit_lines(ax_v, t, -vmax[-1], vmax[-1], colors)
    ax_v.set_title("Joint velocities [rad/s or m/s] (±limits dashed where in range)")
    ax_v.set_xlabel("sim_time [s]")
    ax_v.grid(True, alpha=0.3)

    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, bbox_inches="tight")
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Record a session (or use --from an existing .rrd) and render it to a PNG."""
    parser = argparse.ArgumentParser(prog="python -m taskctl.cli.figure", description=__doc__)
    parser.add_argument("--robot", type=Path, default=Path("robots/ur5.dh"))
    parser.add_argument("--dt", type=float, default=0.01, help="control tick [s]")
    parser.add_argument("--duration", type=float, default=10.0, help="max sim time [s]")
    parser.add_argument("--record", type=Path, help="keep the recording at this .rrd path")
    parser.add_argument("--from", dest="source", type=Path, help="render this .rrd instead")
    parser.add_argument(
        "-o", "--output", type=Path, default=DEFAULT_OUTPUT, help=f"PNG file ({DEFAULT_OUTPUT})"
    )
    args = parser.parse_args(argv)
    prog = parser.prog
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(
            f'{prog}: error: needs matplotlib: pip install -e ".[docs]"',
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    try:
        if args.source is not None:
            if not args.source.is_file():
                raise ConfigError(f"--from {args.source}: no such recording (a .rrd file)")
            render(args.source, args.output)
        elif args.record is not None:
            record_session(args.robot, args.record, dt=args.dt, duration=args.duration)
            render(args.record, args.output)
        else:
            with tempfile.TemporaryDirectory(prefix="taskctl-figure-") as tmp:
                rrd = Path(tmp) / "session.rrd"
                record_session(args.robot, rrd, dt=args.dt, duration=args.duration)
                render(rrd, args.output)
    except (TaskctlError, UrdfGenError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # an unwritable output, an unreadable recording
        print(f"{prog}: error: {exc.filename or args.output}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
