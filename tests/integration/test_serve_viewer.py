"""`taskctl serve --connect rerun+http://...`: the daemon streams its session to a live viewer."""

from __future__ import annotations

from pathlib import Path

import pytest
from _taskctl_net import Procs, RerunServer, free_endpoint, wait_until

from taskctl.record.entities import JOINT_POSITION
from taskctl.record.reader import RecordingData

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def test_serve_streams_ticks_to_a_viewer_url(procs: Procs, rerun_server: RerunServer) -> None:
    """A Rerun server (rerun --save) on loopback receives serve's joint positions, live."""
    endpoint = free_endpoint()
    robot_file = str(ROBOTS / "zrobot.dh")
    serve = procs.start("serve", robot_file, "--listen", endpoint, "--connect", rerun_server.url)
    procs.start("robot", robot_file, "--sim", "--connect", endpoint)

    def ticks_arrived() -> bool:
        try:
            return len(RecordingData(rerun_server.saved).scalars(JOINT_POSITION)[0]) > 100
        except Exception:  # the file is still being written
            return False

    assert wait_until(ticks_arrived, 30), serve.output()
    assert serve.stop() == 0, serve.output()


def test_two_viewer_urls_are_a_clean_error(procs: Procs) -> None:
    """Two rerun+http URLs: exit 2 with one line, before anything starts."""
    url = "rerun+http://127.0.0.1:9/proxy"
    serve = procs.start(
        "serve", str(ROBOTS / "zrobot.dh"), "--listen", free_endpoint(), "--connect", url,
        "--connect", url,
    )  # fmt: skip
    assert serve.wait(20) == 2
    assert "one viewer URL at most" in serve.output()
    assert "Traceback" not in serve.output()
