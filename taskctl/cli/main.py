"""The `taskctl` command line: argparse front end; each subcommand's body lives in its module.

Exit codes: 0 success, 1 ran but did not reach its goal (e.g. `run` not converged), 2 bad
input, 3 a service could not start.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence

from taskctl.cli.overview import DESCRIPTION, EPILOG
from taskctl.cli.ros2_flags import add_ros2_arguments, ros2_driver_options
from taskctl.cli.shared_args import ROUTER_REALTIME_HELP, add_endpoint_args, add_realtime_arg
from taskctl.cli.tasks_args import register_tasks
from taskctl.errors import TaskctlError
from taskctl.exit_codes import EXIT_BAD_INPUT, EXIT_OK

logger = logging.getLogger(__name__)

Handler = Callable[[argparse.Namespace], int]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that exits with EXIT_BAD_INPUT and one line on bad arguments."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Return the parser with every subcommand registered."""
    parser = _Parser(
        prog="taskctl",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, title="commands", metavar="COMMAND"
    )
    for register in _REGISTRARS:
        register(sub)
    return parser


# --- subcommands: each registrar adds its parser and sets `handler` -------------------------


def _register_urdf(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("urdf", help="write the URDF of a robot file")
    p.add_argument(
        "robot_file",
        help="a robot file: .toml, .urdf, or the seed's line format (.dh, .txt, any name)",
    )
    p.add_argument("-o", "--output", help="write to this file instead of stdout")

    def handler(args: argparse.Namespace) -> int:
        from taskctl.model.inspect import urdf_command

        return urdf_command(args)

    p.set_defaults(handler=handler)


def _register_info(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("info", help="print a robot's joints, limits, tasks and initial pose")
    p.add_argument("robot_file")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    def handler(args: argparse.Namespace) -> int:
        from taskctl.model.inspect import info_command

        return info_command(args)

    p.set_defaults(handler=handler)


def _register_check_config(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "check-config",
        help="validate a Zenoh JSON5 (router or session) or serve TOML config",
        description="Exit 0 if every file is valid (warnings allowed), 2 otherwise.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="a .json5/.json/.yaml or .toml file")
    p.add_argument(
        "--allow-multicast", action="store_true", help="accept multicast scouting if it is on"
    )
    p.add_argument("--strict", action="store_true", help="treat warnings as errors")
    p.add_argument(
        "--cfg",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="override a Zenoh config key first, as zenohd --cfg does (VALUE is JSON5)",
    )

    def handler(args: argparse.Namespace) -> int:
        from taskctl.serve.check_config import check_config_command

        return check_config_command(args)

    p.set_defaults(handler=handler)


def _register_serve(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "serve",
        help="the controller daemon: goals in, commands and status out, over Zenoh",
        description="With no endpoint flags it listens on tcp/127.0.0.1:7447 (loopback only).",
    )
    p.add_argument("robot_files", nargs="*", metavar="ROBOT_FILE", help="robot files to serve")
    p.add_argument("--config", metavar="FILE", help="serve config (.toml, or Zenoh .json5)")
    add_endpoint_args(p)
    p.add_argument("--rate", type=float, metavar="HZ", help="control rate (default 500)")
    p.add_argument("--status-rate", type=float, metavar="HZ", help="status rate (default 20)")
    p.add_argument("--solver", help="hqp (default), weighted or pinv")
    p.add_argument(
        "--qp", choices=("kernel", "daqp", "osqp"), help="hqp's QP backend (default kernel)"
    )
    p.add_argument("--record", metavar="FILE.rrd", help="record to this Rerun file")
    p.add_argument(
        "--spawn", action="store_true", help="also stream to a newly spawned Rerun viewer"
    )
    p.add_argument(
        "--state-timeout", type=float, metavar="S", help="hold when state is older (default 0.2)"
    )
    add_realtime_arg(p, None)
    p.add_argument(
        "--fixed-rate",
        action="store_true",
        default=None,
        help="strictly periodic ticks: a new goal waits for the next tick (default: an "
        "accepted goal starts a tick at once and the schedule restarts from it)",
    )

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.serve_command import serve_command

        return serve_command(args)

    p.set_defaults(handler=handler)


def _register_robot(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "robot",
        help="one arm (simulated or real) behind its guard, on Zenoh",
        description="Obeys only the controller holding the robot's lease; clamps or drops "
        "commands over the limits, stale or out of order; after any stop waits for a new "
        "goal or `taskctl resume`; latches the e-stop on disk.",
    )
    p.add_argument("robot_file")
    p.add_argument(
        "--sim",
        nargs="?",
        const="kinematic",
        metavar="DRIVER",
        help="a simulated arm: --sim alone is the exact kinematic integrator (the default), "
        "--sim mujoco the MuJoCo physics robot",
    )
    p.add_argument(
        "--driver", metavar="NAME", help="robot driver: kinematic, mujoco, ros2 or a plug-in"
    )
    p.add_argument(
        "--driver-option",
        action="append",
        metavar="KEY=VALUE",
        help="a driver setting (repeatable)",
    )
    add_endpoint_args(p)
    p.add_argument("--rate", type=float, default=500.0, metavar="HZ", help="default 500")
    p.add_argument(
        "--watchdog",
        type=float,
        default=0.1,
        metavar="S",
        help="decelerate to rest after this long without a command (default 0.1)",
    )
    p.add_argument(
        "--max-age",
        type=float,
        default=0.25,
        metavar="S",
        help="drop commands stamped further than this from the robot's clock (default 0.25)",
    )
    p.add_argument(
        "--state-dir",
        metavar="DIR",
        help="where the e-stop latch file lives (default $TASKCTL_STATE_DIR, else "
        "$XDG_STATE_HOME/taskctl, else ~/.local/state/taskctl)",
    )
    add_realtime_arg(p, 0)

    add_ros2_arguments(p)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.robot.process import robot_command

        flags = ros2_driver_options(args, args.driver or "kinematic")
        args.driver_option = [*(args.driver_option or ()), *flags]
        return robot_command(args)

    p.set_defaults(handler=handler)


def _register_goal(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("goal", help="publish one goal for a robot")
    p.add_argument("robot", help="robot name (as in taskctl/<robot>/goal)")
    p.add_argument("x", type=float)
    p.add_argument("y", type=float)
    p.add_argument("z", type=float)
    rot = p.add_mutually_exclusive_group()
    rot.add_argument("--rpy", type=float, nargs=3, metavar=("R", "P", "Y"), help="[rad]")
    rot.add_argument("--quat", type=float, nargs=4, metavar=("X", "Y", "Z", "W"))
    p.add_argument("--velocity", type=float, nargs=3, metavar="V", help="linear [m/s]")
    p.add_argument("--angular-velocity", type=float, nargs=3, metavar="W", help="angular [rad/s]")
    p.add_argument(
        "--source",
        help="this sender's name (goals are rate-limited and superseded per source)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="wait this long for serve, and for its answer (default 2)",
    )
    p.add_argument(
        "--wait",
        type=float,
        metavar="S",
        help="then block until the goal is reached (exit 0) or S seconds pass (exit 1)",
    )
    add_endpoint_args(p, listen=False)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.clients import goal_command

        return goal_command(args)

    p.set_defaults(handler=handler)


def _register_estop(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "estop", help="engage a robot's e-stop (latched hold), or release it with --release"
    )
    p.add_argument("robot", help="robot name (as in taskctl/<robot>/estop)")
    p.add_argument("--release", action="store_true", help="release instead of engage")
    p.add_argument("--reason", help="why (shown in status)")
    p.add_argument("--source", help="this sender's name")
    p.add_argument(
        "--wait", type=float, default=2.0, metavar="S", help="wait for a subscriber (default 2)"
    )
    add_endpoint_args(p, listen=False)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.estop import estop_command

        return estop_command(args)

    p.set_defaults(handler=handler)


def _register_resume(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "resume",
        help="let a robot move again after a stop (watchdog, restart, e-stop release) "
        "without sending a new goal",
    )
    p.add_argument("robot", help="robot name (as in taskctl/<robot>/resume)")
    p.add_argument("--source", help="this sender's name")
    p.add_argument(
        "--wait", type=float, default=2.0, metavar="S", help="wait for the robot (default 2)"
    )
    add_endpoint_args(p, listen=False)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.clients import resume_command

        return resume_command(args)

    p.set_defaults(handler=handler)


def _register_status(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("status", help="print a robot's status, one JSON object per line")
    p.add_argument("robot")
    p.add_argument("--count", type=int, metavar="N", help="exit after N lines")
    p.add_argument("--timeout", type=float, metavar="S", help="exit after S seconds")
    add_endpoint_args(p, listen=False)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.clients import status_command

        return status_command(args)

    p.set_defaults(handler=handler)


def _register_router(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("router", help="a Zenoh router (for machines without zenohd)")
    p.add_argument("--listen", action="append", metavar="EP", help="default tcp/127.0.0.1:7447")
    p.add_argument("--connect", action="append", metavar="EP", help="another router")
    p.add_argument("--config", metavar="FILE.json5", help="a Zenoh router config (zenohd's)")
    add_realtime_arg(p, 0, ROUTER_REALTIME_HELP)

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.clients import router_command

        return router_command(args)

    p.set_defaults(handler=handler)


def _register_run(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "run",
        help="drive one robot (simulated in-process, or over Zenoh) to a goal until converged",
        description="Exit 0 when converged, 1 when not within --duration, 2 on bad input, "
        "3 when the robot cannot be reached over Zenoh (real, all).",
    )
    p.add_argument(
        "robot_file",
        help="a robot file: .toml, .urdf, or the seed's line format (.dh, .txt, any name)",
    )
    p.add_argument(
        "--goal",
        type=float,
        nargs=3,
        required=True,
        metavar=("X", "Y", "Z"),
        help="goal position [m], base frame",
    )
    rot = p.add_mutually_exclusive_group()
    rot.add_argument(
        "--rpy",
        type=float,
        nargs=3,
        metavar=("R", "P", "Y"),
        help="goal orientation [rad], fixed-axis XYZ: Rz(Y)·Ry(P)·Rx(R)",
    )
    rot.add_argument(
        "--quat",
        type=float,
        nargs=4,
        metavar=("X", "Y", "Z", "W"),
        help="goal orientation as a unit quaternion (normalised)",
    )
    p.add_argument(
        "--goal-velocity",
        type=float,
        nargs=6,
        metavar=("VX", "VY", "VZ", "WX", "WY", "WZ"),
        help="goal feed-forward twist [m/s, rad/s]",
    )
    p.add_argument(
        "--solver", choices=("hqp", "weighted", "pinv"), default="hqp", help="default hqp"
    )
    p.add_argument(
        "--qp", choices=("kernel", "daqp", "osqp"), default="kernel", help="hqp's QP backend"
    )
    p.add_argument("--qp-solver", metavar="NAME", help="qpsolvers backend (weighted solver)")
    p.add_argument(
        "--local",
        action="store_true",
        help="no stall recovery (global IK): the purely local task-priority loop",
    )
    p.add_argument("--dt", type=float, default=0.01, metavar="S", help="tick [s] (default 0.01)")
    p.add_argument(
        "--duration",
        type=float,
        default=30.0,
        metavar="S",
        help="time budget [s]: simulated, or wall clock from the first state (default 30)",
    )
    p.add_argument(
        "--mode",
        choices=("run", "sim", "real", "all"),
        help="run: in-process sim; sim: the same with a viewer; real: the robot over Zenoh; "
        "all: real with a viewer (default: the robot file's mode)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--record", metavar="FILE.rrd", help="record the session to this Rerun file")
    p.add_argument("--spawn", action="store_true", help="stream the session to a new viewer")
    p.add_argument(
        "--connect",
        action="append",
        metavar="EP|URL",
        help="a Zenoh endpoint for real/all (default tcp/127.0.0.1:7447), or a Rerun viewer "
        "URL (rerun+http://127.0.0.1:9876/proxy) to stream the session to",
    )
    p.add_argument(
        "--zenoh-config", metavar="FILE", help="a standard Zenoh JSON5 config (real/all)"
    )
    p.add_argument(
        "--wait",
        type=float,
        default=10.0,
        metavar="S",
        help="real/all: wait this long for the robot's first joint state (default 10)",
    )

    def handler(args: argparse.Namespace) -> int:
        from taskctl.cli.run import run_command

        return run_command(args)

    p.set_defaults(handler=handler)


def _register_view(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser(
        "view",
        help="open a recording (.rrd) in the Rerun viewer",
        description="Exit 0 when the viewer ran, 2 for a missing or non-.rrd file, 3 when "
        "the viewer cannot start (e.g. no display: the message says how to open it elsewhere).",
    )
    p.add_argument("recording", metavar="FILE.rrd", help="a recording written by --record")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer HTTP port (9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="viewer data port (9876)")

    def handler(args: argparse.Namespace) -> int:
        from taskctl.record.view import view_command

        return view_command(args)

    p.set_defaults(handler=handler)


_REGISTRARS: list[Callable[[argparse._SubParsersAction[_Parser]], None]] = [
    _register_urdf,
    _register_info,
    _register_check_config,
    _register_serve,
    _register_robot,
    _register_estop,
    _register_resume,
    _register_goal,
    _register_status,
    register_tasks,
    _register_router,
    _register_run,
    _register_view,
]


def _configure_logging(verbosity: int) -> None:
    level = (
        logging.WARNING if verbosity == 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    )
    logging.basicConfig(
        level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )


def _is_input_error(exc: BaseException) -> bool:
    """A TaskctlError or a UrdfGenError: bad input, exit 2.

    urdf_gen is imported only by the commands that read robot files: the one-shot clients
    start without it (and without numpy).
    """
    if isinstance(exc, TaskctlError):
        return True
    urdf_errors = sys.modules.get("urdf_gen.errors")
    return urdf_errors is not None and isinstance(exc, urdf_errors.UrdfGenError)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args.verbose)
    handler: Handler = args.handler
    try:
        return handler(args)
    except Exception as exc:
        if not _is_input_error(exc):
            raise
        print(f"taskctl {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # stdout closed early (`taskctl info x.dh | head`): not an error of ours.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
