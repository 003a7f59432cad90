"""Property-based fuzzing: robot files and every wire decoder fail cleanly or succeed, never crash.

Robot files: any text (and mutations of the files in robots/) gives a RobotFile or a
RobotFileError of the form `<file>:<line>: ...` with a line inside the file (or `<file>: missing
...` for a TOML table absent from the whole file). Messages: any bytes
(and near-valid JSON objects) give a value or MessageError, for goal, state, command, status and
e-stop; a decoded value holds only finite numbers of the right shape and survives a round trip.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from taskctl.errors import MessageError
from taskctl.link.messages import (
    COMMAND_FIELDS,
    ESTOP_FIELDS,
    GOAL_FIELDS,
    STATE_FIELDS,
    decode_command,
    decode_estop,
    decode_goal,
    decode_joint_state,
    decode_status,
    encode_command,
    encode_estop,
    encode_goal,
    encode_joint_state,
)
from urdf_gen.errors import RobotFileError
from urdf_gen.loader import load_robot_file
from urdf_gen.robot_file import RobotFile

pytestmark = pytest.mark.slow  # Hypothesis fuzzing: 5-50 s a test on a busy machine

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
SEEDS = {p.suffix: [] for p in ROBOTS.glob("*")}  # type: dict[str, list[str]]
for _p in sorted(ROBOTS.glob("*")):
    if _p.is_file() and _p.suffix in (".dh", ".toml"):
        SEEDS.setdefault(_p.suffix, []).append(_p.read_text())
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    yield tmp_path_factory.mktemp("fuzz")


# --- robot files -------------------------------------------------------------------------------

TOKENS = st.sampled_from(
    [
        "0", "1", "-1", "2", "3", "7", "64", "65", "1e999", "-1e999", "nan", "inf", "-inf",
        "1e-320", "0x10", "1_000", "+", "-", ".", "3.14", "-3.14", "pi", "π", "#", "distance",
        "alignment", "posture", "run", "sim", "real", "all", "zrobot", "bad name", "", "[", "]",
        "=", '"', "'", "true", "false", "{", "}", "[[joints]]", "[robot]", "[tasks]", "\t",
        "99999999999999999999999", "é", "\u2028", "\r",
    ]
)  # fmt: skip
HUGE_INTEGER = "1" * 5000
"""More digits than Python converts to int (4300): a .dh token, but not (yet) a TOML value; see
test_toml_integer_too_long_for_python_is_a_clean_error."""


@st.composite
def mutated(draw: st.DrawFn, suffix: str) -> str:
    """A file of robots/ with a few lines replaced, dropped, duplicated or token-edited."""
    lines = draw(st.sampled_from(SEEDS[suffix])).splitlines()
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["token", "value", "drop", "dup", "swap", "text"]))
        if op == "token":
            words = lines[i].split() or [""]
            j = draw(st.integers(0, len(words) - 1))
            words[j] = draw(TOKENS | st.just(HUGE_INTEGER)) if suffix == ".dh" else draw(TOKENS)
            lines[i] = " ".join(words)
        elif op == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {draw(TOKENS)}"
        elif op == "drop":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        else:
            lines[i] = draw(st.text(max_size=30))
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\n\n", "\r\n"]))


def check_robot_text(workdir: Path, suffix: str, text: str) -> RobotFile | None:
    """Parse `text` as a robot file; a failure must be RobotFileError with file:line."""
    path = workdir / f"fuzz{suffix}"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        return load_robot_file(path)
    except RobotFileError as exc:
        message = str(exc)
        n_lines = text.count("\n") + text.count("\r") + 1
        assert message.startswith(f"{path}:"), message
        if exc.line == 0:  # only a table missing from the whole file has no line
            assert re.match(re.escape(str(path)) + r": missing \S", message), message
        else:
            assert re.match(re.escape(str(path)) + r":\d+: \S", message), message
            assert 1 <= exc.line <= n_lines + 1, (exc.line, n_lines, message)
        assert "\n" not in message.rstrip("\n"), message
        return None


@FUZZ
@given(st.text(max_size=400))
@example("3\n0 0 0\n")
@example("1\n0\n0 0 0 0\n0 0 0 0\n-1\n1\n0\nrun\nx\n")
def test_any_text_parses_as_dh_or_fails_with_file_and_line(workdir: Path, text: str) -> None:
    """Arbitrary text as a .dh file: a RobotFile or RobotFileError(file:line), nothing else."""
    check_robot_text(workdir, ".dh", text)


@FUZZ
@given(st.text(max_size=400))
@example('[robot]\nname = "x"\n')
@example("[robot]\n[robot]\n")
def test_any_text_parses_as_toml_or_fails_with_file_and_line(workdir: Path, text: str) -> None:
    """Arbitrary text as a .toml file: a RobotFile or RobotFileError(file:line), nothing else."""
    check_robot_text(workdir, ".toml", text)


@FUZZ
@given(mutated(".dh"))
def test_mutated_dh_files_parse_or_fail_cleanly(workdir: Path, text: str) -> None:
    """The robots/*.dh files with lines and tokens mutated: valid, or a clean error."""
    rf = check_robot_text(workdir, ".dh", text)
    if rf is not None:
        assert all(j.lower < j.upper for j in rf.joints)
        assert all(j.lower <= j.initial_position <= j.upper for j in rf.joints)


@FUZZ
@given(mutated(".toml"))
def test_mutated_toml_files_parse_or_fail_cleanly(workdir: Path, text: str) -> None:
    """The robots/*.toml files with lines and values mutated: valid, or a clean error."""
    rf = check_robot_text(workdir, ".toml", text)
    if rf is not None:
        assert all(math.isfinite(j.lower) and math.isfinite(j.upper) for j in rf.joints)


def test_toml_integer_too_long_for_python_is_a_clean_error(workdir: Path) -> None:
    """A 5000-digit TOML integer gives RobotFileError(file:line), not a ValueError traceback."""
    assert check_robot_text(workdir, ".toml", f"[robot]\nname = {HUGE_INTEGER}\n") is None


def test_the_seed_files_parse() -> None:
    """The fuzzers' seeds are valid robot files (else the mutations test nothing)."""
    assert SEEDS[".dh"] and SEEDS[".toml"]
    for path in sorted([*ROBOTS.glob("*.dh"), *ROBOTS.glob("*.toml")]):
        assert isinstance(load_robot_file(path), RobotFile)


# --- wire messages -----------------------------------------------------------------------------

Decoder = Callable[[bytes], Any]
DECODERS: dict[str, Decoder] = {
    "goal": decode_goal,
    "state": decode_joint_state,
    "command": decode_command,
    "status": decode_status,
    "estop": decode_estop,
}
FIELDS = {
    "goal": GOAL_FIELDS,
    "state": STATE_FIELDS,
    "command": COMMAND_FIELDS,
    "status": ("robot", "state", "seq", "tick", "stamp", "tasks", "goal", "estop"),
    "estop": ESTOP_FIELDS,
}

scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.floats(min_value=1e300, allow_infinity=False)
    | st.text(max_size=70)
    | st.sampled_from(["tracking", "estop", "idle", 1, 0, True, "ur5"])
)
numbers = st.lists(
    st.floats(allow_nan=False, allow_infinity=False, width=64) | st.integers(-10, 10),
    max_size=8,
)
values = st.recursive(
    scalars | numbers,
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=12,
)


@st.composite
def near_valid(draw: st.DrawFn, kind: str) -> bytes:
    """A JSON object with (mostly) the decoder's own field names and arbitrary values."""
    names = st.sampled_from(FIELDS[kind]) | st.text(max_size=6)
    obj = draw(st.dictionaries(names, values, max_size=6))
    text = json.dumps(obj, allow_nan=False)
    if draw(st.booleans()):  # tokens JSON allows nowhere, but json.loads accepts
        text = text.replace("0", draw(st.sampled_from(["NaN", "Infinity", "1e999", "-0"])), 1)
    return text.encode()


ANY_BYTES = st.binary(max_size=1024) | st.text(max_size=200).map(
    lambda t: t.encode("utf-8", "surrogatepass")
)


def check_decoded(kind: str, value: Any) -> None:
    """A decoded message is well formed: finite numbers, consistent shapes; it round-trips."""
    if kind == "goal":
        assert value.position.shape == (3,) and np.all(np.isfinite(value.position))
        if value.quat_xyzw is not None:
            assert abs(float(np.linalg.norm(value.quat_xyzw)) - 1.0) < 1e-9
        back = decode_goal(encode_goal(value))
        np.testing.assert_array_equal(back.position, value.position)
        assert back.source == value.source
    elif kind == "state":
        assert np.all(np.isfinite(value.q)) and math.isfinite(value.stamp)
        np.testing.assert_array_equal(decode_joint_state(encode_joint_state(value)).q, value.q)
    elif kind == "command":
        assert value.q.shape == value.qdot.shape and value.seq >= 0
        assert decode_command(encode_command(value)).seq == value.seq
    elif kind == "estop":
        assert isinstance(value.engage, bool)
        assert decode_estop(encode_estop(value)) == value
    else:
        assert isinstance(value, dict) and {"robot", "state", "seq"} <= set(value)


@pytest.mark.parametrize("kind", list(DECODERS))
@FUZZ
@given(payload=ANY_BYTES)
def test_any_bytes_give_a_message_or_a_message_error(kind: str, payload: bytes) -> None:
    """Arbitrary bytes, for every decoder: a well-formed value or MessageError, nothing else."""
    try:
        value = DECODERS[kind](payload)
    except MessageError as exc:
        assert isinstance(exc.field, str) and "\n" not in str(exc)
        return
    check_decoded(kind, value)


@pytest.mark.parametrize("kind", list(DECODERS))
@FUZZ
@given(data=st.data())
def test_near_valid_objects_give_a_message_or_a_message_error(
    kind: str, data: st.DataObject
) -> None:
    """Objects made of each decoder's own fields with arbitrary values: value or MessageError."""
    payload = data.draw(near_valid(kind))
    try:
        value = DECODERS[kind](payload)
    except MessageError as exc:
        assert isinstance(exc.field, str) and "\n" not in str(exc)
        return
    check_decoded(kind, value)


@pytest.mark.parametrize(
    "payload",
    [
        b'{"q": [' + b"1," * 70 + b'1], "stamp": 0}',
        b'{"q": [1], "stamp": ' + b"9" * 5000 + b"}",
        b'{"q": [1e400], "stamp": 0}',
        b'{"q": [1], "stamp": 0, "schema": 1.0}',
        b'{"q": [1], "stamp": 0, "schema": true}',
        b'{"q": {"0": 1}, "stamp": 0}',
        b'{"q": [1], "stamp": "\\ud800"}',
        b"[" * 3000 + b"]" * 3000,
    ],
)
def test_hostile_joint_states_are_rejected_cleanly(payload: bytes) -> None:
    """Too many joints, huge numbers, odd schemas, lone surrogates, deep nesting: MessageError."""
    try:
        state = decode_joint_state(payload)
    except MessageError:
        return
    assert payload.endswith(b'"schema": 1.0}')  # 1.0 == 1: accepted, and well formed
    check_decoded("state", state)
