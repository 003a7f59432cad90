"""Shared fixtures: the robots/ directory, the seed robot; procs, clients, rerun_server.

The last three come from _taskctl_net (for the tests that run processes).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from _taskctl_net import clients, procs, rerun_server

__all__ = ["clients", "procs", "rerun_server"]

ROBOTS_DIR = Path(__file__).resolve().parent.parent / "robots"


@pytest.fixture
def robots_dir() -> Path:
    """The shipped robot files."""
    return ROBOTS_DIR


@pytest.fixture
def zrobot_path() -> Path:
    """The seed's example robot file (3 revolute joints, standard DH)."""
    return ROBOTS_DIR / "zrobot.dh"


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test's robots keep their e-stop latch files in its own tmp_path/state."""
    monkeypatch.setenv("TASKCTL_STATE_DIR", str(tmp_path / "state"))
