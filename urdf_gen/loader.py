"""Load a robot file of any supported format into a RobotFile."""

from __future__ import annotations

from pathlib import Path

from urdf_gen.errors import RobotFileError
from urdf_gen.robot_file import RobotFile, parse_dh, read_text
from urdf_gen.robot_toml import parse_toml


def load_robot_file(path: str | Path) -> RobotFile:
    """Parse a robot file: `.dh` (the seed's line format) or `.toml` (the richer format).

    Raises RobotFileError(path, line, message) for anything malformed, including a missing
    file, a directory, non-UTF-8 bytes or NUL bytes.
    """
    p = Path(path)
    text = read_text(p)
    suffix = p.suffix.lower()
    if suffix == ".dh":
        return parse_dh(p, text)
    if suffix == ".toml":
        return parse_toml(p, text)
    raise RobotFileError(p, 0, f"unknown robot file type {p.suffix!r}; expected .dh or .toml")
