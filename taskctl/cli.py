"""The `taskctl` command line: argparse front end; each subcommand's body lives in its module.

Exit codes: 0 success, 1 ran but did not reach its goal (e.g. `run` not converged), 2 bad
input, 3 a service could not start.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from urdf_gen.errors import UrdfGenError

from taskctl.errors import TaskctlError

EXIT_OK = 0
EXIT_NOT_CONVERGED = 1
EXIT_BAD_INPUT = 2
EXIT_STARTUP_FAILURE = 3

logger = logging.getLogger(__name__)

Handler = Callable[[argparse.Namespace], int]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that exits with EXIT_BAD_INPUT and one line on bad arguments."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Return the parser with every subcommand registered."""
    parser = _Parser(prog="taskctl", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for register in _REGISTRARS:
        register(sub)
    return parser


# --- subcommands: each registrar adds its parser and sets `handler` -------------------------


def _register_urdf(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("urdf", help="write the URDF of a robot file")
    p.add_argument("robot_file", help="a .dh or .toml robot file")
    p.add_argument("-o", "--output", help="write to this file instead of stdout")

    def handler(args: argparse.Namespace) -> int:
        from taskctl.inspect import urdf_command

        return urdf_command(args)

    p.set_defaults(handler=handler)


def _register_info(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("info", help="print a robot's joints, limits, tasks and initial pose")
    p.add_argument("robot_file")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    def handler(args: argparse.Namespace) -> int:
        from taskctl.inspect import info_command

        return info_command(args)

    p.set_defaults(handler=handler)


_REGISTRARS: list[Callable[[argparse._SubParsersAction[_Parser]], None]] = [
    _register_urdf,
    _register_info,
]


def _configure_logging(verbosity: int) -> None:
    level = logging.WARNING if verbosity == 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    logging.basicConfig(
        level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args.verbose)
    handler: Handler = args.handler
    try:
        return handler(args)
    except (TaskctlError, UrdfGenError) as exc:
        print(f"taskctl: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
