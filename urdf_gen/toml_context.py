"""Where a TOML robot file says what: key and table lines, checked values, file:line errors."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from urdf_gen.errors import RobotFileError
from urdf_gen.robot_file import (
    physical_lines,
)


class KeyLines:
    """Line numbers of keys and table headers in TOML text, found by a line scan."""

    _ARRAY = re.compile(r"\s*\[\[\s*([A-Za-z0-9_.-]+)\s*\]\]")
    _TABLE = re.compile(r"\s*\[\s*([A-Za-z0-9_.-]+)\s*\]")
    _KEY = re.compile(r"\s*([A-Za-z0-9_-]+(?:\s*\.\s*[A-Za-z0-9_-]+)*)\s*=")

    def __init__(self, text: str) -> None:
        self.keys: dict[tuple[str, int, str], int] = {}
        self.headers: dict[tuple[str, int], int] = {}
        counts: dict[str, int] = {}
        section: tuple[str, int] = ("", 0)
        for number, raw in enumerate(physical_lines(text), start=1):
            if m := self._ARRAY.match(raw):
                name = m.group(1)
                section = (name, counts.get(name, 0))
                counts[name] = section[1] + 1
                self.headers.setdefault(section, number)
            elif m := self._TABLE.match(raw):
                section = (m.group(1), 0)
                self.headers.setdefault(section, number)
            elif m := self._KEY.match(raw):
                key = re.sub(r"\s+", "", m.group(1))
                parts = key.split(".")
                for k in range(1, len(parts) + 1):
                    self.keys.setdefault((section[0], section[1], ".".join(parts[:k])), number)

    def line(self, section: str, index: int = 0, key: str | None = None) -> int:
        """Line of `key` in table `section` (array element `index`), else of the table."""
        if key is not None:
            if (found := self.keys.get((section, index, key))) is not None:
                return found
            head, _, rest = section.partition(".")
            if rest and (found := self.keys.get((head, 0, f"{rest}.{key}"))) is not None:
                return found
            if rest and (found := self.keys.get((head, 0, rest))) is not None:
                return found
        if (found := self.headers.get((section, index))) is not None:
            return found
        head, _, rest = section.partition(".")
        return self.keys.get((head, 0, rest), 0) if rest else 0


class TomlContext:
    """The file being parsed, for error messages."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = KeyLines(text)

    def fail(self, section: str, index: int, key: str | None, message: str) -> RobotFileError:
        """Build the error for `key` of `section`[index]."""
        return RobotFileError(self.path, self.lines.line(section, index, key), message)

    def table(
        self, value: object, section: str, index: int, what: str, allowed: Sequence[str]
    ) -> Mapping[str, Any]:
        """Check that `value` is a table with only `allowed` keys."""
        if not isinstance(value, dict):
            raise self.fail(section, index, None, f"{what} must be a table")
        for key in value:
            if key not in allowed:
                raise self.fail(
                    section,
                    index,
                    key,
                    f"{what}: unknown key {key!r}; expected one of {', '.join(allowed)}",
                )
        return value

    def number(
        self, table: Mapping[str, Any], section: str, index: int, key: str, what: str, unit: str
    ) -> float:
        """Return table[key] as a finite float."""
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(
                section, index, key, f"{what} must be a number in {unit}, got {value!r}"
            )
        if not math.isfinite(value):
            raise self.fail(
                section, index, key, f"{what} must be a finite number in {unit}, got {value!r}"
            )
        return float(value)

    def string(
        self, table: Mapping[str, Any], section: str, index: int, key: str, what: str
    ) -> str:
        """Return table[key], which must be a string."""
        value = table[key]
        if not isinstance(value, str):
            raise self.fail(section, index, key, f"{what} must be a string, got {value!r}")
        return value

    def numbers(
        self,
        table: Mapping[str, Any],
        section: str,
        key: str,
        what: str,
        count: int,
        unit: str,
    ) -> tuple[float, ...]:
        """Return table[key] as a tuple of `count` finite floats."""
        value = table[key]
        ok = isinstance(value, list) and len(value) == count
        if ok:
            ok = all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
        if not ok:
            raise self.fail(
                section, 0, key, f"{what} must be {count} finite numbers in {unit}, got {value!r}"
            )
        return tuple(float(v) for v in value)
