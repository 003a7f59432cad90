"""Where a recording goes: its checked target, its per-session file name, its close at exit."""

from __future__ import annotations

import logging
import weakref
from datetime import datetime
from pathlib import Path
from typing import Any

from taskctl.errors import ConfigError

logger = logging.getLogger(__name__)


def check_recording_target(
    path: Path | None, spawn: bool, connect: str | None, flush_every: int
) -> Path | None:
    """Validate a Recorder's destination (raise ConfigError); returns path as a Path."""
    if flush_every < 1:
        raise ConfigError(f"recorder: flush_every must be at least 1, got {flush_every}")
    if path is None and not spawn and connect is None:
        raise ConfigError("recorder: give a file path, spawn=True or a connect URL")
    if path is None:
        return None
    path = Path(path)
    if path.suffix != ".rrd":
        raise ConfigError(f"recording {path}: expected a file name ending in .rrd")
    if not path.parent.is_dir():
        raise ConfigError(f"recording {path}: folder {path.parent} does not exist")
    return path


def recording_path_for(folder: Path, robot_name: str, start: datetime) -> Path:
    """Return `folder/<robot>_<YYYYmmdd-HHMMSS>.rrd`: one file per session.

    The robot name is reduced to letters, digits, '-' and '_' so it is safe in a file name.
    """
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in robot_name) or "robot"
    return Path(folder) / f"{safe}_{start.strftime('%Y%m%d-%H%M%S')}.rrd"


def close_at_exit(ref: weakref.ref[Any]) -> None:
    """Atexit hook of a recorder (Recorder, RecorderProcess): close it if still open."""
    recorder = ref()
    if recorder is not None and not recorder.closed:
        try:
            recorder.close()
        except Exception:  # interpreter shutdown: report, never raise
            logger.exception("closing the recording at exit failed")
