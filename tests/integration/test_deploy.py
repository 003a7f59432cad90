"""deploy/ as production uses it: the units' install lines, ExecStart commands and configs.

Each unit's header says how to install it (`sudo install -Dm644 SRC DST` lines). The test runs
those lines into a scratch root (tmp_path standing for /), moves the one loopback port
(7447) to a free one, and starts every unit's ExecStart as a real process: the router with
deploy/router.json5, serve with deploy/serve.toml (two robots, recording_dir on), one
simulated robot per instance of taskctl-robot@.service. A plain Zenoh client then sees both
robots served and drives one to a goal; each process is stopped with the unit's KillSignal and
must exit 0 within its TimeoutStopSec. The unit files themselves go through
`systemd-analyze verify` and every ExecStart through taskctl's own argument parser.
"""

from __future__ import annotations

import re
import shlex
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _taskctl_net import (
    DEPLOY,
    REPO,
    ROBOTS,
    DhArm,
    PlainClient,
    Proc,
    Procs,
    free_endpoint,
    wait_until,
)

from taskctl.cli.main import build_parser
from taskctl.record.entities import JOINT_POSITION
from taskctl.record.reader import RecordingData

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

UNITS = sorted(DEPLOY.glob("*.service"))
INSTANCES = ("zrobot", "ur5")
"""The instances of taskctl-robot@.service: the robots of deploy/serve.toml."""
PRODUCTION_TASKCTL = "/opt/taskctl/.venv/bin/taskctl"
PRODUCTION_PORT = "127.0.0.1:7447"
INSTALL = re.compile(r"^#\s+sudo (.+)$")


def unit_sections(path: Path) -> dict[str, dict[str, list[str]]]:
    """A systemd unit as {section: {key: [values]}} (keys may repeat); fail on stray lines."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        key, eq, value = line.partition("=")
        assert eq and current is not None, f"{path.name}:{n}: not 'Key=value' in a section"
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


def exec_start(path: Path, instance: str | None = None) -> list[str]:
    """The unit's ExecStart as an argv, with %i replaced by `instance`."""
    (command,) = unit_sections(path)["Service"]["ExecStart"]
    if "%i" in command:
        assert instance is not None, f"{path.name} is a template: give an instance"
        command = command.replace("%i", instance)
    return shlex.split(command)


def install_lines(path: Path) -> list[list[str]]:
    """The `sudo ...` commands of the unit's header comment, as argvs."""
    out = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        found = INSTALL.match(line)
        if found:
            out.append(shlex.split(found.group(1)))
    return out


def install(root: Path) -> list[Path]:
    """Run every unit's install lines with `root` standing for /; return the files written.

    `install -Dm644 SRC DST` copies from the repo; the venv and pip lines are what this test
    runs from (.venv); `systemctl` lines are what the test does next. Anything else fails.
    """
    written = []
    for unit in UNITS:
        for argv in install_lines(unit):
            if argv[:2] == ["install", "-Dm644"] and len(argv) == 4:
                src, dst = REPO / argv[2], root / argv[3].lstrip("/")
                assert src.is_file(), f"{unit.name}: install line names a missing file {argv[2]}"
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
                written.append(dst)
            elif argv[:3] == ["python3", "-m", "venv"]:
                assert PRODUCTION_TASKCTL == f"{argv[3]}/bin/taskctl", argv
            elif argv[1:] == ["install", "."]:
                assert PRODUCTION_TASKCTL == f"{Path(argv[0]).parent}/taskctl", argv
            elif argv[0] == "systemctl":
                assert argv[1:3] == ["enable", "--now"], f"{unit.name}: {argv}"
            else:
                raise AssertionError(
                    f"{unit.name}: unknown install command: sudo {' '.join(argv)}"
                )
    return written


def localise(argv: list[str], root: Path, port: str) -> list[str]:
    """A production argv made runnable here: /etc under `root`, the free port, our taskctl."""
    assert argv[0] == PRODUCTION_TASKCTL, argv
    out = []
    for arg in argv[1:]:
        arg = arg.replace(PRODUCTION_PORT, port)
        if arg.startswith("/etc/"):
            arg = str(root / arg.lstrip("/"))
        out.append(arg)
    return out


def stop_like_systemd(proc: Proc, unit: Path) -> int | None:
    """Send the unit's KillSignal; the exit status within its TimeoutStopSec (None: too slow)."""
    service = unit_sections(unit)["Service"]
    sig = getattr(signal, service.get("KillSignal", ["SIGTERM"])[0])
    timeout = float(service.get("TimeoutStopSec", ["90"])[0])
    proc.signal(sig)
    rc = proc.wait(timeout)
    proc.stop()  # reap and close the log (SIGKILL if it is still running)
    return rc


def unit(name: str) -> Path:
    path = DEPLOY / name
    assert path in UNITS
    return path


# --- the unit files ---------------------------------------------------------------------------


def test_there_is_a_unit_for_router_serve_and_robot() -> None:
    """deploy/ has the three units the issue asks for, each with [Unit], [Service], [Install]."""
    names = {u.name for u in UNITS}
    assert names == {"taskctl-router.service", "taskctl-serve.service", "taskctl-robot@.service"}
    for path in UNITS:
        sections = unit_sections(path)
        assert {"Unit", "Service", "Install"} <= set(sections), path.name
        assert sections["Service"]["Type"] == ["simple"], path.name
        assert "2" in sections["Service"]["RestartPreventExitStatus"][0].split(), path.name


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_exec_start_is_a_real_subcommand_with_real_flags(path: Path) -> None:
    """ExecStart parses with taskctl's own parser, and every flag is in `taskctl SUB --help`."""
    argv = exec_start(path, INSTANCES[0])
    assert argv[0] == PRODUCTION_TASKCTL
    try:
        args = build_parser().parse_args(argv[1:])
    except SystemExit as exc:  # argparse exits on bad arguments
        raise AssertionError(f"{path.name}: ExecStart does not parse: {argv}") from exc
    assert args.command == argv[1]
    help_text = subprocess.run(
        [sys.executable, "-m", "taskctl.cli.main", argv[1], "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    for flag in (a.split("=")[0] for a in argv[2:] if a.startswith("--")):
        assert re.search(rf"(^|\s){re.escape(flag)}\b", help_text), (path.name, flag)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
def test_units_pass_systemd_analyze_verify(tmp_path: Path) -> None:
    """`systemd-analyze verify` accepts every unit without a warning (taskctl path localised)."""
    taskctl = Path(sys.executable).with_name("taskctl")
    assert taskctl.is_file(), "the console script of the venv running the tests"
    for path in UNITS:
        (tmp_path / path.name).write_text(
            path.read_text().replace(PRODUCTION_TASKCTL, str(taskctl))
        )
    names = [n.replace("@.service", f"@{INSTANCES[0]}.service") for n in (u.name for u in UNITS)]
    out = subprocess.run(
        ["systemd-analyze", "verify", *(str(tmp_path / n) for n in names)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 0 and out.stderr.strip() == "", out.stderr


# --- installed and running --------------------------------------------------------------------


def test_installed_units_run_router_serve_and_two_robots(procs: Procs, tmp_path: Path) -> None:
    """Installed as the units say, both robots are served and one reaches a goal.

    Recordings land in recording_dir, one per robot; every process stops with exit 0 in time.
    """
    root = tmp_path / "root"
    written = install(root)
    etc = root / "etc" / "taskctl"
    assert (etc / "deploy" / "router.json5") in written
    assert (etc / "deploy" / "serve.toml") in written
    for name in INSTANCES:
        assert (etc / "robots" / f"{name}.dh") in written
    endpoint = free_endpoint()
    port = endpoint.removeprefix("tcp/")
    state_dir = root / "var" / "lib" / "taskctl"  # StateDirectory=taskctl
    for config in (etc / "deploy" / "router.json5", etc / "deploy" / "serve.toml"):
        text = config.read_text()
        assert PRODUCTION_PORT in text, config
        text = text.replace(PRODUCTION_PORT, port)
        # the documented way to turn recordings on (taskctl-serve.service, serve.toml)
        text = text.replace(
            '# recording_dir = "/var/lib/taskctl/', f'recording_dir = "{state_dir}/'
        )
        config.write_text(text)
    assert "recording_dir" in (etc / "deploy" / "serve.toml").read_text()
    check = subprocess.run(
        [sys.executable, "-m", "taskctl.cli.main", "check-config",
         str(etc / "deploy" / "router.json5"), str(etc / "deploy" / "serve.toml")],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert check.returncode == 0, check.stdout + check.stderr

    router_unit, serve_unit = unit("taskctl-router.service"), unit("taskctl-serve.service")
    robot_unit = unit("taskctl-robot@.service")
    router = procs.start(*localise(exec_start(router_unit), root, port))
    serve = procs.start(*localise(exec_start(serve_unit), root, port))
    robots = {
        name: procs.start(*localise(exec_start(robot_unit, name), root, port))
        for name in INSTANCES
    }
    client = PlainClient(endpoint)
    try:
        statuses = {name: client.watch(f"taskctl/{name}/status") for name in INSTANCES}
        for name in INSTANCES:

            def up(n: str = name) -> bool:
                return statuses[n].get("robot_alive") is True

            assert wait_until(up, 30), (name, serve.output(), robots[name].output())
            assert client.alive(f"taskctl/{name}/alive/controller")
            assert client.alive(f"taskctl/{name}/alive/robot")
        arm = DhArm(ROBOTS / "zrobot.dh")
        state = client.watch("taskctl/zrobot/state")
        target = arm.position(arm.q0 + np.array([0.3, -0.2, 0.1]))
        client.put("taskctl/zrobot/goal", {"position": target.tolist()})

        def reached() -> bool:
            q = state.get("q")
            return q is not None and float(np.linalg.norm(arm.position(q) - target)) < 2e-3

        assert wait_until(reached, 30), statuses["zrobot"].snapshot()
    finally:
        client.close()

    for name, proc in robots.items():
        assert stop_like_systemd(proc, robot_unit) == 0, (name, proc.output())
    assert stop_like_systemd(serve, serve_unit) == 0, serve.output()
    assert stop_like_systemd(router, router_unit) == 0, router.output()
    files = sorted(p.name for p in (state_dir / "recordings").glob("*.rrd"))
    assert len(files) == 2, files
    for name, file in zip(sorted(INSTANCES), files, strict=True):
        assert re.fullmatch(rf"{name}_\d{{8}}-\d{{6}}\.rrd", file), file
        t, _ = RecordingData(state_dir / "recordings" / file).scalars(JOINT_POSITION)
        assert len(t) > 10, file


def test_serve_unit_config_errors_exit_2_which_systemd_does_not_restart(
    procs: Procs, tmp_path: Path
) -> None:
    """A broken serve.toml exits 2, which the unit lists in RestartPreventExitStatus."""
    root = tmp_path / "root"
    install(root)
    config = root / "etc" / "taskctl" / "deploy" / "serve.toml"
    config.write_text(config.read_text().replace("rate_hz = 500", "rate_hz = -1", 1))
    serve_unit = unit("taskctl-serve.service")
    serve = procs.start(
        *localise(exec_start(serve_unit), root, free_endpoint().removeprefix("tcp/"))
    )
    assert serve.wait(30) == 2
    assert "rate_hz must be in" in serve.output()
    prevent = unit_sections(serve_unit)["Service"]["RestartPreventExitStatus"][0].split()
    assert "2" in prevent
