"""The robot's e-stop latch on disk, so that it survives restarting any process.

One small JSON file per robot, `<state dir>/<robot>.estop`: present means engaged, with the
reason and when (wall clock [s]); `estop --release` removes it. Written atomically (a temporary
file, fsync, rename), so a crash leaves the old file or the new one, never half of one. A file
that exists but cannot be read or parsed counts as engaged: the safe reading of a damaged latch.

The state directory: `--state-dir`, else $TASKCTL_STATE_DIR, else $XDG_STATE_HOME/taskctl,
else ~/.local/state/taskctl.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from taskctl.errors import ConfigError

STATE_DIR_ENV = "TASKCTL_STATE_DIR"
SUFFIX = ".estop"


def default_state_dir() -> Path:
    """Where latch files go when no --state-dir is given (see the module docstring)."""
    explicit = os.environ.get(STATE_DIR_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_STATE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".local" / "state"
    return base / "taskctl"


@dataclass(frozen=True)
class LatchState:
    """What the file says: engaged, and why (None when not engaged)."""

    engaged: bool
    reason: str | None = None


class LatchFile:
    """The e-stop latch file of one robot."""

    def __init__(self, state_dir: Path, robot: str) -> None:
        self.path = state_dir / f"{robot}{SUFFIX}"

    def read(self) -> LatchState:
        """The latch as persisted; an unreadable or damaged file reads as engaged."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return LatchState(False)
        except OSError as exc:
            return LatchState(True, f"latch file {self.path} unreadable ({exc.strerror})")
        try:
            obj = json.loads(text)
            reason = obj["reason"] if isinstance(obj, dict) else None
        except (ValueError, KeyError):
            reason = None
        if not isinstance(reason, str):
            return LatchState(True, f"latch file {self.path} is damaged: treated as engaged")
        return LatchState(True, reason)

    def engage(self, reason: str, wall: float) -> None:
        """Persist an engaged latch: reason, wall-clock stamp [s].

        Raise ConfigError if the file cannot be written.
        """
        data = json.dumps({"schema": 1, "engaged": True, "reason": reason, "stamp": wall})
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(data + "\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            raise ConfigError(f"cannot write the e-stop latch {self.path}: {exc}") from exc

    def release(self) -> None:
        """Remove the latch (a release); raise ConfigError if it cannot be removed."""
        try:
            self.path.unlink(missing_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot remove the e-stop latch {self.path}: {exc}") from exc

    def __repr__(self) -> str:
        return f"LatchFile(path={str(self.path)!r})"
