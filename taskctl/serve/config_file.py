"""The serve config file's schema, as typed msgspec Structs, and its one-line errors.

`ServeFile` is what a serve TOML file (or the `metadata.taskctl` object of a Zenoh JSON5 file)
may hold; msgspec checks every type, the tables' keys and the vectors' sizes in one pass
(`read_serve_file`). Value ranges that flags can also set (rates, timeouts, the solver name)
are checked once the flags are applied, by taskctl.serve.config.ServeConfig.validate; the
envelope's own checks are taskctl.serve.envelope's.

Each field's `Meta(extra={"expected": ...})` says what it must be, for the error message:
`serve.toml: envelope.ur5: workspace_sphere.center must be 3 numbers [m], got [0, 0]`.
Lengths in metres, speeds in m/s and rad/s, accelerations in rad/s² (or m/s²), rates in Hz.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any

import msgspec
from msgspec import Meta, Struct
from msgspec import inspect as mi

from taskctl.errors import ConfigError
from taskctl.runtime.realtime import REALTIME_PRIORITY_MAX


def _must_be(phrase: str) -> Meta:
    return Meta(extra={"expected": phrase})


Number = Annotated[float, _must_be("a number")]
Point = Annotated[list[Number], Meta(min_length=3, max_length=3), _must_be("3 numbers [m]")]
FilePath = Annotated[str, _must_be("a path")]

BOX = "{ lower = [x, y, z], upper = [x, y, z] } [m]"
SPHERE = "{ center = [x, y, z], radius = r } [m]"


class _Table(Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A TOML table: unknown keys are refused."""


class BoxTable(_Table, frozen=True, kw_only=True):
    """workspace_box: the corners of an axis-aligned box [m], base frame."""

    lower: Point
    upper: Point


class SphereTable(_Table, frozen=True, kw_only=True):
    """workspace_sphere: a ball [m], base frame."""

    center: Point
    radius: Number


class EnvelopeTable(_Table, frozen=True, kw_only=True):
    """[envelope.<robot>]: the safety envelope of one robot (taskctl.serve.envelope)."""

    workspace_box: Annotated[BoxTable, _must_be(BOX)] | None = None
    workspace_sphere: Annotated[SphereTable, _must_be(SPHERE)] | None = None
    max_goal_step_m: Number | None = None
    max_joint_acceleration: (
        Annotated[float | list[Number], _must_be("a number or a list of numbers")] | None
    ) = None
    max_ee_linear_speed: Number | None = None
    max_ee_angular_speed: Number | None = None


class ZenohTable(_Table, frozen=True, kw_only=True):
    """[zenoh]: the session (a Zenoh JSON5 file, the mode, endpoints to listen on, connect to)."""

    config: FilePath | None = None
    mode: Annotated[str, _must_be("a string")] | None = None
    listen: Annotated[list[str], _must_be("a list of endpoints")] = []
    connect: Annotated[list[str], _must_be("a list of endpoints")] = []


class ServeFile(_Table, frozen=True, kw_only=True):
    """A serve config file (deploy/serve.toml); every key optional, absent: the default."""

    robots: Annotated[list[str], _must_be("a list of file paths")] | None = None
    rate_hz: Number | None = None
    status_rate_hz: Number | None = None
    solver: Annotated[str, _must_be("a string")] | None = None
    qp: Annotated[str, _must_be("a string")] | None = None
    state_timeout_s: Number | None = None
    record: FilePath | None = None
    recording_dir: FilePath | None = None
    goal_rate_hz: Number | None = None
    goal_burst: Number | None = None
    goal_total_rate_hz: Number | None = None
    realtime_priority: (
        Annotated[
            int,
            Meta(ge=0, le=REALTIME_PRIORITY_MAX),
            _must_be(
                f"an integer from 1 to {REALTIME_PRIORITY_MAX} (SCHED_FIFO priority; 0: off)"
            ),
        ]
        | None
    ) = None
    fixed_rate: Annotated[bool, _must_be("true or false")] | None = None
    envelope: (
        Annotated[
            dict[str, EnvelopeTable], _must_be("a table of robot names ([envelope.<robot>])")
        ]
        | None
    ) = None
    collision: (
        Annotated[
            dict[str, dict[str, Any]],
            _must_be("a table of robot names ([collision.<robot>])"),
        ]
        | None
    ) = None
    """Checked by taskctl.serve.collision_config (its keys, obstacles, distances)."""
    stack: (
        Annotated[
            dict[str, dict[str, Any]],
            _must_be("a table of robot names ([stack.<robot>])"),
        ]
        | None
    ) = None
    """Checked by taskctl.serve.stack_config (the tasks message's fields)."""
    zenoh: Annotated[ZenohTable, _must_be("a table")] | None = None


TOP_KEYS = ServeFile.__struct_fields__
ENVELOPE_KEYS = EnvelopeTable.__struct_fields__
ZENOH_KEYS = ZenohTable.__struct_fields__

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_STEP = re.compile(r"\.(\w+)|\[(\d+)\]")
_UNKNOWN = re.compile(r"unknown field `([^`]*)`")


def read_serve_file(table: dict[str, Any], path: Path, prefix: str = "") -> ServeFile:
    """The table as a ServeFile, or ConfigError naming the file, the key and what it must be.

    prefix: where the table sits in the file ("metadata.taskctl." in a Zenoh file).
    """
    try:
        return msgspec.convert(table, ServeFile)
    except msgspec.ValidationError as exc:
        envelopes = table.get("envelope")
        if "$.envelope[...]" in str(exc) and isinstance(envelopes, dict):
            for robot, sub in envelopes.items():  # msgspec does not name the key: find it
                where = f"{path}: {prefix}envelope.{robot}"
                if not isinstance(sub, dict):
                    keys = ", ".join(ENVELOPE_KEYS)
                    raise ConfigError(f"{where} must be a table; keys: {keys}") from exc
                try:
                    msgspec.convert(sub, EnvelopeTable)
                except msgspec.ValidationError as sub_exc:
                    error = _config_error(sub_exc, sub, EnvelopeTable, f"{where}: ", "")
                    raise error from exc
        raise _config_error(exc, table, ServeFile, f"{path}: ", prefix) from exc


def _config_error(
    exc: msgspec.ValidationError,
    table: dict[str, Any],
    struct: type[Struct],
    head: str,
    prefix: str,
) -> ConfigError:
    """`<head><prefix><key> must be <what>, got <value>`, or `<head>unknown key ...`."""
    found = _AT.match(str(exc))
    what, path = (found["what"], found["path"] or "") if found else (str(exc), "")
    steps: list[str | int] = [name or int(index) for name, index in _STEP.findall(path)]
    info: mi.Type = mi.type_info(struct)
    phrases: list[str | None] = []
    for step in steps:
        info, phrase = _step(info, step)
        phrases.append(phrase)
    while len(phrases) > 1 and phrases[-1] is None and isinstance(steps[-1], int):
        steps, phrases = steps[:-1], phrases[:-1]  # an item without a phrase: its list's
    expected = phrases[-1] if phrases else None
    dotted = "".join(f".{s}" if isinstance(s, str) else f"[{s}]" for s in steps)[1:]
    unknown = _UNKNOWN.search(what)
    table_type = _unwrap(info)[0]
    if unknown and isinstance(table_type, mi.StructType) and not _shape(table_type):
        keys = ", ".join(f.encode_name for f in table_type.fields)
        scope = f"{dotted}." if dotted else ""
        return ConfigError(f"{head}unknown key {prefix}{scope}{unknown.group(1)!r}; keys: {keys}")
    value: Any = table
    for step in steps:
        value = value[step]
    return ConfigError(f"{head}{prefix}{dotted} must be {expected or 'valid'}, got {value!r}")


def _shape(table: mi.StructType) -> bool:
    """A table of fixed shape (every key required: a box, a sphere), said as one phrase."""
    return all(f.required for f in table.fields)


def _unwrap(info: mi.Type) -> tuple[mi.Type, str | None]:
    """The type inside Metadata and `X | None`, and the Metadata's 'expected' phrase."""
    expected = None
    while True:
        if isinstance(info, mi.Metadata):
            expected = (info.extra or {}).get("expected", expected)
            info = info.type
        elif isinstance(info, mi.UnionType):
            members = [t for t in info.types if not isinstance(t, mi.NoneType)]
            if len(members) != 1:
                return info, expected
            info = members[0]
        else:
            return info, expected


def _step(info: mi.Type, step: str | int) -> tuple[mi.Type, str | None]:
    """The type one path step inside `info` (a field of a Struct, an item of a list)."""
    inner, _ = _unwrap(info)
    if isinstance(step, str) and isinstance(inner, mi.StructType):
        for f in inner.fields:
            if f.encode_name == step:
                return f.type, _unwrap(f.type)[1]
    if isinstance(inner, mi.UnionType):  # float | list[float]: the list's items
        inner = next((t for t in inner.types if isinstance(t, mi.ListType)), inner)
    if isinstance(step, int) and isinstance(inner, mi.ListType):
        return inner.item_type, _unwrap(inner.item_type)[1]
    return inner, None
