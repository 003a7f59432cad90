"""The [collision] table of TOML robot files."""

from __future__ import annotations

from pathlib import Path

import pytest

from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file
from urdf_gen.robot_file import CollisionSpec

BASE = '[robot]\nname = "r"\n[[joints]]\nd = 0.3\nlower = -1\nupper = 1\n'


def _write(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "r.toml"
    path.write_text(BASE + extra)
    return path


def test_collision_table_parses(tmp_path: Path) -> None:
    """radius, radii and exclude are read with their lines."""
    path = _write(
        tmp_path,
        "[collision]\nradius = 0.05\nradii = { link1 = 0.02 }\n"
        'exclude = [["link1", "base_link"]]\n',
    )
    spec = load_robot_file(path).collision
    assert spec == CollisionSpec(0.05, (("link1", 0.02),), (("link1", "base_link"),), 7, 9, 10)


def test_no_collision_table_gives_the_defaults(tmp_path: Path) -> None:
    """Without [collision]: no radius (the drawn segment radius), nothing excluded."""
    assert load_robot_file(_write(tmp_path, "")).collision == CollisionSpec()


@pytest.mark.parametrize(
    ("extra", "line", "message"),
    [
        ("[collision]\nradius = 0\n", 8, r"radius must be a number in metres in \(0, 2.0\]"),
        ("[collision]\nradii = { link1 = true }\n", 8, "radii: link1 must be a number"),
        ('[collision]\nexclude = [["a"]]\n', 8, r"item 1 must be \[link, link\]"),
        ('[collision]\nexclude = [["a", "a"]]\n', 8, "names 'a' twice"),
        ("[collision]\nfoo = 1\n", 8, "unknown key 'foo'"),
        ('[collision]\nexclude = [["a b", "c"]]\n', 8, "must be a link name"),
    ],
)
def test_bad_collision_tables_name_file_and_line(
    tmp_path: Path, extra: str, line: int, message: str
) -> None:
    """Each bad value is one error at its line."""
    with pytest.raises(RobotFileError, match=rf"r\.toml:{line}: .*{message}"):
        load_robot_file(_write(tmp_path, extra))
