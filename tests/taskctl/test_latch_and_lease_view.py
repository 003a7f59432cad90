"""The robot's persisted e-stop latch and its view of the controller lease."""

from __future__ import annotations

from pathlib import Path

import pytest

from taskctl.robot.latch_file import LatchFile, default_state_dir
from taskctl.robot.lease_view import LeaseView, lease_id_of


def test_a_latch_survives_a_new_reader_until_released(tmp_path: Path) -> None:
    """Engaged in one LatchFile, read engaged by a fresh one (a restart); release clears it."""
    LatchFile(tmp_path / "state", "ur5").engage("engaged by 'op': test", 1234.5)
    again = LatchFile(tmp_path / "state", "ur5").read()
    assert again.engaged and again.reason == "engaged by 'op': test"
    assert not LatchFile(tmp_path / "state", "panda").read().engaged
    LatchFile(tmp_path / "state", "ur5").release()
    assert not LatchFile(tmp_path / "state", "ur5").read().engaged
    assert not list((tmp_path / "state").iterdir())  # no temporary file left behind


@pytest.mark.parametrize("text", ["", "{", '{"engaged": true}', "[1]", '{"reason": 3}'])
def test_a_damaged_latch_reads_as_engaged(tmp_path: Path, text: str) -> None:
    """Whatever is in the file, if it exists and cannot be parsed, the e-stop is engaged."""
    (tmp_path / "ur5.estop").write_text(text)
    state = LatchFile(tmp_path, "ur5").read()
    assert state.engaged and state.reason is not None and "damaged" in state.reason


def test_the_state_dir_follows_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """$TASKCTL_STATE_DIR first, then $XDG_STATE_HOME/taskctl."""
    monkeypatch.setenv("TASKCTL_STATE_DIR", str(tmp_path / "a"))
    assert default_state_dir() == tmp_path / "a"
    monkeypatch.delenv("TASKCTL_STATE_DIR")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "x"))
    assert default_state_dir() == tmp_path / "x" / "taskctl"


def test_an_unwritable_state_dir_is_one_line(tmp_path: Path) -> None:
    """Engaging under a path that is a file, not a folder, raises ConfigError naming the file."""
    from taskctl.errors import ConfigError

    (tmp_path / "plain").write_text("not a folder")
    with pytest.raises(ConfigError, match=r"cannot write the e-stop latch .*ur5\.estop"):
        LatchFile(tmp_path / "plain", "ur5").engage("x", 0.0)


def test_the_oldest_live_token_holds_the_lease() -> None:
    """First come holds; when it goes the next oldest holds; other keys are ignored."""
    view = LeaseView()
    assert view.holder is None
    view.on_change("taskctl/ur5/lease/serve-a", True)
    view.on_change("taskctl/ur5/lease/serve-b", True)
    view.on_change("taskctl/ur5/lease/serve-a", True)  # a repeat keeps its place
    view.on_change("taskctl/ur5/alive/robot", True)
    assert view.holder == "serve-a" and view.contenders == ["serve-a", "serve-b"]
    view.on_change("taskctl/ur5/lease/serve-a", False)
    assert view.holder == "serve-b"
    view.on_change("taskctl/ur5/lease/serve-b", False)
    assert view.holder is None
    assert lease_id_of("taskctl/ur5/lease/") is None
    assert lease_id_of("taskctl/ur5/lease/x/y") is None
