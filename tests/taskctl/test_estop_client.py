"""`taskctl estop`'s payload is the EStop schema's, and the client stays free of numpy."""

from __future__ import annotations

import subprocess
import sys

import pytest

from taskctl.cli.estop import estop_payload
from taskctl.errors import ConfigError
from taskctl.link.messages import EStop, decode_estop, encode_estop


def test_payload_is_what_the_receivers_decode_and_encode() -> None:
    """The client's bytes decode to the EStop it means, and equal encode_estop's bytes."""
    for release, reason, source in [(False, "door open", "pendant"), (True, None, None)]:
        payload = estop_payload(release, reason, source)
        estop = EStop(engage=not release, reason=reason, source=source)
        assert decode_estop(payload) == estop
        assert payload == encode_estop(estop)


@pytest.mark.parametrize(("reason", "source"), [("", None), ("a\nb", None), (None, "x" * 65)])
def test_a_reason_or_source_the_receivers_refuse_is_refused_here(
    reason: str | None, source: str | None
) -> None:
    """A text that would make the release malformed (and so an engage) is a ConfigError."""
    with pytest.raises(ConfigError, match="expected 1 to"):
        estop_payload(True, reason, source)


@pytest.mark.slow  # a fresh interpreter: 8 s on a busy machine
def test_the_client_does_not_import_numpy() -> None:
    """Importing the e-stop client loads msgspec and zenoh but not numpy (it must act fast)."""
    code = "import sys, taskctl.cli.estop; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
