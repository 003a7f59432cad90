"""`taskctl view FILE.rrd`: open a recording in the viewer that ships with rerun-sdk.

The native viewer needs a display. Where there is none (Linux without DISPLAY or
WAYLAND_DISPLAY) the command says how to open the file elsewhere and exits 3; `--web` serves
the web viewer on 127.0.0.1 instead, which a browser on this machine (or through an SSH
tunnel) can open.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from types import FrameType

from taskctl.errors import ConfigError
from taskctl.exit_codes import EXIT_OK

EXIT_NO_VIEWER = 3
"""The viewer could not start: no display, or the viewer executable is missing."""

RRD_MAGIC = b"RRF"
"""Every .rrd file starts with these bytes (then a format version digit)."""


def check_recording(path: Path) -> Path:
    """Return `path` if it names a readable Rerun recording, else raise ConfigError."""
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    if not path.is_file():
        raise ConfigError(f"{path}: not a file")
    if path.suffix != ".rrd":
        raise ConfigError(f"{path}: expected a Rerun recording ending in .rrd")
    try:
        with path.open("rb") as fh:
            head = fh.read(len(RRD_MAGIC))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    if head != RRD_MAGIC:
        raise ConfigError(f"{path}: not a Rerun recording (no RRF header)")
    return path


def viewer_command() -> list[str]:
    """The viewer binary that rerun-sdk ships, else the `rerun` script, else `python -m rerun`.

    The binary first: the `rerun` script runs it as a child process of its own, and stopping
    the script leaves that child running.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).with_name("rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return [str(binary)]
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which("rerun")
    if found is not None:
        return [found]
    return [sys.executable, "-m", "rerun"]


def has_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """True where a native window can open: always off Linux, else with DISPLAY/WAYLAND."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if not plat.startswith("linux"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def no_display_message(path: Path) -> str:
    """What to do instead, for a machine without a display."""
    return (
        "taskctl view: error: cannot open the viewer: no display (DISPLAY and WAYLAND_DISPLAY "
        "are unset)\n"
        f"  on a machine with a display:   rerun {path}\n"
        f"  or serve the web viewer here:  taskctl view --web {path}\n"
        f"    (= rerun --web-viewer --bind 127.0.0.1 {path}, then open the printed URL,\n"
        f"     e.g. through `ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 <host>`)\n"
    )


def view_command(args: argparse.Namespace) -> int:
    """Run `taskctl view`: validate the file, then start the native or the web viewer."""
    path = check_recording(Path(args.recording))
    base = viewer_command()
    if args.web:
        cmd = [
            *base,
            "--web-viewer",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(args.web_port),
            "--port",
            str(args.grpc_port),
            str(path),
        ]
        print(
            f"serving the web viewer for {path} at http://127.0.0.1:{args.web_port} "
            "(Ctrl-C stops it)",
            file=sys.stderr,
        )
    else:
        if not has_display():
            sys.stderr.write(no_display_message(path))
            return EXIT_NO_VIEWER
        cmd = [*base, str(path)]
    try:
        proc = subprocess.Popen(cmd)
    except OSError as exc:
        print(f"taskctl view: error: cannot start the viewer {cmd[0]}: {exc}", file=sys.stderr)
        return EXIT_NO_VIEWER
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        code = proc.wait()
    except KeyboardInterrupt:  # Ctrl-C, SIGINT or SIGTERM to this process: stop the viewer too
        proc.terminate()
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        return EXIT_OK
    finally:
        signal.signal(signal.SIGTERM, previous)
    return EXIT_OK if code == 0 else EXIT_NO_VIEWER


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt
