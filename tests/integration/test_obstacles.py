"""Obstacles over Zenoh and in serve TOML: validated, applied between ticks, shown in status."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _taskctl_net import ROBOTS, PlainClient, Procs, free_endpoint, wait_until

pytestmark = pytest.mark.slow

KEY = "taskctl/iiwa14/obstacles"


def _serve_toml(tmp_path: Path, endpoint: str) -> Path:
    path = tmp_path / "serve.toml"
    path.write_text(
        f'robots = ["{ROBOTS / "iiwa14.toml"}"]\n'
        "[collision.iiwa14]\n"
        "enabled = true\n"
        'obstacles = [{ name = "far", shape = "sphere", position = [2.0, 0.0, 0.5], '
        "radius = 0.1 }]\n"
        f'[zenoh]\nlisten = ["{endpoint}"]\n'
    )
    return path


def test_obstacle_sets_are_validated_applied_and_reported(procs: Procs, tmp_path: Path) -> None:
    """TOML set at start; a bad set rejected with one reason, loop on; a good set replaces it.

    The closest pair is in status from the first ticks on (also while idle).
    """
    endpoint = free_endpoint()
    serve = procs.start("serve", "--config", str(_serve_toml(tmp_path, endpoint)))
    assert wait_until(lambda: "taskctl serve:" in serve.output(), 90), serve.output()  # listening
    robot = procs.start("robot", str(ROBOTS / "iiwa14.toml"), "--sim", "--connect", endpoint)
    client = PlainClient(endpoint)
    try:
        status = client.watch("taskctl/iiwa14/status")

        def collision() -> dict[str, object]:
            value = status.get("collision") or {}
            assert isinstance(value, dict)
            return value

        assert wait_until(lambda: collision().get("obstacles") == ["far"], 20), serve.output()
        assert collision()["enabled"] is True
        closest = collision()["closest"]
        assert isinstance(closest, dict) and len(closest["pair"]) == 2

        bad = {
            "obstacles": [{"name": "x", "shape": "sphere", "position": [0, 0, 0], "radius": -1}]
        }
        client.put(KEY, bad)
        assert wait_until(lambda: collision().get("rejected_obstacle_sets") == 1, 10)
        reason = str(collision()["last_rejection"])
        assert reason.startswith("obstacles rejected: on 'taskctl/iiwa14/obstacles': field ")
        assert "'obstacles[0].radius'" in reason and "\n" not in reason
        tick = int(status.get("tick"))
        assert wait_until(lambda: int(status.get("tick")) > tick + 50, 10)  # the loop goes on
        assert collision()["obstacles"] == ["far"]  # the set in force stays

        good = {
            "obstacles": [
                {"name": "ball", "shape": "sphere", "position": [0.3, 0.3, 0.9], "radius": 0.05},
                {
                    "name": "shelf",
                    "shape": "box",
                    "position": [0.0, -0.6, 0.4],
                    "size": [0.3, 0.1, 0.05],
                },
            ]
        }
        client.put(KEY, json.dumps(good).encode())
        assert wait_until(lambda: collision().get("obstacles") == ["ball", "shelf"], 10)
        assert collision()["accepted_obstacle_sets"] == 1
    finally:
        client.close()
    assert serve.stop() == 0
    assert robot.stop() == 0
