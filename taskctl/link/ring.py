"""A subscriber without a Python callback: Zenoh keeps the newest samples in a ring.

Zenoh's receiving thread stores each sample in the ring (dropping the oldest when full)
without taking the interpreter lock, so a flood on one key cannot delay the callbacks of other
keys (an e-stop, a joint state); the owner drains the ring from its own thread.
(Link.subscribe_latest declares one.)
"""

from __future__ import annotations

from typing import Any

import zenoh


class LatestSamples:
    """The ring of a `Link.subscribe_latest` subscriber."""

    def __init__(self, subscriber: Any) -> None:
        self._subscriber = subscriber

    def drain(self, limit: int) -> list[bytes]:
        """Up to `limit` PUT payloads from the ring, oldest first, removing them.

        Empty when none. The limit bounds one call's work while samples keep arriving (a flood
        refills the ring as fast as it is read); the rest stay for the next call.
        """
        out: list[bytes] = []
        try:
            for _ in range(limit):
                sample = self._subscriber.try_recv()
                if sample is None:
                    break
                if sample.kind == zenoh.SampleKind.PUT:
                    out.append(sample.payload.to_bytes())
        except zenoh.ZError:  # the session closed
            pass
        return out
