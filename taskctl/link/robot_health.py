"""What the robot process says about itself (health) and the resume request: their codecs.

Health, on `taskctl/<robot>/health` at HEALTH_RATE_HZ, published by `taskctl robot`: which
controller holds the lease, whether motion is armed (and if not, what it waits for), the
e-stop latch, and what the guard did with the commands it received (taskctl.robot.guard).
Resume, on `taskctl/<robot>/resume`: `{"schema": 1}` with an optional `source`; it arms
motion after a stop without a new goal (`taskctl resume ROBOT`). Both are Structs of
taskctl.link.schemas, coded like the other messages (taskctl.link.messages).
"""

from __future__ import annotations

from typing import Any

import msgspec

from taskctl.link.messages import ENCODER, decode_message, decode_report, printable
from taskctl.link.schemas import ResumeMessage
from taskctl.link.schemas import RobotHealth as RobotHealth

HEALTH_RATE_HZ = 10.0
"""How often the robot process publishes its health [Hz]."""

_RESUME = msgspec.json.Decoder(ResumeMessage)


def encode_health(health: RobotHealth) -> bytes:
    """Serialise a health report as JSON (non-finite numbers become null)."""
    return ENCODER.encode(health)


def decode_health(payload: bytes, key: str = "health") -> dict[str, Any]:
    """Parse a health report, checked against RobotHealth, as a JSON object.

    Clients keep the fields they do not know (health grows within a schema version).
    """
    return decode_report(payload, key, RobotHealth)


def encode_resume(source: str | None = None) -> bytes:
    """A resume request, optionally naming its sender."""
    return ENCODER.encode(ResumeMessage(source=source))


def decode_resume(payload: bytes, key: str = "resume") -> str | None:
    """Parse a resume request; return its source (None: anonymous)."""
    return printable(decode_message(payload, key, _RESUME).source, "source", key)
