"""What the robot process says about itself (health) and the resume request, with codecs.

Health, on `taskctl/<robot>/health` at HEALTH_RATE_HZ, published by `taskctl robot`: which
controller holds the lease, whether motion is armed (and if not, what it waits for), the
e-stop latch, and what the guard did with the commands it received (taskctl.robot.guard).
Resume, on `taskctl/<robot>/resume`: `{"schema": 1}` with an optional `source`; it arms
motion after a stop without a new goal (`taskctl resume ROBOT`). Plain JSON objects, in the
style of messages.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from taskctl.errors import MessageError
from taskctl.link.messages import (
    MAX_SOURCE_CHARS,
    SCHEMA_VERSION,
    _dumps,
    _load_object,
    _optional_text,
)

HEALTH_RATE_HZ = 10.0
"""How often the robot process publishes its health [Hz]."""

RESUME_FIELDS = ("schema", "source")


@dataclass(frozen=True)
class RobotHealth:
    """The robot process's own report (docs/protocol.md, Health).

    holder: the lease id of the controller it obeys (None: nobody); contenders: every live
    lease id, oldest first (more than one: a controller ignored the lease). armed: motion is
    allowed; awaiting: why not (None when armed). estop/estop_reason: the latch, persisted
    on the robot's disk. accepted / clamped / dropped / held: commands by outcome since start
    (clamped: over the velocity limit, scaled down; dropped: refused; held: valid but not
    armed); shaped_ticks: ticks whose output the acceleration ramp or the position limits
    changed; stops: disarm events by kind (watchdog, stall, lease, estop, estop_release);
    last_reason: the latest drop, clamp, hold or stop reason. last_seq / epoch: the holder's
    latest. driver / interface: the robot driver; driver_health: its own report. rate_hz:
    the loop's measured rate [Hz]; seq counts health messages; stamp [s, wall clock].
    """

    robot: str
    seq: int
    stamp: float
    driver: str
    interface: str
    holder: str | None = None
    contenders: list[str] = field(default_factory=list)
    armed: bool = False
    awaiting: str | None = None
    estop: bool = False
    estop_reason: str | None = None
    accepted: int = 0
    clamped: int = 0
    dropped: int = 0
    held: int = 0
    shaped_ticks: int = 0
    stops: dict[str, int] = field(default_factory=dict)
    last_reason: str | None = None
    last_seq: int | None = None
    epoch: int | None = None
    rate_hz: float | None = None
    driver_health: dict[str, Any] = field(default_factory=dict)


def encode_health(health: RobotHealth) -> bytes:
    """Serialise a health report as JSON (non-finite numbers become null)."""
    obj: dict[str, Any] = {"schema": SCHEMA_VERSION}
    for f in fields(health):
        value = getattr(health, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        obj[f.name] = value
    return _dumps(obj)


def decode_health(payload: bytes, key: str = "health") -> dict[str, Any]:
    """Parse a health report as a JSON object (clients keep fields they do not know)."""
    obj = _load_object(payload, key, None)
    for name in ("robot", "seq", "holder", "armed", "estop"):
        if name not in obj:
            raise MessageError(name, "missing", key=key)
    return obj


def encode_resume(source: str | None = None) -> bytes:
    """A resume request, optionally naming its sender."""
    obj: dict[str, Any] = {"schema": SCHEMA_VERSION}
    if source is not None:
        obj["source"] = source
    return _dumps(obj)


def decode_resume(payload: bytes, key: str = "resume") -> str | None:
    """Parse a resume request; return its source (None: anonymous)."""
    obj = _load_object(payload, key, RESUME_FIELDS)
    return _optional_text(obj, "source", key, MAX_SOURCE_CHARS)
