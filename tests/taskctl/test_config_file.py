"""The serve config file's typed schema: every bad key or value is one line naming file and key."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from taskctl.errors import ConfigError
from taskctl.serve.config import load_serve_config
from taskctl.serve.config_file import ENVELOPE_KEYS, TOP_KEYS, read_serve_file

REPO = Path(__file__).resolve().parents[2]
F = Path("/etc/taskctl/serve.toml")
BOX = "{ lower = [x, y, z], upper = [x, y, z] } [m]"


def ur5(**table: Any) -> dict[str, Any]:
    """A serve table whose only key is [envelope.ur5] = `table`."""
    return {"envelope": {"ur5": table}}


SPHERE_2D = {"center": [0, 0], "radius": 1}
SPHERE_BAD = {"center": [0, 0, "a"], "radius": 1}


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"rate": 1}, f"unknown key 'rate'; keys: {', '.join(TOP_KEYS)}"),
        ({"robots": "x"}, "robots must be a list of file paths, got 'x'"),
        ({"robots": [1]}, "robots must be a list of file paths, got [1]"),
        ({"rate_hz": "fast"}, "rate_hz must be a number, got 'fast'"),
        ({"goal_burst": True}, "goal_burst must be a number, got True"),
        ({"realtime_priority": 100}, "realtime_priority must be an integer from 1 to 99"),
        ({"realtime_priority": 1.5}, "realtime_priority must be an integer from 1 to 99"),
        ({"fixed_rate": 1}, "fixed_rate must be true or false, got 1"),
        ({"solver": 3}, "solver must be a string, got 3"),
        ({"record": 3}, "record must be a path, got 3"),
        ({"envelope": 3}, "envelope must be a table of robot names ([envelope.<robot>]), got 3"),
        ({"envelope": {"ur5": 3}}, f"ur5 must be a table; keys: {', '.join(ENVELOPE_KEYS)}"),
        (ur5(step=1), "envelope.ur5: unknown key 'step'; keys: workspace_box"),
        (ur5(workspace_box=[0, 1]), f"envelope.ur5: workspace_box must be {BOX}, got [0, 1]"),
        (ur5(workspace_box={"lower": [0, 0, 0]}), f"workspace_box must be {BOX}, got {{'lower'"),
        (ur5(workspace_sphere=SPHERE_2D), "ur5: workspace_sphere.center must be 3 numbers [m]"),
        (ur5(workspace_sphere=SPHERE_BAD), "workspace_sphere.center[2] must be a number, got 'a'"),
        (ur5(max_joint_acceleration=[1, "x"]), "max_joint_acceleration[1] must be a number"),
        (
            {"envelope": {"*": {"max_goal_step_m": 1}, "ur5": {"max_ee_linear_speed": True}}},
            "envelope.ur5: max_ee_linear_speed must be a number, got True",
        ),
        ({"zenoh": 3}, "zenoh must be a table, got 3"),
        ({"zenoh": {"x": 1}}, "unknown key zenoh.'x'; keys: config, mode, listen, connect"),
        ({"zenoh": {"listen": "tcp/x"}}, "zenoh.listen must be a list of endpoints, got 'tcp/x'"),
        ({"zenoh": {"mode": 3}}, "zenoh.mode must be a string, got 3"),
    ],
)
def test_bad_table_is_one_line_naming_file_key_and_expectation(
    table: dict[str, Any], message: str
) -> None:
    """Each bad key or value gives `FILE: KEY must be WHAT, got VALUE` (or the unknown key)."""
    with pytest.raises(ConfigError) as info:
        read_serve_file(table, F)
    text = str(info.value)
    assert text.startswith(f"{F}: ") and message in text and "\n" not in text, text


def test_keys_in_a_zenoh_file_are_named_with_their_prefix() -> None:
    """In a Zenoh file's metadata.taskctl, keys are named with that prefix."""
    cases: list[tuple[dict[str, Any], str]] = [
        ({"rate": 1}, "unknown key metadata.taskctl.'rate'"),
        ({"rate_hz": "x"}, "metadata.taskctl.rate_hz must be a number, got 'x'"),
        ({"envelope": {"ur5": {"x": 1}}}, "metadata.taskctl.envelope.ur5: unknown key 'x'"),
    ]
    for table, message in cases:
        with pytest.raises(ConfigError, match=f"^{F}: ") as info:
            read_serve_file(table, F, "metadata.taskctl.")
        assert message in str(info.value)


def test_a_good_table_reads_with_its_types() -> None:
    """Integers are numbers, lists stay in order, absent keys are None."""
    table = {
        "rate_hz": 250,
        "robots": ["a.dh"],
        "envelope": {"ur5": {"max_joint_acceleration": 3}},
    }
    f = read_serve_file(table, F)
    assert isinstance(f.rate_hz, float) and f.rate_hz == 250.0 and f.status_rate_hz is None
    assert f.robots == ["a.dh"] and f.envelope is not None
    assert f.envelope["ur5"].max_joint_acceleration == 3.0 and f.zenoh is None


def test_the_shipped_serve_config_loads() -> None:
    """deploy/serve.toml is valid under the schema (robots, envelopes, zenoh table)."""
    config = load_serve_config(REPO / "deploy" / "serve.toml")
    assert config.robots and config.source.endswith("serve.toml")
