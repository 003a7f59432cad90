"""Zenoh's errors in words: one line, without Rust source locations or Debug structures."""

from __future__ import annotations

import re

_RUST_LOCATION = re.compile(r"\s*at /\S+?\.rs:\d+\.?")


_RUST_DEBUG_MESSAGE = re.compile(r'\w+\(Message \{ msg: "((?:[^"\\]|\\.)*)".*\}\)', re.DOTALL)
"""Rust's Debug text of a config error, e.g. `Json5Err(Message { msg: "...", location: ... })`."""
_RUST_SINGLE = re.compile(r"\[?Single\(([^()]*)\)\]?")
"""An endpoint list printed with Debug, e.g. `[Single(tcp/127.0.0.1:7447)]`."""


def clean_cause(exc: BaseException) -> str:
    """One line from a Zenoh error, in words: no Rust source locations nor Debug structures.

    `Json5Err(Message { msg: "M", location: ... })` becomes M; `[Single(EP)]` becomes EP.
    """
    text = _RUST_LOCATION.sub("", str(exc))
    if m := _RUST_DEBUG_MESSAGE.search(text):
        text = text[: m.start()] + m[1].replace('\\"', '"') + text[m.end() :]
    text = _RUST_SINGLE.sub(r"\1", text)
    return " ".join(text.split()) or type(exc).__name__


def zenoh_error_line(exc: BaseException) -> str:
    """Zenoh's error message in one line, without the Rust source location it appends.

    A JSON5 syntax error (a multi-line pest report) becomes ``line L, column C: expected ...``.
    """
    text = str(exc)
    where = re.search(r"-->\s*(\d+):(\d+)", text)
    expected = re.search(r"^\s*=\s*(.+?)\s*$", text, re.MULTILINE)
    if where and expected:
        text = f"line {where[1]}, column {where[2]}: {expected[1]}"
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", text)  # " at /root/.cargo/.../lib.rs:1486."
    return " ".join(text.split()).rstrip(".")
