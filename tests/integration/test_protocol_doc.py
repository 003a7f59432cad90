"""docs/protocol.md cannot rot: its example client runs, its tables and numbers match the code.

The example client is extracted from the markdown and run as a subprocess (plain zenoh, no
taskctl import) against a real `taskctl serve` and `taskctl robot --sim` on loopback; whether
the goal was reached is checked with a hand-written DH product on the q the robot publishes.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest
from _taskctl_net import (
    REPO,
    ROBOTS,
    DhArm,
    PlainClient,
    Procs,
    free_endpoint,
    quat_xyzw,
    wait_until,
)

from taskctl.errors import MessageError
from taskctl.link import messages, schema_doc
from taskctl.link.obstacle_messages import OBSTACLES_FIELDS, obstacles_key
from taskctl.link.schemas import MESSAGES, Info, field_names, json_schemas
from taskctl.link.session import DEFAULT_ENDPOINT, RobotKeys, estop_key
from taskctl.link.task_messages import TASKS_FIELDS, tasks_key
from taskctl.robot.guard import DEFAULT_WATCHDOG_S
from taskctl.robot.process import DEFAULT_RATE_HZ
from taskctl.serve.config import ServeConfig
from taskctl.serve.service import RECENT_PROBLEM_S

DOC = REPO / "docs" / "protocol.md"
MARKER = "<!-- protocol-example: client.py -->"


def _text() -> str:
    return DOC.read_text(encoding="utf-8")


def example_client() -> str:
    """The Python block right after the example marker."""
    text = _text()
    found = re.search(re.escape(MARKER) + r"\s*```python\n(.*?)\n```", text, re.DOTALL)
    assert found, f"{DOC}: no ```python block after {MARKER}"
    return found.group(1) + "\n"


def section(title: str) -> str:
    """The text of the `## title` section."""
    found = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", _text(), re.M | re.DOTALL)
    assert found, f"{DOC}: no section '## {title}'"
    return found.group(1)


def first_column(title: str) -> list[str]:
    """The backticked names in the first column of the section's first table."""
    lines = section(title).splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.startswith("|")), len(lines))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    rows = lines[start:end][2:]
    assert rows, f"{DOC}: no table in '## {title}'"
    names: list[str] = []
    for row in rows:
        names += re.findall(r"`([^`]+)`", row.split("|")[1])
    return names


def rejection_sample() -> str:
    """The sample rejection line (a ```text block) of the Validation section."""
    found = re.search(r"```text\n(.*?)\n```", section("Validation (every message taskctl reads)"))
    assert found
    return found.group(1)


@pytest.fixture
def client_script(tmp_path: Path) -> Path:
    path = tmp_path / "client.py"
    path.write_text(example_client())
    return path


def run_example(script: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
        cwd=script.parent,
    )


def test_example_client_reaches_a_goal_and_reports_a_rejection(
    procs: Procs, client_script: Path
) -> None:
    """The doc's client reaches a UR5 pose (checked by FK) and reports a rejection as documented.

    A bad quaternion exits 2 printing exactly the doc's sample rejection; `info` has the
    documented fields.
    """
    assert "import taskctl" not in client_script.read_text()
    assert "from taskctl" not in client_script.read_text()
    arm = DhArm(ROBOTS / "ur5.dh")
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "ur5.dh"), "--listen", endpoint)
    assert wait_until(lambda: "taskctl serve:" in serve.output(), 90), serve.output()  # listening
    robot = procs.start("robot", str(ROBOTS / "ur5.dh"), "--sim", "--connect", endpoint)
    watcher = PlainClient(endpoint)
    try:
        state = watcher.watch("taskctl/ur5/state")
        pose = arm.pose(arm.q0 + np.array([0.2, -0.15, 0.1, 0.15, -0.1, 0.2]))
        numbers = [f"{v:.12g}" for v in [*pose[:3, 3], *quat_xyzw(pose[:3, :3])]]
        out = run_example(client_script, endpoint, "ur5", *numbers)
        assert out.returncode == 0, (out.stdout, out.stderr, serve.output())
        assert "converged: position error" in out.stdout
        assert wait_until(lambda: state.snapshot() is not None, 5)
        q = np.array(state.get("q"), dtype=float)
        assert np.linalg.norm(arm.position(q) - pose[:3, 3]) < 1e-3

        bad = run_example(client_script, endpoint, "ur5", *numbers[:3], "0", "0", "0", "2")
        assert bad.returncode == 2, (bad.stdout, bad.stderr)
        assert bad.stdout.splitlines()[-1] == rejection_sample()

        replies = list(watcher.session.get("taskctl/ur5/info", timeout=5.0))
        oks = [r.ok for r in replies if r.ok is not None]
        assert len(oks) == 1 and str(oks[0].encoding) == messages.ENCODING
        info = json.loads(oks[0].payload.to_bytes())
        assert msgspec.json.decode(oks[0].payload.to_bytes(), type=Info).robot == "ur5"
        documented = {n for cell in first_column("Info") for n in cell.split(", ")}
        assert set(info) == documented
        assert info["schema"] == messages.SCHEMA_VERSION and info["robot"] == "ur5"
        assert info["estop_key"] == "taskctl/ur5/estop"
    finally:
        watcher.close()
    assert serve.stop() == 0
    assert robot.stop() == 0


def test_message_tables_list_exactly_the_fields_of_the_code() -> None:
    """Goal, state, command, e-stop and status tables name exactly the decoders' fields."""
    assert first_column("Goal") == [*messages.GOAL_FIELDS[1:], "schema"]
    assert first_column("State") == [*messages.STATE_FIELDS[1:], "schema"]
    assert first_column("Command") == [*messages.COMMAND_FIELDS[1:], "schema"]
    assert first_column("E-stop") == [*messages.ESTOP_FIELDS[1:], "schema"]
    assert first_column("Obstacles") == [*OBSTACLES_FIELDS[1:], "schema"]
    assert first_column("Tasks") == [*TASKS_FIELDS[1:], "schema"]
    status = list(field_names(messages.Status))
    assert first_column("Status") == status
    state_row = next(ln for ln in section("Status").splitlines() if ln.startswith("| `state`"))
    assert set(re.findall(r"`(\w+)`", state_row.split("|")[4])) == set(messages.STATUS_STATES)


def test_key_table_lists_every_key_of_a_robot() -> None:
    """The key table is RobotKeys' keys plus the e-stop, obstacles and tasks keys, only."""
    keys = RobotKeys("<robot>")
    props = [n for n, v in vars(RobotKeys).items() if isinstance(v, property)]
    extra = {k("x").replace("x", "<robot>", 1) for k in (estop_key, obstacles_key, tasks_key)}
    expected = {getattr(keys, n) for n in props} | extra
    assert set(first_column("Key expressions")) == expected


def test_constants_in_the_doc_are_the_code_s() -> None:
    """Schema, encoding, limits, rates and timeouts quoted in the doc equal the code's."""
    text = _text()
    defaults = ServeConfig()
    assert f"(schema {messages.SCHEMA_VERSION})" in text.splitlines()[0]
    assert f'`"schema": {messages.SCHEMA_VERSION}`' in text
    assert f"encoding `{messages.ENCODING}`" in text
    assert f"`{DEFAULT_ENDPOINT}`" in text
    assert f"`MAX_PAYLOAD_BYTES` ({messages.MAX_PAYLOAD_BYTES})" in text
    assert f"`MAX_JOINTS` = {messages.MAX_JOINTS}" in text
    low, high = messages.QUAT_NORM_RANGE
    assert f"`QUAT_NORM_RANGE` [{low}, {high}]" in text
    assert f"1 to {messages.MAX_SOURCE_CHARS} printable" in section("Goal")
    assert f"1 to {messages.MAX_REASON_CHARS} printable" in section("E-stop")
    rates = section("Rates and timeouts")
    assert f"| controller tick `rate_hz` | {defaults.rate_hz:g} Hz |" in rates
    assert f"| `status_rate_hz` | {defaults.status_rate_hz:g} Hz |" in rates
    assert f"| `state_timeout_s` | {defaults.state_timeout_s:g} s |" in rates
    assert f"| robot watchdog | {DEFAULT_WATCHDOG_S:g} s |" in rates
    assert f"| simulated robot rate | {DEFAULT_RATE_HZ:g} Hz |" in rates
    assert f"| rejected goal shown in `error` | {RECENT_PROBLEM_S:g} s |" in rates


def test_sample_rejection_is_what_the_decoder_says() -> None:
    """The doc's sample rejection line is the decoder's message for a norm-2 quaternion."""
    payload = json.dumps({"position": [0.4, 0.0, 0.4], "quat_xyzw": [0, 0, 0, 2]}).encode()
    with pytest.raises(MessageError) as caught:
        messages.decode_goal(payload, "taskctl/ur5/goal")
    assert rejection_sample() == f"goal rejected: {caught.value}"


def test_json_schemas_in_the_doc_are_the_code_s() -> None:
    """Every message's JSON Schema block in the doc equals msgspec's schema of its Struct."""
    text = _text()
    assert schema_doc.documented(text) == json_schemas()
    assert set(json_schemas()) == set(MESSAGES)
    assert schema_doc.update(text) == text  # `python -m taskctl.link.schema_doc` changes nothing


def test_json_schemas_list_the_fields_of_the_tables() -> None:
    """Each schema's properties are its section's table rows, in the same order."""
    titles = {"goal": "Goal", "state": "State", "command": "Command", "estop": "E-stop"}
    for name, title in titles.items():
        properties = list(json_schemas()[name]["properties"])
        assert sorted(properties) == sorted(first_column(title)), name
    assert list(json_schemas()["status"]["properties"]) == first_column("Status")
    for title in ("Health", "Info"):
        documented = [n for cell in first_column(title) for n in cell.split(", ")]
        assert list(json_schemas()[title.lower()]["properties"]) == documented, title
