"""`taskctl estop ROBOT [--release]`: the e-stop client, built to act fast.

It imports only the Zenoh link (no numpy, no controller, no solver, no Rerun; check with
`python -X importtime -m taskctl estop ...`), opens a client session, waits only until a
subscriber matches (the controller or the robot), puts the message reliably and exits. The
message is checked here as the receivers will check it: a release that they would read as
malformed would engage instead, so a bad `--reason` or `--source` exits 2 before anything is
sent.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path
from typing import Any

import msgspec

from taskctl.errors import ConfigError
from taskctl.exit_codes import EXIT_OK
from taskctl.link.schemas import MAX_REASON_CHARS, MAX_SOURCE_CHARS, EStopMessage
from taskctl.link.session import Link, LinkSettings, estop_key
from taskctl.runtime.signals import run_with_signals

EXIT_NOBODY = 1
"""No subscriber matched before --wait: published anyway, exit 1."""


def _text(value: str | None, flag: str, limit: int) -> str | None:
    if value is None:
        return None
    if not 0 < len(value) <= limit or not value.isprintable():
        raise ConfigError(f"{flag}: expected 1 to {limit} printable characters, got {value!r}")
    return value


def estop_payload(release: bool, reason: str | None, source: str | None) -> bytes:
    """The e-stop message (docs/protocol.md, E-stop; schemas.EStopMessage), checked."""
    message = EStopMessage(
        engage=None if release else True,
        release=True if release else None,
        reason=_text(reason, "--reason", MAX_REASON_CHARS),
        source=_text(source, "--source", MAX_SOURCE_CHARS),
    )
    return msgspec.json.encode(message)


def estop_command(args: Any) -> int:
    """Engage (default) or, with --release, release a robot's e-stop; exit 1 if nobody heard."""
    key = estop_key(args.robot)
    payload = estop_payload(args.release, args.reason, args.source)
    settings = LinkSettings(
        connect=tuple(args.connect or ()),
        config_file=None if args.zenoh_config is None else Path(args.zenoh_config),
    )

    def body(stop: threading.Event) -> int:
        with Link.open(settings, "connect") as link:
            pub = link.publisher(key, reliable=True)
            matched = pub.wait_matched(args.wait)
            pub.put(payload)
            if not matched:
                print(
                    f"taskctl estop: nobody subscribes to {key} (is `taskctl serve` or "
                    f"`taskctl robot` running for {args.robot!r}?); published anyway",
                    file=sys.stderr,
                )
                return EXIT_NOBODY
            print(f"{key} {payload.decode()}", flush=True)
            stop.wait(0.02)  # let the sample leave before the session closes (best effort)
        return EXIT_OK

    return run_with_signals(body, "taskctl estop")
