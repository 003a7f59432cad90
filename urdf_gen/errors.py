"""Errors raised by urdf_gen."""

from __future__ import annotations

from pathlib import Path


class UrdfGenError(Exception):
    """Base class of every error urdf_gen raises on bad input."""


class RobotFileError(UrdfGenError):
    """A robot file is malformed: says which file, which line (1-based, 0 if none) and what."""

    def __init__(self, path: str | Path, line: int, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.detail = message
        where = f"{self.path}:{line}" if line > 0 else self.path
        super().__init__(f"{where}: {message}")
