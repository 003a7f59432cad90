"""`taskctl check-config` builds a serve config's [stack.<robot>] tables as `taskctl serve` does.

A stack the robot cannot have (an unknown joint, a target outside the limits, a table naming
no robot served) is reported in one line naming the file, the table and the field, exit 2,
with the reason serve gives when it refuses to start on the same file. Both run as processes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
IIWA = REPO / "robots" / "iiwa14.toml"

SERVE = """robots = ["{robot}"]
[stack.{name}]
tasks = [
  {{ kind = "distance", level = 0 }},
  {{ kind = "joint_target", level = 1, joints = {joints}, target = {target} }},
]
"""


def _taskctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "taskctl", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def _config(
    tmp_path: Path, name: str = "iiwa14", joints: str = '["a1"]', target: str = "[0.4]"
) -> Path:
    path = tmp_path / "serve.toml"
    path.write_text(SERVE.format(robot=IIWA, name=name, joints=joints, target=target))
    return path


def test_a_good_stack_passes(tmp_path: Path) -> None:
    """A stack iiwa14 can have: exit 0, `FILE: ok`, nothing on stderr."""
    path = _config(tmp_path)
    result = _taskctl("check-config", str(path))
    assert (result.returncode, result.stderr) == (0, ""), result.stderr
    assert result.stdout.strip() == f"{path}: ok"


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            {"joints": '["a1", "zz"]', "target": "[0.4, 0.1]"},
            "stack.iiwa14: field 'tasks[1].joints': joint 'zz' is not in the robot; joints: a1,",
        ),
        (
            {"target": "[9.0]"},
            "stack.iiwa14: field 'tasks[1].target': joint 'a1': 9.0 is outside its limits",
        ),
        ({"name": "panda"}, "stack.panda names no robot served; robots: iiwa14"),
    ],
    ids=["unknown joint", "target outside the limits", "no such robot"],
)
def test_a_bad_stack_is_one_line_naming_file_and_field_as_serve_says(
    tmp_path: Path, edit: dict[str, str], expected: str
) -> None:
    """check-config: exit 2, one line `FILE: error: stack.<robot>: ...`; serve exits 2 on it."""
    path = _config(tmp_path, **edit)
    result = _taskctl("check-config", str(path))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"{path}: error: {expected}"), lines
    detail = lines[0].removeprefix(f"{path}: error: ")
    served = _taskctl("serve", "--config", str(path))
    assert served.returncode == 2, served.stderr
    assert f"taskctl serve: error: {path}: {detail}" in served.stderr.splitlines(), served.stderr
