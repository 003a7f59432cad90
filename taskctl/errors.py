"""The exceptions taskctl raises; every one derives from TaskctlError."""

from __future__ import annotations


class TaskctlError(Exception):
    """Base class of every error taskctl raises on bad input or a failed operation."""


class ModelError(TaskctlError):
    """A robot model cannot be built (bad URDF, unknown frame, unsupported joint)."""


class TaskDefinitionError(TaskctlError):
    """A task or limit was given invalid parameters."""


class SolverError(TaskctlError):
    """A solver name is unknown or a solver failed in a way the caller must handle."""


class MessageError(TaskctlError):
    """A wire message is malformed: names the key and the field."""

    def __init__(self, field: str, message: str, *, key: str | None = None) -> None:
        self.field = field
        self.key = key
        self.detail = message
        where = f"on {key!r}: " if key else ""
        super().__init__(f"{where}field {field!r}: {message}")


class LinkError(TaskctlError):
    """A Zenoh session or endpoint cannot be opened or used."""


class ConfigError(TaskctlError):
    """A configuration file or flag is invalid."""
