"""Shared robot fixtures: the robots/ directory and the seed robot."""

from __future__ import annotations

from pathlib import Path

import pytest

ROBOTS_DIR = Path(__file__).resolve().parent.parent / "robots"


@pytest.fixture
def robots_dir() -> Path:
    """The shipped robot files."""
    return ROBOTS_DIR


@pytest.fixture
def zrobot_path() -> Path:
    """The seed's example robot file (3 revolute joints, standard DH)."""
    return ROBOTS_DIR / "zrobot.dh"
