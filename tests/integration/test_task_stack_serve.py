"""A task stack over Zenoh: serve + `taskctl robot --sim` take a new stack, status echoes it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from _taskctl_net import ROBOTS, PlainClient, Procs, free_endpoint, wait_until

pytestmark = pytest.mark.slow

KEY = "taskctl/iiwa14/tasks"

STACK_TOML = """\
ramp_s = 0.2
source = "the test"
[[tasks]]
kind = "joint_target"
level = 0
joints = ["a1"]
target = [0.6]
gain = 2.0
[[tasks]]
kind = "distance"
level = 1
[[tasks]]
kind = "manipulability"
level = 2
gain = 0.5
"""


@pytest.mark.timeout(400)  # serve takes most of a minute to start on the shared machine
def test_a_stack_is_applied_echoed_and_a_bad_one_rejected(procs: Procs, tmp_path: Path) -> None:
    """`taskctl tasks` sends a stack; status echoes it and its errors; a bad stack is refused.

    The controller then ticks the new tasks; a stack with an unknown frame is rejected with one
    reason naming the field while the loop goes on and the stack in force stays.
    """
    endpoint = free_endpoint()
    serve = procs.start("serve", str(ROBOTS / "iiwa14.toml"), "--listen", endpoint)
    assert wait_until(lambda: "taskctl serve:" in serve.output(), 90), serve.output()  # listening
    robot = procs.start("robot", str(ROBOTS / "iiwa14.toml"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    try:
        status = client.watch("taskctl/iiwa14/status")

        def stack() -> dict[str, Any]:
            value = status.get("task_stack") or {}
            assert isinstance(value, dict)
            return value

        assert wait_until(lambda: stack().get("version") == 0, 90), serve.output()
        assert [t["kind"] for t in stack()["tasks"]] == ["distance", "alignment", "posture"]
        client.put("taskctl/iiwa14/goal", {"position": [0.6, 0.1, 0.6]})
        assert wait_until(lambda: status.get("state") in ("tracking", "converged"), 20)

        path = tmp_path / "stack.toml"
        path.write_text(STACK_TOML)
        sent = procs.start("tasks", "iiwa14", str(path), "--connect", endpoint, "--timeout", "20")
        assert sent.wait(60) == 0, sent.output()
        assert '"version": 1' in sent.output()
        assert wait_until(lambda: stack().get("activation") == 1.0, 20)
        echoed = stack()
        assert echoed["version"] == 1 and echoed["source"] == "the test"
        assert [(t["kind"], t["level"]) for t in echoed["tasks"]] == [
            ("joint_target", 0),
            ("distance", 1),
            ("manipulability", 2),
        ]
        assert echoed["tasks"][0]["target"] == [0.6] and echoed["tasks"][0]["gain"] == 2.0

        # the controller ticks the new stack: its tasks' errors are in status (a busy machine
        # may hold the arm on stale states, so motion itself is not waited for here)
        new_tasks = {"joint_target", "distance", "manipulability"}
        assert wait_until(lambda: set(status.get("tasks") or {}) == new_tasks, 30)
        assert len(status.get("tasks")["manipulability"]) == 7

        bad = {
            "tasks": [
                {"kind": "relative", "level": 0, "frame": "nowhere", "reference": "flange"},
            ]
        }
        client.put(KEY, bad)
        assert wait_until(lambda: stack().get("rejected_stacks") == 1, 10)
        reason = str(stack()["last_rejection"])
        assert reason.startswith("task stack rejected: on 'taskctl/iiwa14/tasks': field ")
        assert "'tasks[0].frame'" in reason and "nowhere" in reason and "\n" not in reason
        tick = int(status.get("tick"))
        assert wait_until(lambda: int(status.get("tick")) > tick + 50, 10)  # the loop goes on
        assert stack()["version"] == 1 and stack()["accepted_stacks"] == 1

        shown = procs.start("tasks", "iiwa14", "--show", "--connect", endpoint)
        assert shown.wait(60) == 0, shown.output()
        assert '"version": 1' in shown.output() and '"rejected_stacks": 1' in shown.output()
    finally:
        client.close()
    assert serve.stop() == 0
    assert robot.stop() == 0


def test_a_bad_stack_file_is_refused_before_sending(procs: Procs, tmp_path: Path) -> None:
    """A stack file with a level out of range: exit 2, one line naming the file and field."""
    path = tmp_path / "bad.toml"
    path.write_text('[[tasks]]\nkind = "posture"\nlevel = 9\n')
    sent = procs.start("tasks", "iiwa14", str(path), "--connect", free_endpoint())
    assert sent.wait(60) == 2
    lines = sent.output().strip().splitlines()
    assert len(lines) == 1 and f"on '{path}': field 'tasks'" in lines[0], lines
    assert "tasks[0].level" in lines[0]
