"""Why a payload is not a valid message: msgspec's errors as taskctl's one-line MessageError.

Only the error path runs here. msgspec stops at the first problem in document order and says it
in its own words (`Expected `array` of length >= 3 - at `$.position``); this module reads the
payload once more with the standard library to report, in a fixed order and naming the field,
what taskctl has always reported: size, UTF-8, JSON (NaN and Infinity are not JSON), a JSON
object, unknown fields, the schema version, then the field msgspec named, with the value it
found (`field 'position': expected 3 numbers, got 2`).
"""

from __future__ import annotations

import json
import math
import re
import typing
from typing import Any, Literal

import msgspec
from msgspec import Struct
from msgspec import inspect as mi

from taskctl.errors import MessageError
from taskctl.link.schemas import MAX_PAYLOAD_BYTES, SCHEMA_VERSION, field_names

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_STEP = re.compile(r"\.(\w+)|\[(\d+)\]|\[([^\]]*)\]")
_FIELD_IN_TEXT = re.compile(r"field `([^`]*)`")


def check_size(payload: object, key: str) -> None:
    """Raise MessageError unless `payload` is bytes of at most MAX_PAYLOAD_BYTES."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError("<payload>", f"expected bytes, got {type(payload).__name__}", key=key)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(
            "<payload>",
            f"payload is {len(payload)} bytes, larger than the {MAX_PAYLOAD_BYTES} allowed",
            key=key,
        )


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number in JSON")


_DECODER = json.JSONDecoder(parse_constant=_reject_constant)


def load_object(payload: bytes, key: str) -> dict[str, Any]:
    """The payload as a JSON object, or MessageError on '<payload>' saying why it is not one."""
    try:
        value = _DECODER.decode(bytes(payload).decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise MessageError("<payload>", f"not UTF-8 text: {exc.reason}", key=key) from exc
    except RecursionError as exc:
        raise MessageError("<payload>", "not JSON: nested too deeply", key=key) from exc
    except ValueError as exc:  # json.JSONDecodeError, NaN/Infinity, integers too long
        raise MessageError("<payload>", f"not JSON: {_one_line(str(exc))}", key=key) from exc
    if not isinstance(value, dict):
        raise MessageError("<payload>", f"expected a JSON object, got {json_type(value)}", key=key)
    return value


def check_envelope(obj: dict[str, Any], message: type[Struct], key: str) -> None:
    """Unknown fields (when `message` forbids them) and the schema version of a JSON object."""
    fields = field_names(message)
    if message.__struct_config__.forbid_unknown_fields:
        unknown = [name for name in obj if name not in fields]
        if unknown:
            raise MessageError(
                clip(unknown[0]), f"unknown field; expected fields: {', '.join(fields)}", key=key
            )
    schema = obj.get("schema", SCHEMA_VERSION)
    if schema != SCHEMA_VERSION or isinstance(schema, bool):
        raise MessageError(
            "schema",
            f"schema {clip(repr(schema))} is not supported; expected {SCHEMA_VERSION}",
            key=key,
        )


def explain(
    exc: Exception,
    payload: bytes,
    message: type[Struct],
    key: str,
) -> MessageError:
    """The MessageError for a payload that msgspec refused to decode as `message`."""
    return explain_object(exc, load_object(payload, key), message, key)


def explain_object(
    exc: Exception,
    obj: dict[str, Any],
    message: type[Struct],
    key: str,
) -> MessageError:
    """The MessageError for a JSON object `obj` that msgspec refused as `message`."""
    check_envelope(obj, message, key)
    found = _AT.match(str(exc))
    what, path = (found["what"], found["path"] or "") if found else (str(exc), "")
    if not isinstance(exc, msgspec.ValidationError):  # JSON the standard library reads
        return MessageError("<payload>", f"not JSON: {_one_line(what)}", key=key)
    steps = [a or (int(b) if b else c) for a, b, c in _STEP.findall(path)]
    if not steps:  # a problem with the object itself: a missing field (or a field named)
        named = _FIELD_IN_TEXT.search(what)
        if named is None:
            return MessageError("<payload>", _one_line(what), key=key)
        name = named.group(1)
        return MessageError(name, f"missing; expected {_expected(message, name)}", key=key)
    name = str(steps[0])
    value: Any = obj.get(name)
    item = steps[1] if len(steps) == 2 else None
    if isinstance(item, int) and isinstance(value, list) and item < len(value):
        return MessageError(name, f"item {item}: {_problem(value[item], 'a number')}", key=key)
    if len(steps) > 1:  # inside an object of the field (a status's tasks or goal)
        plain = what.replace("`", "")
        return MessageError(name, f"at {path[1:]}: {plain[:1].lower()}{plain[1:]}", key=key)
    return MessageError(name, _problem(value, _expected(message, name)), key=key)


def _problem(value: object, expected: str) -> str:
    """What is wrong with `value`, given what was expected (a phrase such as '3 numbers')."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"expected a finite number, got {value}"
    if isinstance(value, int) and not isinstance(value, bool) and expected == "a number":
        return "number out of range"
    sized = re.fullmatch(r"(\d+)(?: to (\d+))? (numbers|characters)", expected)
    if sized and isinstance(value, list | str) and _kind(value) == sized.group(3):
        return f"expected {expected}, got {len(value)}"
    if sized and sized.group(3) == "characters":
        return f"expected a string, got {json_type(value)}"
    if expected.startswith("one of ") and isinstance(value, str):
        return f"expected {expected}, got {clip(repr(value))}"
    if expected == "a non-negative integer":
        return f"expected {expected}, got {clip(repr(value))}"
    return f"expected {expected}, got {json_type(value)}"


def _kind(value: list[Any] | str) -> str:
    return "characters" if isinstance(value, str) else "numbers"


def _expected(message: type[Struct], name: str) -> str:
    """What field `name` of `message` holds, in words: '3 numbers', 'a string', 'true'."""
    hint = typing.get_type_hints(message).get(name)
    if typing.get_origin(hint) is Literal and not isinstance(typing.get_args(hint)[0], bool):
        return f"one of {', '.join(map(str, typing.get_args(hint)))}"  # in the code's order
    info = mi.type_info(message)
    assert isinstance(info, mi.StructType)
    for f in info.fields:
        if f.encode_name == name:
            return describe(f.type)
    return "a known field"


def describe(t: mi.Type) -> str:
    """A msgspec type in words, for error messages (None is left out: null means 'absent')."""
    if isinstance(t, mi.UnionType):
        parts = [describe(x) for x in t.types if not isinstance(x, mi.NoneType)]
        return " or ".join(parts)
    if isinstance(t, mi.ListType):
        low, high = t.min_length, t.max_length
        if low is not None and low == high:
            return f"{low} numbers"
        if low is not None and high is not None:
            return f"{low} to {high} numbers"
        return "an array of numbers"
    if isinstance(t, mi.StrType):
        low, high = t.min_length, t.max_length
        return f"{low} to {high} characters" if low is not None and high else "a string"
    if isinstance(t, mi.LiteralType):
        if t.values == (True,):
            return "true"
        return f"one of {', '.join(map(str, t.values))}"
    if isinstance(t, mi.IntType):
        return "a non-negative integer" if t.ge == 0 else "an integer"
    if isinstance(t, mi.FloatType):
        return "a number"
    if isinstance(t, mi.BoolType):
        return "true or false"
    return "an object" if isinstance(t, mi.DictType | mi.StructType) else "a value"


def json_type(value: object) -> str:
    """The JSON type of a decoded value, in words ('a number', 'an array of 3')."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    return "an object"


def clip(text: str, limit: int = 40) -> str:
    """`text` cut to `limit` characters (an ellipsis marks a cut)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _one_line(text: str) -> str:
    return clip(" ".join(text.split()), 120)
