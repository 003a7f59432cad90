"""The robot's view of the controller lease: which controller's token came first and lives.

Controllers declare the liveliness token `taskctl/<robot>/lease/<id>` (taskctl.link.session.lease).
The robot watches `taskctl/<robot>/lease/*` and keeps the live ids in the order it saw them
appear; the holder is the oldest live one. Only the holder's commands move the arm
(taskctl.robot.guard). When the holder's token goes (its session closed, or Zenoh's lease on
its transport expired), the next oldest, if any, becomes the holder, which disarms the guard.
"""

from __future__ import annotations

LEASE_LEAF = "lease"


def lease_id_of(key: str) -> str | None:
    """The controller id in a lease token key `taskctl/<robot>/lease/<id>`, or None."""
    parts = key.split("/")
    if len(parts) == 4 and parts[2] == LEASE_LEAF and parts[3]:
        return parts[3]
    return None


class LeaseView:
    """Live lease tokens in order of appearance; `holder` is the oldest (None: no lease)."""

    def __init__(self) -> None:
        self._alive: dict[str, None] = {}  # insertion-ordered

    def on_change(self, key: str, alive: bool) -> None:
        """A lease token appeared (alive) or went away."""
        holder_id = lease_id_of(key)
        if holder_id is None:
            return
        if alive:
            self._alive.setdefault(holder_id, None)
        else:
            self._alive.pop(holder_id, None)

    @property
    def holder(self) -> str | None:
        """The controller holding the lease, or None."""
        return next(iter(self._alive), None)

    @property
    def contenders(self) -> list[str]:
        """Every live lease id, oldest first (more than one: someone ignored the lease)."""
        return list(self._alive)

    def __repr__(self) -> str:
        return f"LeaseView(alive={self.contenders})"
