"""The `urdf-gen` command: write the URDF of a robot file, like `taskctl urdf` without taskctl."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from urdf_gen.emit import inertial_note, robot_urdf
from urdf_gen.errors import UrdfGenError
from urdf_gen.loader import load_robot_file

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that exits with EXIT_BAD_INPUT and one line on bad arguments."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Run `urdf-gen ROBOT_FILE [-o OUT]`; return the exit code (0 ok, 2 bad input)."""
    parser = _Parser(
        prog="urdf-gen",
        description="write the URDF of a robot file (.toml, or the seed's line format)",
    )
    parser.add_argument(
        "robot_file",
        help="a robot file: .toml, .urdf, or the seed's line format (.dh, .txt, any name)",
    )
    parser.add_argument("-o", "--output", help="write to this file instead of stdout")
    args = parser.parse_args(argv)
    try:
        robot_file = load_robot_file(args.robot_file)
        text = robot_urdf(robot_file)
        note = inertial_note(robot_file)
        if note is not None:
            print(f"urdf-gen: note: {note}", file=sys.stderr)
        if args.output:
            try:
                Path(args.output).write_text(text, encoding="utf-8")
            except OSError as exc:
                raise UrdfGenError(f"cannot write {args.output}: {exc.strerror or exc}") from exc
        else:
            sys.stdout.write(text)
    except UrdfGenError as exc:
        print(f"urdf-gen: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
