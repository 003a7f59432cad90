"""The QP backend names offered everywhere are QP_BACKENDS: run's and serve's --qp, serve TOML."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import pytest

from taskctl.cli.main import build_parser
from taskctl.control.solvers import DEFAULT_QP, QP_BACKENDS
from taskctl.errors import ConfigError
from taskctl.serve.config import ServeConfig

ROBOT = Path(__file__).resolve().parents[2] / "robots" / "ur5.dh"


def _qp_action(command: str) -> argparse.Action:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    cmd: argparse.ArgumentParser = sub.choices[command]
    return next(a for a in cmd._actions if "--qp" in a.option_strings)


@pytest.mark.parametrize("command", ["run", "serve"])
def test_cli_qp_choices_are_the_backends(command: str) -> None:
    """`taskctl run --qp` and `taskctl serve --qp` offer exactly QP_BACKENDS."""
    action = _qp_action(command)
    assert action.choices is not None
    assert tuple(action.choices) == QP_BACKENDS
    assert action.default in (None, DEFAULT_QP)


def test_serve_config_accepts_every_backend_and_names_them_on_error() -> None:
    """ServeConfig.validate takes each of QP_BACKENDS; another name fails, listing them all."""
    base = ServeConfig(robots=(ROBOT,), source="serve.toml")
    for name in QP_BACKENDS:
        assert replace(base, qp=name).validate().qp == name
    with pytest.raises(ConfigError, match=r"backends: " + ", ".join(QP_BACKENDS) + "$"):
        replace(base, qp="quadprog").validate()
