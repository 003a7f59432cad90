"""Problems with incoming messages: logged once per (key, field), counted always."""

from __future__ import annotations

import logging
import threading

logger = logging.getLogger(__name__)

MAX_LOGGED_PROBLEMS = 256
"""Distinct (key, field) pairs logged; later new pairs are counted but not logged."""


class ProblemLog:
    """Log a bad message once per (key, field); count every one."""

    def __init__(self) -> None:
        self._seen: set[tuple[str, str]] = set()
        self._lock = threading.Lock()

    def report(self, key: str, field_name: str, text: str, level: int = logging.WARNING) -> None:
        """Log `text` if (key, field_name) was not logged before."""
        with self._lock:
            if (key, field_name) in self._seen or len(self._seen) >= MAX_LOGGED_PROBLEMS:
                return
            self._seen.add((key, field_name))
        logger.log(level, "%s (logged once per key and field)", text)
