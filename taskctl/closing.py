"""`Closing`: the context-manager half of a resource that has an idempotent close()."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closing:
    """A base for resources with an idempotent `close()` that sets `self._closed`.

    `with resource:` closes it on exit, and `closed` tells whether close() has run.
    """

    _closed: bool = False

    def close(self) -> None:
        """Release the resource (subclasses); must set `self._closed` and be idempotent."""
        raise NotImplementedError

    @property
    def closed(self) -> bool:
        """True once close() has run."""
        return self._closed

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
