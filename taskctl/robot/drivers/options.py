"""Driver options: ``--driver-option KEY=VALUE`` text parsed into checked numbers and names."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from taskctl.errors import ConfigError

FloatArray = NDArray[np.float64]


class DriverOptions:
    """Read a driver's options once each; `finish()` rejects any key nobody read.

    Errors are one line: ``driver 'mujoco': option 'kp': expected a positive number, got 'x'``.
    """

    def __init__(self, driver: str, options: Mapping[str, str]) -> None:
        self.driver = driver
        self._options = dict(options)
        self._known: list[str] = []

    def _error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"driver {self.driver!r}: option {key!r}: {message}")

    def _take(self, key: str) -> str | None:
        self._known.append(key)
        return self._options.pop(key, None)

    def number(
        self, key: str, default: float, *, minimum: float = 0.0, positive: bool = False
    ) -> float:
        """A finite number >= minimum (> minimum when positive)."""
        text = self._take(key)
        if text is None:
            return default
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        ok = math.isfinite(value) and (value > minimum if positive else value >= minimum)
        if not ok:
            bound = f"> {minimum:g}" if positive else f">= {minimum:g}"
            raise self._error(key, f"expected a finite number {bound}, got {text!r}")
        return value

    def vector(self, key: str, default: FloatArray, *, positive: bool = False) -> FloatArray:
        """One number for every joint, or a comma-separated list of len(default) numbers."""
        text = self._take(key)
        if text is None:
            return np.array(default, dtype=float)
        n = len(default)
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = [math.nan]
        if len(values) == 1:
            values = values * n
        arr = np.array(values, dtype=float)
        ok = arr.shape == (n,) and bool(np.all(np.isfinite(arr)))
        ok = ok and bool(np.all(arr > 0.0) if positive else np.all(arr >= 0.0))
        if not ok:
            sign = "positive" if positive else "non-negative"
            raise self._error(key, f"expected 1 or {n} {sign} numbers, got {text!r}")
        return arr

    def text(self, key: str, default: str) -> str:
        """Free text (a topic, an endpoint list); the driver checks its meaning."""
        text = self._take(key)
        return default if text is None else text

    def optional_vector(self, key: str, n: int, *, positive: bool = False) -> FloatArray | None:
        """Like vector() for n joints, but None when the option is not given."""
        if key not in self._options:
            self._known.append(key)
            return None
        return self.vector(key, np.zeros(n), positive=positive)

    def choice(self, key: str, default: str, choices: Sequence[str]) -> str:
        """One of `choices`."""
        text = self._take(key)
        if text is None:
            return default
        if text not in choices:
            raise self._error(key, f"expected one of {', '.join(choices)}, got {text!r}")
        return text

    def flag(self, key: str, default: bool) -> bool:
        """on/off, true/false, 1/0, yes/no."""
        text = self._take(key)
        if text is None:
            return default
        lowered = text.lower()
        if lowered in ("1", "true", "on", "yes"):
            return True
        if lowered in ("0", "false", "off", "no"):
            return False
        raise self._error(key, f"expected on or off, got {text!r}")

    def finish(self) -> None:
        """Raise ConfigError if an option was given that the driver does not have."""
        if self._options:
            key = sorted(self._options)[0]
            known = ", ".join(sorted(self._known)) or "none"
            raise ConfigError(f"driver {self.driver!r}: unknown option {key!r}; options: {known}")


def parse_option_pairs(pairs: Sequence[str], flag: str = "--driver-option") -> dict[str, str]:
    """``["kp=400", "mode=position"]`` → ``{"kp": "400", "mode": "position"}``."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"{flag} expects KEY=VALUE, got {pair!r}")
        out[key] = value.strip()
    return out
