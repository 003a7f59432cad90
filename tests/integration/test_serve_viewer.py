"""`taskctl serve --connect rerun+http://...`: the daemon streams its session to a live viewer."""

from __future__ import annotations

import socket
import subprocess
from pathlib import Path

import rerun_cli
from _taskctl_net import Procs, free_endpoint, wait_until

from taskctl.recording import JOINT_POSITION, RecordingData

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_serve_streams_ticks_to_a_viewer_url(procs: Procs, tmp_path: Path) -> None:
    """A Rerun server (rerun --save) on loopback receives serve's joint positions, live."""
    port = _free_port()
    saved = tmp_path / "streamed.rrd"
    rerun = str(Path(rerun_cli.__file__).with_name("rerun"))  # the binary: the `rerun` script
    # would run it as a child that outlives the script when the test stops it
    viewer = subprocess.Popen(
        [rerun, "--bind", "127.0.0.1", "--port", str(port), "--save", str(saved)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert wait_until(saved.exists, 20), "rerun --save did not start"
        endpoint = free_endpoint()
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        robot_file = str(ROBOTS / "zrobot.dh")
        serve = procs.start("serve", robot_file, "--listen", endpoint, "--connect", url)
        procs.start("robot", robot_file, "--sim", "--connect", endpoint)

        def ticks_arrived() -> bool:
            try:
                return len(RecordingData(saved).scalars(JOINT_POSITION)[0]) > 100
            except Exception:  # the file is still being written
                return False

        assert wait_until(ticks_arrived, 30), serve.output()
        assert serve.stop() == 0, serve.output()
    finally:
        viewer.terminate()
        try:
            viewer.wait(10)
        except subprocess.TimeoutExpired:
            viewer.kill()
            viewer.wait(5)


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
