"""JSON codecs of taskctl.link.messages: round trips, strict validation, and fuzzing."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taskctl.errors import MessageError
from taskctl.link.messages import (
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    Command,
    EStop,
    Goal,
    JointState,
    Status,
    decode_command,
    decode_estop,
    decode_goal,
    decode_joint_state,
    decode_status,
    encode_command,
    encode_estop,
    encode_goal,
    encode_joint_state,
    encode_status,
)
from taskctl.link.robot_health import (
    RobotHealth,
    decode_health,
    decode_resume,
    encode_health,
    encode_resume,
)

KEY = "taskctl/ur5/goal"


def test_goal_round_trip_keeps_every_field() -> None:
    """encode_goal then decode_goal gives back the same goal."""
    goal = Goal(
        position=np.array([0.4, -0.1, 0.3]),
        quat_xyzw=np.array([0.0, 0.0, math.sin(0.3), math.cos(0.3)]),
        linear_velocity=np.array([0.1, 0.0, 0.0]),
        angular_velocity=np.array([0.0, 0.0, 0.2]),
    )
    back = decode_goal(encode_goal(goal), KEY)
    np.testing.assert_allclose(back.position, goal.position)
    assert back.quat_xyzw is not None and goal.quat_xyzw is not None
    np.testing.assert_allclose(back.quat_xyzw, goal.quat_xyzw)
    np.testing.assert_allclose(back.linear_velocity, goal.linear_velocity)
    np.testing.assert_allclose(back.angular_velocity, goal.angular_velocity)


def test_goal_with_position_only_has_free_orientation_and_zero_twist() -> None:
    """A goal of just a position leaves orientation None and the twist zero."""
    goal = decode_goal(b'{"position": [1, 2, 3]}', KEY)
    np.testing.assert_array_equal(goal.position, [1.0, 2.0, 3.0])
    assert goal.quat_xyzw is None
    np.testing.assert_array_equal(goal.linear_velocity, np.zeros(3))
    np.testing.assert_array_equal(goal.angular_velocity, np.zeros(3))


def test_goal_quaternion_near_unit_is_normalised_with_a_note() -> None:
    """A quaternion of norm 1.05 is scaled to unit norm and the normalisation is noted."""
    notes: list[str] = []
    goal = decode_goal(b'{"position": [0, 0, 0], "quat_xyzw": [0, 0, 0, 1.05]}', KEY, notes)
    assert goal.quat_xyzw is not None
    assert np.linalg.norm(goal.quat_xyzw) == pytest.approx(1.0)
    assert notes and "normalised" in notes[0] and KEY in notes[0]


@pytest.mark.parametrize(
    ("payload", "field_name", "match"),
    [
        (b"not json", "<payload>", "not JSON"),
        (b"[1, 2, 3]", "<payload>", "expected a JSON object"),
        (b"\xff\xfe", "<payload>", "not UTF-8"),
        (b"{}", "position", "missing"),
        (b'{"position": [1, 2]}', "position", "expected 3 numbers, got 2"),
        (b'{"position": [1, 2, NaN]}', "<payload>", "not JSON"),
        (b'{"position": [1, 2, 1e999]}', "position", "finite"),
        (b'{"position": [1, "2", 3]}', "position", "item 1: expected a number"),
        (b'{"position": [1, true, 3]}', "position", "item 1: expected a number"),
        (b'{"position": [1, 2, 1' + b"0" * 400 + b"]}", "position", "item 2: number out of range"),
        (b'{"position": [1, null, 3]}', "position", "item 1: expected a number, got null"),
        (b'{"position": [1, 2, 3], "quat_xyzw": [0, 0, 0, 2]}', "quat_xyzw", "norm 2"),
        (b'{"position": [1, 2, 3], "quat_xyzw": [0, 0, 0]}', "quat_xyzw", "expected 4"),
        (b'{"position": [1, 2, 3], "linear_velocity": [0]}', "linear_velocity", "expected 3"),
        (b'{"position": [1, 2, 3], "colour": "red"}', "colour", "unknown field"),
        (b'{"position": [1, 2, 3], "schema": 2}', "schema", "not supported"),
        (b"[" * 100_000, "<payload>", "larger than"),
        (b"[" * 50_000, "<payload>", "nested too deeply|not JSON"),
    ],
)
def test_bad_goal_raises_message_error_naming_key_and_field(
    payload: bytes, field_name: str, match: str
) -> None:
    """Each malformed goal raises MessageError with the key and the offending field."""
    with pytest.raises(MessageError, match=match) as info:
        decode_goal(payload, KEY)
    assert info.value.field == field_name
    assert info.value.key == KEY
    assert KEY in str(info.value)


def test_numbers_decode_exactly_as_python_floats() -> None:
    """Ints, big ints and floats in a vector become exactly float(item)."""
    items = [3, -(2**60) + 1, 0.1, 1e-310, 2.5e300]
    payload = json.dumps({"q": items, "stamp": 1}).encode()
    q = decode_joint_state(payload, KEY).q
    assert q.dtype == np.float64
    assert q.tolist() == [float(x) for x in items]


def test_one_megabyte_of_garbage_is_rejected_by_size() -> None:
    """1 MB of random bytes is rejected before any parsing."""
    payload = np.random.default_rng(0).bytes(1 << 20)
    with pytest.raises(MessageError, match=f"larger than the {MAX_PAYLOAD_BYTES}"):
        decode_goal(payload, KEY)


def test_joint_state_round_trip_and_length_check() -> None:
    """A joint state survives a round trip; a wrong length for the robot is rejected."""
    state = JointState(q=np.array([0.1, -0.2, 0.3]), stamp=12.5)
    back = decode_joint_state(encode_joint_state(state), "s", nq=3)
    np.testing.assert_allclose(back.q, state.q)
    assert back.stamp == 12.5
    with pytest.raises(MessageError, match="'q': expected 6 numbers, got 3"):
        decode_joint_state(encode_joint_state(state), "s", nq=6)
    with pytest.raises(MessageError, match="stamp"):
        decode_joint_state(b'{"q": [1]}', "s")
    assert back.qdot is None and back.effort is None


def test_joint_state_carries_measured_velocity_and_effort() -> None:
    """Measured q̇ and effort survive a round trip; a wrong length or item is named."""
    state = JointState(
        q=np.array([0.1, 0.2]), stamp=1.0, qdot=np.array([0.5, -0.5]), effort=np.array([3.0, 4.0])
    )
    back = decode_joint_state(encode_joint_state(state), "s", nq=2)
    np.testing.assert_array_equal(back.qdot, [0.5, -0.5])
    np.testing.assert_array_equal(back.effort, [3.0, 4.0])
    with pytest.raises(MessageError, match=r"'qdot': expected 2 numbers, got 1"):
        decode_joint_state(b'{"q": [1, 2], "stamp": 0, "qdot": [1]}', "s")
    with pytest.raises(MessageError, match=r"'effort': item 1: expected a number"):
        decode_joint_state(b'{"q": [1, 2], "stamp": 0, "effort": [1, "x"]}', "s")


def test_joint_state_echoes_the_command_seq_it_reflects() -> None:
    """command_seq survives a round trip, is omitted when None; a negative one is named."""
    state = JointState(q=np.array([0.1, 0.2]), stamp=1.0, command_seq=41)
    assert decode_joint_state(encode_joint_state(state), "s", nq=2).command_seq == 41
    plain = encode_joint_state(JointState(q=np.array([0.1, 0.2]), stamp=1.0))
    assert b"command_seq" not in plain
    assert decode_joint_state(plain, "s").command_seq is None
    with pytest.raises(MessageError, match="command_seq"):
        decode_joint_state(b'{"q": [1, 2], "stamp": 0, "command_seq": -1}', "s")


def test_command_round_trip_and_validation() -> None:
    """A command survives a round trip; q and qdot of different lengths are rejected."""
    command = Command(q=np.array([0.1, 0.2]), qdot=np.array([0.0, -1.0]), stamp=3.0, seq=7)
    back = decode_command(encode_command(command), "c", nq=2)
    np.testing.assert_allclose(back.q, command.q)
    np.testing.assert_allclose(back.qdot, command.qdot)
    assert (back.stamp, back.seq) == (3.0, 7)
    with pytest.raises(MessageError, match="'qdot': expected 2 numbers, got 1"):
        decode_command(b'{"q": [1, 2], "qdot": [0], "stamp": 0, "seq": 1}', "c")
    with pytest.raises(MessageError, match="'seq'"):
        decode_command(b'{"q": [1], "qdot": [0], "stamp": 0, "seq": -1}', "c")


def test_status_encodes_nan_as_null_and_decodes() -> None:
    """A status with NaN errors is valid JSON with nulls, and decodes back."""
    status = Status(
        robot="ur5",
        state="holding",
        seq=3,
        tick=100,
        stamp=1.0,
        position_error=float("nan"),
        tasks={"distance": [0.1, float("nan")]},
        hold_reason="no state received yet",
        error="no state received yet",
    )
    payload = encode_status(status)
    obj = json.loads(payload)
    assert obj["schema"] == SCHEMA_VERSION
    assert obj["position_error"] is None
    assert obj["tasks"] == {"distance": [0.1, None]}
    assert decode_status(payload)["hold_reason"] == "no state received yet"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2048))
def test_any_bytes_decode_to_a_goal_or_a_message_error(payload: bytes) -> None:
    """Arbitrary bytes give a Goal or MessageError, never another exception."""
    try:
        goal = decode_goal(payload, KEY)
    except MessageError:
        return
    assert goal.position.shape == (3,) and np.all(np.isfinite(goal.position))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=5)
        | st.dictionaries(
            st.sampled_from(["position", "quat_xyzw", "linear_velocity", "q", "x"]),
            children,
            max_size=4,
        )
    ),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(json_values)
def test_any_json_decodes_to_a_value_or_a_message_error(value: object) -> None:
    """Arbitrary JSON values give a value or MessageError for every decoder."""
    payload = json.dumps(value).encode()
    for decode in (decode_goal, decode_joint_state, decode_command, decode_status):
        try:
            decode(payload)
        except MessageError:
            pass


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    st.lists(st.floats(-1, 1), min_size=4, max_size=4),
)
def test_valid_goals_decode_with_unit_quaternion_or_rejection(
    position: list[float], quat: list[float]
) -> None:
    """A finite goal either decodes with a unit quaternion or is rejected for its norm."""
    payload = json.dumps({"position": position, "quat_xyzw": quat}).encode()
    norm = float(np.linalg.norm(quat))
    try:
        goal = decode_goal(payload, KEY)
    except MessageError as exc:
        assert exc.field == "quat_xyzw" and not 0.9 <= norm <= 1.1
        return
    assert goal.quat_xyzw is not None
    assert np.linalg.norm(goal.quat_xyzw) == pytest.approx(1.0)


def test_goal_source_round_trips_and_is_validated() -> None:
    """`source` is kept through a round trip; empty, long, non-string or control text fails."""
    goal = decode_goal(b'{"position": [1, 2, 3], "source": "planner-1"}', KEY)
    assert goal.source == "planner-1"
    assert decode_goal(encode_goal(goal), KEY).source == "planner-1"
    assert decode_goal(b'{"position": [1, 2, 3]}', KEY).source is None
    for bad, match in [
        (b'"source": ""', "expected 1 to 64 characters, got 0"),
        (b'"source": "' + b"x" * 65 + b'"', "expected 1 to 64 characters, got 65"),
        (b'"source": 7', "expected a string, got a number"),
        (b'"source": "a\\nb"', "printable"),
    ]:
        with pytest.raises(MessageError, match=match) as info:
            decode_goal(b'{"position": [1, 2, 3], ' + bad + b"}", KEY)
        assert info.value.field == "source"


def test_estop_messages_engage_or_release_and_nothing_else() -> None:
    """{"engage": true} and {"release": true} decode; ambiguous or false values are errors."""
    engage = decode_estop(b'{"engage": true, "reason": "door open", "source": "pendant"}')
    assert engage == EStop(engage=True, reason="door open", source="pendant")
    assert decode_estop(b'{"release": true, "schema": 1}') == EStop(engage=False)
    assert decode_estop(encode_estop(engage)) == engage
    for bad, field_name in [
        (b"{}", "engage"),
        (b'{"engage": true, "release": true}', "release"),
        (b'{"engage": false}', "engage"),
        (b'{"release": 1}', "release"),
        (b'{"engage": true, "why": "x"}', "why"),
        (b'{"engage": true, "reason": ""}', "reason"),
    ]:
        with pytest.raises(MessageError) as info:
            decode_estop(bad, "taskctl/ur5/estop")
        assert info.value.field == field_name and "taskctl/ur5/estop" in str(info.value)


def test_status_with_estop_state_and_counters_decodes() -> None:
    """A status in state "estop" with the envelope and accounting counters round-trips."""
    status = Status(
        robot="ur5", state="estop", seq=1, tick=10, stamp=0.0, estop=True,
        estop_reason="engaged by 'pendant'", rate_limited_goals=3, envelope_rejected_goals=2,
        commands_sent=9, ticks_without_command=1, overruns=0,
    )  # fmt: skip
    obj = decode_status(encode_status(status))
    assert obj["state"] == "estop" and obj["estop"] is True
    assert obj["tick"] == obj["commands_sent"] + obj["ticks_without_command"]
    assert (obj["rate_limited_goals"], obj["envelope_rejected_goals"]) == (3, 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_encoders_never_write_non_json_numbers(bad: float) -> None:
    """NaN/Infinity are not JSON: encoding a command or state carrying one raises ValueError."""
    with pytest.raises(ValueError, match="not JSON compliant"):
        encode_command(Command(q=np.array([bad, 0.0]), qdot=np.zeros(2), stamp=0.0, seq=1))
    with pytest.raises(ValueError, match="not JSON compliant"):
        encode_joint_state(JointState(q=np.array([0.0, bad]), stamp=0.0))


def test_encoded_messages_are_the_documented_json_objects_in_field_order() -> None:
    """Each encoder writes the JSON object written by hand here: same keys, order and values."""
    rng = np.random.default_rng(5)
    q, qdot = rng.normal(size=6) * 1e-5, rng.normal(size=6)
    command = json.loads(encode_command(Command(q=q, qdot=qdot, stamp=1.25, seq=9)))
    assert list(command.items()) == [
        ("schema", 1), ("q", q.tolist()), ("qdot", qdot.tolist()), ("stamp", 1.25), ("seq", 9),
        ("epoch", 0), ("epoch_stamp", 0.0),
    ]  # fmt: skip
    state = json.loads(encode_joint_state(JointState(q=q, stamp=2.0)))
    assert list(state.items()) == [("schema", 1), ("q", q.tolist()), ("stamp", 2.0)]
    goal = Goal(position=np.array([0.4, -0.1, 0.5]), angular_velocity=np.array([0, 0, 0.2]))
    assert list(json.loads(encode_goal(goal)).items()) == [
        ("schema", 1), ("position", [0.4, -0.1, 0.5]), ("angular_velocity", [0.0, 0.0, 0.2])
    ]  # fmt: skip
    estop = json.loads(encode_estop(EStop(engage=False, reason="done", source="é")))
    assert list(estop.items()) == [
        ("schema", 1), ("release", True), ("reason", "done"), ("source", "é")
    ]  # fmt: skip
    status = json.loads(encode_status(Status(robot="r", state="idle", seq=1, tick=0, stamp=0.5)))
    assert list(status)[:6] == ["schema", "robot", "state", "seq", "tick", "stamp"]
    assert status["tasks"] == {} and status["goal"] is None and status["overruns"] == 0


@pytest.mark.parametrize(
    ("decode", "body"),
    [
        (decode_goal, b'"position": [1, 2, 3]'),
        (decode_joint_state, b'"q": [1], "stamp": 0'),
        (decode_command, b'"q": [1], "qdot": [0], "stamp": 0, "seq": 1'),
        (decode_estop, b'"engage": true'),
    ],
)
def test_schema_version_written_as_a_float_is_accepted_and_others_are_not(
    decode: Callable[[bytes], object], body: bytes
) -> None:
    """A "schema" of 1.0 is the number 1 (as JSON Schema's enum says); 2, "1" and true are not."""
    decode(b'{"schema": 1.0, ' + body + b"}")
    for bad in (b"2", b'"1"', b"true", b"1.5"):
        with pytest.raises(MessageError, match="is not supported; expected 1") as info:
            decode(b'{"schema": ' + bad + b", " + body + b"}")
        assert info.value.field == "schema"


def test_float_schema_version_does_not_let_a_bad_field_through() -> None:
    """With "schema": 1.0, a bad field is still named (the retry validates everything)."""
    with pytest.raises(MessageError, match="'position': expected 3 numbers, got 2"):
        decode_goal(b'{"schema": 1.0, "position": [1, 2]}', KEY)
    with pytest.raises(MessageError, match="'q': item 0: expected a number, got a string"):
        decode_joint_state(b'{"schema": 1.0, "q": ["x"], "stamp": 0}', KEY)


@pytest.mark.parametrize(
    ("payload", "field_name", "match"),
    [
        (b'{"q": [' + b"1," * 64 + b'1], "stamp": 0}', "q", "expected 1 to 64 numbers, got 65"),
        (b'{"q": [], "stamp": 0}', "q", "expected 1 to 64 numbers, got 0"),
        (b'{"q": "x", "stamp": 0}', "q", "expected 1 to 64 numbers, got a string"),
        (b'{"q": [1], "stamp": "now"}', "stamp", "expected a number, got a string"),
        (b'{"q": [1], "stamp": 1e999}', "stamp", "expected a finite number, got inf"),
        (b'{"q": [1], "stamp": 0, "seq": 1}', "seq", "unknown field"),
        (b'{"q": [1]}', "stamp", "missing; expected a number"),
    ],
)
def test_bad_joint_state_names_the_field(payload: bytes, field_name: str, match: str) -> None:
    """Joint-state errors name the field and say what was expected and found."""
    with pytest.raises(MessageError, match=match) as info:
        decode_joint_state(payload, KEY)
    assert info.value.field == field_name


def test_bad_status_names_the_field_and_unknown_fields_are_kept() -> None:
    """decode_status checks the Status schema, and keeps fields it does not know."""
    good = json.loads(encode_status(Status(robot="r", state="idle", seq=1, tick=0, stamp=0.5)))
    assert decode_status(json.dumps({**good, "battery": 0.5}).encode())["battery"] == 0.5
    changes: list[tuple[dict[str, Any], str, str]] = [
        ({"state": "dancing"}, "state", "expected one of idle, tracking, .*, got 'dancing'"),
        ({"seq": "1"}, "seq", "expected an integer, got a string"),
        ({"tasks": {"distance": ["x"]}}, "tasks", r"at tasks\[...\]\[0\]: expected float"),
    ]
    for change, field_name, match in changes:
        with pytest.raises(MessageError, match=match) as info:
            decode_status(json.dumps({**good, **change}).encode(), "taskctl/r/status")
        assert info.value.field == field_name
    with pytest.raises(MessageError, match="'robot': missing"):
        decode_status(json.dumps({k: v for k, v in good.items() if k != "robot"}).encode())


def test_health_and_resume_round_trip_and_are_validated() -> None:
    """A health report and a resume request survive a round trip; bad ones name the field."""
    health = RobotHealth(
        robot="ur5", seq=2, stamp=1.5, driver="kinematic", interface="velocity",
        holder="serve-a", contenders=["serve-a"], armed=True, stops={"watchdog": 1},
        rate_hz=float("nan"), driver_health={"temperature": np.float64(41.5)},
    )  # fmt: skip
    obj = decode_health(encode_health(health), "taskctl/ur5/health")
    assert obj["holder"] == "serve-a" and obj["stops"] == {"watchdog": 1}
    assert obj["rate_hz"] is None and obj["driver_health"] == {"temperature": 41.5}
    assert next(iter(obj)) == "schema"
    with pytest.raises(MessageError, match="'armed': expected true or false, got a string"):
        decode_health(json.dumps({**obj, "armed": "yes"}).encode(), "taskctl/ur5/health")
    assert decode_resume(encode_resume("pendant")) == "pendant"
    assert decode_resume(encode_resume()) is None and encode_resume() == b'{"schema":1}'
    with pytest.raises(
        MessageError, match="'sorce': unknown field; expected fields: schema, source"
    ):
        decode_resume(b'{"sorce": "x"}', "taskctl/ur5/resume")
    with pytest.raises(MessageError, match="'source': expected printable"):
        decode_resume(b'{"source": "a\\u0007"}', "taskctl/ur5/resume")


def test_command_lease_fields_round_trip_and_are_validated() -> None:
    """controller, epoch and epoch_stamp survive a round trip; epoch is written even when 0."""
    command = Command(q=np.ones(2), qdot=np.zeros(2), stamp=1.0, seq=3)
    assert json.loads(encode_command(command))["epoch"] == 0
    assert "controller" not in json.loads(encode_command(command))
    leased = Command(
        q=np.ones(2), qdot=np.zeros(2), stamp=1.0, seq=3, controller="serve-x", epoch=2,
        epoch_stamp=5.5,
    )  # fmt: skip
    back = decode_command(encode_command(leased))
    assert (back.controller, back.epoch, back.epoch_stamp) == ("serve-x", 2, 5.5)
    base = b'{"q": [1], "qdot": [0], "stamp": 0, "seq": 1, '
    for bad, field_name, match in [
        (b'"epoch": -1}', "epoch", "expected a non-negative integer, got -1"),
        (b'"controller": ""}', "controller", "expected 1 to 64 characters, got 0"),
        (b'"epoch_stamp": "x"}', "epoch_stamp", "expected a number, got a string"),
    ]:
        with pytest.raises(MessageError, match=match) as info:
            decode_command(base + bad, "c")
        assert info.value.field == field_name
