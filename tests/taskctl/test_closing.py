"""taskctl.closing.Closing: `with` closes on exit, also when the body raises."""

from __future__ import annotations

import socket

import pytest

from taskctl.closing import Closing
from taskctl.link.session import Link, LinkSettings


class _Counted(Closing):
    def __init__(self) -> None:
        self.calls = 0

    def close(self) -> None:
        self.calls += 1
        self._closed = True


def test_with_returns_the_resource_and_closes_it() -> None:
    with _Counted() as resource:
        assert isinstance(resource, _Counted)
        assert not resource.closed
    assert resource.closed
    assert resource.calls == 1


def test_an_exception_in_the_body_closes_and_propagates() -> None:
    resource = _Counted()
    with pytest.raises(RuntimeError, match="boom"), resource:
        raise RuntimeError("boom")
    assert resource.closed
    assert resource.calls == 1


def test_a_real_link_is_closed_after_its_block() -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{sock.getsockname()[1]}"
    with Link.open(LinkSettings(listen=(endpoint,)), "listen") as link:
        assert not link.closed
    assert link.closed
    link.close()  # idempotent
