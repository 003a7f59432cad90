"""Malformed robot files: one RobotFileError naming file and line; the CLI exits 2."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file

SEED = [
    "3",
    "0 0 0",
    "1.5708 0.08 0 0 0 0 0 1.5708 0 0 0.15 0",
    "0 0 0.21 0",
    "-3.14 -3 -3",
    "3.14 3 3",
    "1",
    "distance 1",
    "sim",
    "zrobot",
]
REPO = Path(__file__).resolve().parents[2]


def seed(**lines: str) -> bytes:
    """The seed file with line k replaced by lines['l<k>'] (None-like '' drops nothing)."""
    rows = list(SEED)
    for key, value in lines.items():
        rows[int(key[1:]) - 1] = value
    return ("\n".join(rows) + "\n").encode()


@dataclass(frozen=True)
class Case:
    """A bad file: its bytes (None: not created; b'<dir>': a directory), where and what."""

    id: str
    content: bytes | None
    line: int
    fragment: str
    name: str = "bad.dh"
    cli: bool = True
    """Also run through the CLI in a subprocess (near-duplicates are not, to save time)."""


CASES = [
    Case("wrong-count-types", seed(l2="0 0"), 2, "expected 3 joint types"),
    Case(
        "wrong-count-dh",
        seed(l3="1.5708 0.08 0 0 0 0 0 1.5708 0 0 0.15"),
        3,
        "expected 12 dh values",
    ),
    Case(
        "wrong-count-limits",
        seed(l5="-3.14 -3"),
        5,
        "expected 3 lower joint limits, got 2",
        cli=False,
    ),
    Case(
        "non-numeric",
        seed(l3="1.5708 0.08 0 0 0 0 0 pi/2x 0 0 0.15 0"),
        3,
        "joint 2: alpha must be a number in radians, got 'pi/2x'",
    ),
    Case("n-zero", seed(l1="0"), 1, "number of joints must be from 1 to 64, got 0"),
    Case(
        "n-negative", seed(l1="-3"), 1, "number of joints must be from 1 to 64, got -3", cli=False
    ),
    Case("n-absurd", seed(l1="100000"), 1, "number of joints must be from 1 to 64"),
    Case("n-not-integer", seed(l1="3.5"), 1, "number of joints must be an integer", cli=False),
    Case("unknown-joint-type", seed(l2="0 2 0"), 2, "joint 2: type must be 0 (revolute) or 1"),
    Case("lower-above-upper", seed(l5="-3.14 3.5 -3"), 6, "joint 2: lower limit 3.5 is above"),
    Case("nan", seed(l4="0 0 nan 0"), 4, "end effector: a must be a finite number in metres"),
    Case("inf", seed(l6="3.14 inf 3"), 6, "joint 2: upper limit must be a finite number"),
    Case("nan-gain", seed(l8="distance nan"), 8, "gain must be a finite number", cli=False),
    Case("negative-gain", seed(l8="distance -1"), 8, "gain must be > 0, got -1.0", cli=False),
    Case("unknown-task", seed(l8="dance 1"), 8, "unknown task 'dance'; expected one of distance"),
    Case(
        "task-count", seed(l7="2", l8="distance 1 alignment"), 8, "expected 2 task(s)", cli=False
    ),
    Case("unknown-mode", seed(l9="simulate"), 9, "unknown mode 'simulate'; expected one of run"),
    Case("bad-robot-name", seed(l10="z/robot"), 10, "robot name must match [A-Za-z0-9_-]+"),
    Case(
        "initial-outside-limits", seed(l3="4 0.08 0 0 0 0 0 1.5708 0 0 0.15 0"), 3, "theta = 4.0"
    ),
    Case(
        "missing-lines",
        ("\n".join(SEED[:8]) + "\n").encode(),
        9,
        "missing line: expected the mode",
    ),
    Case("extra-line", seed(l10="zrobot\nzrobot2"), 11, "extra line after the robot name"),
    Case("empty", b"", 1, "empty file: expected the number of joints"),
    Case("only-comments", b"# nothing here\n\n   \n", 1, "empty file", cli=False),
    Case("not-utf8", b"3\n0 0 0\n\xff\xfe\xfa garbage\n", 3, "byte 0xff is not utf-8"),
    Case("nul-bytes", b"3\n0 0\x00 0\n", 2, "nul byte: expected a text file"),
    Case("directory", b"<dir>", 0, "is a directory"),
    Case("missing-file", None, 0, "no such file"),
]


def _make(tmp_path: Path, case: Case) -> Path:
    path = tmp_path / case.name
    if case.content == b"<dir>":
        path.mkdir()
    elif case.content is not None:
        path.write_bytes(case.content)
    return path


def _where(case: Case) -> str:
    name = re.escape(case.name)
    return rf"{name}:{case.line}: " if case.line else rf"{name}: "


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_bad_file_raises_robot_file_error(tmp_path: Path, case: Case) -> None:
    """load_robot_file raises RobotFileError 'bad.dh:<line>: <what was expected>'."""
    path = _make(tmp_path, case)
    with pytest.raises(RobotFileError, match=_where(case)) as info:
        load_robot_file(path)
    assert case.fragment.lower() in str(info.value).lower()
    assert "\n" not in str(info.value)
    assert info.value.line == case.line


@pytest.mark.parametrize("case", [c for c in CASES if c.cli], ids=lambda c: c.id)
def test_bad_file_cli_exits_2_with_one_line(tmp_path: Path, case: Case) -> None:
    """`taskctl info bad.dh` exits 2 with one line 'taskctl info: error: bad.dh:<line>: …'."""
    path = _make(tmp_path, case)
    result = subprocess.run(
        [sys.executable, "-m", "taskctl.cli.main", "info", str(path)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert re.match(r"taskctl info: error: .*" + _where(case), lines[0]), lines[0]


def test_line_numbers_count_comments_and_blank_lines(tmp_path: Path) -> None:
    """Errors report physical line numbers, counting comments and blank lines."""
    text = "# header\n\n3  # joints\n0 0 0\n" + "\n".join(SEED[2:8]) + "\n\n# mode\nwhatever\nz\n"
    path = tmp_path / "bad.dh"
    path.write_text(text)
    with pytest.raises(RobotFileError, match=r"bad\.dh:13: unknown mode 'whatever'"):
        load_robot_file(path)


def test_a_file_in_no_format_says_what_was_tried(tmp_path: Path) -> None:
    """Not the seed format, not TOML, not a URDF: one line, file:line, naming all three."""
    path = tmp_path / "robot.txt"
    path.write_text("\n".join([*SEED[:2], "1 2 3", *SEED[3:]]))
    with pytest.raises(RobotFileError) as err:
        load_robot_file(path)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"{path}:3: expected 12 dh values"), message
    assert "read as the seed's line format" in message
    assert "not a toml robot file: " in message
    assert "not a urdf: " in message


@pytest.mark.parametrize(
    ("rows", "extra_line"),
    [
        (["1.5708 0.08 0 0 0 0 0 1.5708 0 0 0.15 0", "0 0 0 0"], 4),
        (["1.5708 0.08 0 0", "0 0 0 1.5708", "0 0 0.15 0", "0 0 0 0"], 6),
    ],
    ids=["one-line-table", "row-per-joint"],
)
def test_an_extra_dh_row_is_reported_at_its_line(
    tmp_path: Path, rows: list[str], extra_line: int
) -> None:
    """A dh row too many is blamed on the first line past the joint rows, not one line later."""
    path = tmp_path / "bad.dh"
    path.write_text("\n".join([*SEED[:2], *rows, *SEED[3:]]) + "\n")
    with pytest.raises(RobotFileError, match=rf"bad\.dh:{extra_line}: one dh row too many"):
        load_robot_file(path)


# --- TOML -----------------------------------------------------------------------------------

GOOD_TOML = """\
[robot]
name = "two"
mode = "run"

[[joints]]
theta = 0.1
d = 0.2
lower = -1.0
upper = 1.0

[[joints]]
type = "prismatic"
d = 0.1
a = 0.3
lower = 0.0
upper = 0.5
velocity = 0.25

[[tasks]]
name = "distance"
gain = 2.0
"""

TOML_CASES = [
    ("syntax", GOOD_TOML.replace('mode = "run"', "mode = run"), 3, "invalid toml"),
    ("unknown-key", GOOD_TOML.replace("velocity = 0.25", "veloctiy = 0.25"), 17, "unknown key"),
    ("bad-type", GOOD_TOML.replace('"prismatic"', '"helical"'), 12, "unknown type 'helical'"),
    ("string-number", GOOD_TOML.replace("a = 0.3", 'a = "0.3"'), 14, "a must be a number"),
    ("nan", GOOD_TOML.replace("d = 0.2", "d = nan"), 7, "d must be a finite number"),
    ("lower-above-upper", GOOD_TOML.replace("upper = 1.0", "upper = -2.0"), 9, "is above"),
    ("outside-limits", GOOD_TOML.replace("theta = 0.1", "theta = 1.5"), 6, "outside its limits"),
    ("unknown-task", GOOD_TOML.replace('"distance"', '"reach"'), 20, "unknown task 'reach'"),
    ("bad-gain", GOOD_TOML.replace("gain = 2.0", "gain = 0"), 21, "gain must be > 0"),
    ("unknown-mode", GOOD_TOML.replace('"run"', '"fast"'), 3, "unknown mode 'fast'"),
    ("bad-name", GOOD_TOML.replace('"two"', '"t w o"'), 2, "robot name must match"),
    ("no-name", GOOD_TOML.replace('name = "two"\n', ""), 1, "missing key 'name'"),
    ("convention", GOOD_TOML.replace('mode = "run"', 'convention = "craig"'), 3, "standard or"),
    ("reserved-name", GOOD_TOML.replace("theta = 0.1", 'name = "link2"\ntheta = 0.1'), 6, "gen"),
    ("velocity", GOOD_TOML.replace("velocity = 0.25", "velocity = -1"), 17, "velocity must be"),
    ("no-joints", GOOD_TOML[: GOOD_TOML.index("[[joints]]")], 0, "missing [[joints]]"),
]


@pytest.mark.parametrize(
    ("case", "text", "line", "fragment"), TOML_CASES, ids=[c[0] for c in TOML_CASES]
)
def test_bad_toml_names_file_and_line(
    tmp_path: Path, case: str, text: str, line: int, fragment: str
) -> None:
    """A bad TOML robot file raises RobotFileError at the line of the offending key."""
    path = tmp_path / "bad.toml"
    path.write_text(text)
    where = rf"bad\.toml:{line}: " if line else r"bad\.toml: "
    with pytest.raises(RobotFileError, match=where) as info:
        load_robot_file(path)
    assert fragment in str(info.value)


def test_good_toml_parses(tmp_path: Path) -> None:
    """The reference TOML gives the joints, defaults and task it spells out."""
    path = tmp_path / "good.toml"
    path.write_text(GOOD_TOML)
    rf = load_robot_file(path)
    assert [j.name for j in rf.joints] == ["joint1", "joint2"]
    assert [j.type for j in rf.joints] == ["revolute", "prismatic"]
    assert rf.joints[1].velocity_limit == 0.25 and rf.joints[0].velocity_limit is None
    assert rf.joints[1].initial_position == 0.1
    assert rf.convention == "standard" and rf.base is None and rf.tool is None
    assert [(t.name, t.gain, t.line) for t in rf.tasks] == [("distance", 2.0, 20)]


def _urdf_toml(tmp_path: Path, robot: str) -> Path:
    urdf = REPO / "robots" / "ur5_urdf" / "ur5.urdf"
    (tmp_path / "ur5.urdf").write_bytes(urdf.read_bytes())
    path = tmp_path / "bad.toml"
    path.write_text(f'[robot]\nname = "u"\nurdf = "ur5.urdf"\n{robot}\n')
    return path


@pytest.mark.parametrize(
    ("robot", "line", "fragment"),
    [
        ('end_effector = "tool9"', 4, "end_effector 'tool9' is not a link of ur5.urdf"),
        ('end_effector = "tool0"\ninitial_q = [0, 0]', 5, "initial_q must be 6 finite numbers"),
        ('end_effector = "tool0"\nrest_q = [0, 0, 9, 0, 0, 0]', 5, "joint 'elbow_joint'"),
        ('end_effector = "tool0"\nconvention = "modified"', 5, "not used with urdf input"),
    ],
)
def test_bad_urdf_input_names_toml_line(
    tmp_path: Path, robot: str, line: int, fragment: str
) -> None:
    """URDF input errors (frame, vector lengths, limits) point at the TOML key."""
    path = _urdf_toml(tmp_path, robot)
    with pytest.raises(RobotFileError, match=rf"bad\.toml:{line}: ") as info:
        load_robot_file(path)
    assert fragment in str(info.value)


def test_missing_urdf_names_toml_line(tmp_path: Path) -> None:
    """A `urdf` path that does not exist is reported at its TOML line."""
    path = tmp_path / "bad.toml"
    path.write_text('[robot]\nname = "u"\nurdf = "nowhere.urdf"\nend_effector = "tool0"\n')
    with pytest.raises(RobotFileError, match=r"bad\.toml:3: urdf file .*does not exist"):
        load_robot_file(path)
