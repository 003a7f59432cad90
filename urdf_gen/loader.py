"""Load a robot file of any supported format into a RobotFile, by name and then by content.

`.toml` is the richer format, `.urdf` an existing URDF, `.dh` the seed's line format. Any other
file (`.txt`, no extension: the seed's `create_rob(filename)` names none) is read as the seed's
line format too; if it is not that, its content decides: TOML with a [robot] table, or a URDF.
A file that is none of them gets one error: the seed format's complaint (file:line) and why it
is not the others.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from urdf_gen.errors import RobotFileError
from urdf_gen.robot_file import RobotFile, parse_dh, read_text
from urdf_gen.robot_toml import parse_toml
from urdf_gen.urdf_input import parse_urdf_file


def load_robot_file(path: str | Path) -> RobotFile:
    """Parse a robot file: `.toml`, `.urdf`, else the seed's line format (any name, see above).

    Raises RobotFileError(path, line, message) for anything malformed, including a missing
    file, a directory, non-UTF-8 bytes or NUL bytes.
    """
    p = Path(path)
    text = read_text(p)
    suffix = p.suffix.lower()
    if suffix == ".toml":
        return parse_toml(p, text)
    if suffix == ".urdf":
        return parse_urdf_file(p)
    if suffix == ".dh":
        return parse_dh(p, text)
    try:
        return parse_dh(p, text)
    except RobotFileError as seed_error:
        return _by_content(p, text, seed_error)


def _by_content(path: Path, text: str, seed_error: RobotFileError) -> RobotFile:
    """A file that is not in the seed's format: TOML or URDF by content, else seed_error, told."""
    if text.lstrip().startswith("<"):
        try:
            return parse_urdf_file(path)
        except RobotFileError as exc:
            not_urdf = exc.detail
    else:
        not_urdf = "it does not start with '<'"
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:
        not_toml = str(exc)[:1].lower() + str(exc)[1:]
    else:
        if isinstance(data.get("robot"), dict):
            return parse_toml(path, text)  # a TOML robot file under another name
        not_toml = "it has no [robot] table"
    raise RobotFileError(
        path,
        seed_error.line,
        f"{seed_error.detail} (read as the seed's line format; not a toml robot file: "
        f"{not_toml}; not a urdf: {not_urdf})",
    )
