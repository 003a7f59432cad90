"""ServeConfig: what `taskctl serve` runs, from a TOML file (or a Zenoh JSON5 file) and flags.

A TOML file (see deploy/serve.toml)::

    robots = ["../robots/zrobot.dh", "../robots/ur5.dh"]  # relative to this file
    rate_hz = 500              # controller ticks per second, per robot
    status_rate_hz = 20        # status messages per second, per robot
    solver = "hqp"             # hqp | weighted | pinv
    qp = "kernel"              # hqp's QP backend: kernel | daqp | osqp
    state_timeout_s = 0.2      # hold when the latest state is older than this
    recording_dir = "recordings"   # a serve-<time>.rrd per run (`record` names one file)
    goal_rate_hz = 500         # goals per second per source (0: no rate limit)
    goal_burst = 100           # goals a source may send at once before the rate applies
    goal_total_rate_hz = 2000  # goals per second per robot, all sources together
    realtime_priority = 0      # SCHED_FIFO priority of the control loop, 1-99 (0: normal)
    fixed_rate = false         # true: a new goal waits for the next tick (default: ticks at once)

    [envelope."*"]             # safety envelope of every robot without a table of its own
    max_goal_step_m = 0.5      # farthest a goal may be from the goal in force [m]

    [envelope.ur5]             # the envelope of robot "ur5" (replaces "*", not merged)
    workspace_box = { lower = [-0.9, -0.9, -0.1], upper = [0.9, 0.9, 1.0] }  # [m], base frame
    workspace_sphere = { center = [0, 0, 0.09], radius = 0.95 }              # [m], base frame
    max_goal_step_m = 0.3
    max_joint_acceleration = 20.0  # [rad/s² or m/s²]; one number, or a list with one per joint
    max_ee_linear_speed = 0.5      # [m/s] per world axis of the end effector's velocity
    max_ee_angular_speed = 1.0     # [rad/s] per world axis of its angular velocity

    [zenoh]
    config = "router.json5"    # optional standard Zenoh JSON5 file, relative to this file
    mode = "client"            # peer | client | router (default: peer if it listens)
    listen = []
    connect = ["tcp/127.0.0.1:7447"]

The same settings can come from a standard Zenoh JSON5 file given as `--config FILE.json5`:
its `metadata.taskctl` object holds the keys above (without `[zenoh]`), and the file itself is
the session's Zenoh config. Flags override the file; unknown keys are rejected. The keys and
their types are the Structs of taskctl.serve.config_file (ServeFile).

Every envelope key is optional; a goal outside the workspace (in every shape given) or farther
than max_goal_step_m from the goal in force is rejected with its reason in status, and the
goal in force stays. A robot with no envelope table (neither its own nor "*") gets the default
of taskctl.serve.default_envelope (a sphere of its reach); an empty table turns the checks off.
See taskctl.serve.envelope and docs/security.md.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from taskctl.control.solvers import QP_BACKENDS
from taskctl.control.stack_spec import StackSpec
from taskctl.errors import ConfigError
from taskctl.link.session import MODES, LinkSettings, Mode, read_zenoh_file
from taskctl.runtime.realtime import check_realtime_priority
from taskctl.serve.collision_config import CollisionSettings, collisions_from_table
from taskctl.serve.config_file import EnvelopeTable, ZenohTable, read_serve_file
from taskctl.serve.envelope import Box, Envelope, Sphere
from taskctl.serve.stack_config import stacks_from_table

SOLVERS = ("hqp", "weighted", "pinv")
ALL_ROBOTS = "*"
"""The envelope table that applies to every robot without a table of its own."""
ZENOH_SUFFIXES = (".json5", ".json", ".yaml", ".yml")


@dataclass(frozen=True)
class ServeConfig:
    """Settings of one `taskctl serve` process.

    robots: robot files, one controller each. rate_hz: control ticks per second [Hz];
    status_rate_hz: status messages per second [Hz]; state_timeout_s: hold when the latest
    joint state is older [s]. record: a .rrd file; recording_dir: a folder for one
    <robot>_<YYYYmmdd-HHMMSS>.rrd per robot and run (record wins). viewer_spawn /
    viewer_connect: also stream to a spawned Rerun viewer / a viewer at that URL
    (rerun+http://...). link: Zenoh session settings.
    goal_rate_hz / goal_burst: the token bucket of each goal source (0 Hz: no rate limit);
    goal_total_rate_hz: all sources of one robot together. envelopes: the safety envelope by
    robot name ("*": every other robot), see `envelope_for`; collisions: the collision
    settings by robot name, see `collision_for`. realtime_priority: run the
    control-loop thread under SCHED_FIFO at this priority (1-99; 0: the normal policy), see
    runtime.realtime.set_realtime. fixed_rate: strictly periodic ticks; by default an accepted
    goal starts a tick at once and the schedule restarts from it (taskctl.runtime.ticker.Ticker).
    """

    robots: tuple[Path, ...] = ()
    rate_hz: float = 500.0
    status_rate_hz: float = 20.0
    solver: str = "hqp"
    qp: str = "kernel"
    state_timeout_s: float = 0.2
    record: Path | None = None
    recording_dir: Path | None = None
    link: LinkSettings = field(default_factory=LinkSettings)
    source: str = "<flags>"
    goal_rate_hz: float = 500.0
    goal_burst: float = 100.0
    goal_total_rate_hz: float = 2000.0
    envelopes: dict[str, Envelope] = field(default_factory=dict)
    collisions: dict[str, CollisionSettings] = field(default_factory=dict)
    stacks: dict[str, StackSpec] = field(default_factory=dict)
    viewer_spawn: bool = False
    viewer_connect: str | None = None
    realtime_priority: int = 0
    fixed_rate: bool = False

    def collision_for(self, robot: str) -> CollisionSettings:
        """The collision settings of `robot`: its own table, else "*", else off."""
        return self.collisions.get(robot, self.collisions.get(ALL_ROBOTS, CollisionSettings()))

    def envelope_for(self, robot: str) -> Envelope:
        """The envelope of `robot`: its own table, else the "*" table, else none (all off)."""
        return self.envelopes.get(robot, self.envelopes.get(ALL_ROBOTS, Envelope()))

    def validate(self) -> ServeConfig:
        """Return self, or raise ConfigError naming the setting and what was expected."""
        where = self.source
        if not self.robots:
            raise ConfigError(
                f"{where}: no robot files; give ROBOT_FILE... or robots = [...] in the config"
            )
        for path in self.robots:
            if not path.is_file():
                raise ConfigError(f"{where}: robot file {path} does not exist")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10_000.0):
            raise ConfigError(f"{where}: rate_hz must be in [1, 10000] Hz, got {self.rate_hz}")
        if not (math.isfinite(self.status_rate_hz) and 0.0 < self.status_rate_hz):
            raise ConfigError(
                f"{where}: status_rate_hz must be a positive number, got {self.status_rate_hz}"
            )
        if not (math.isfinite(self.state_timeout_s) and self.state_timeout_s > 0.0):
            raise ConfigError(
                f"{where}: state_timeout_s must be a positive number of seconds, "
                f"got {self.state_timeout_s}"
            )
        check_realtime_priority(self.realtime_priority, f"{where}: realtime_priority")
        if self.qp not in QP_BACKENDS:
            raise ConfigError(
                f"{where}: unknown qp backend {self.qp!r}; backends: {', '.join(QP_BACKENDS)}"
            )
        if self.solver not in SOLVERS:
            raise ConfigError(
                f"{where}: unknown solver {self.solver!r}; solvers: {', '.join(SOLVERS)}"
            )
        if not (math.isfinite(self.goal_rate_hz) and self.goal_rate_hz >= 0.0):
            raise ConfigError(
                f"{where}: goal_rate_hz must be a number >= 0 [goals/s] (0: no limit), "
                f"got {self.goal_rate_hz}"
            )
        if self.goal_rate_hz > 0.0:
            if not (math.isfinite(self.goal_burst) and self.goal_burst >= 1.0):
                raise ConfigError(f"{where}: goal_burst must be >= 1 goal, got {self.goal_burst}")
            if not (
                math.isfinite(self.goal_total_rate_hz)
                and self.goal_total_rate_hz >= self.goal_rate_hz
            ):
                raise ConfigError(
                    f"{where}: goal_total_rate_hz must be a number >= goal_rate_hz "
                    f"({self.goal_rate_hz:g}), got {self.goal_total_rate_hz}"
                )
        return self


def load_serve_config(
    path: str | Path | None = None,
    *,
    robots: list[str] | None = None,
    rate_hz: float | None = None,
    status_rate_hz: float | None = None,
    solver: str | None = None,
    qp: str | None = None,
    state_timeout_s: float | None = None,
    realtime_priority: int | None = None,
    fixed_rate: bool | None = None,
    record: str | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    zenoh_config: str | None = None,
    mode: str | None = None,
) -> ServeConfig:
    """Read `path` (TOML, or Zenoh JSON5 with `metadata.taskctl`), apply the flags, validate.

    Every keyword that is not None overrides the file. Raise ConfigError on a bad file,
    an unknown key or an invalid value.
    """
    config = ServeConfig() if path is None else _read_file(Path(path))
    link = config.link
    if listen:
        link = replace(link, listen=tuple(listen))
    if connect:
        link = replace(link, connect=tuple(connect))
    if zenoh_config is not None:
        link = replace(link, config_file=Path(zenoh_config))
    if mode is not None:
        link = replace(link, mode=_mode(mode, "--mode"))
    overrides: dict[str, Any] = {"link": link}
    if robots:
        overrides["robots"] = tuple(Path(r) for r in robots)
    for name, value in (
        ("rate_hz", rate_hz),
        ("status_rate_hz", status_rate_hz),
        ("solver", solver),
        ("qp", qp),
        ("state_timeout_s", state_timeout_s),
        ("realtime_priority", realtime_priority),
        ("fixed_rate", fixed_rate),
    ):
        if value is not None:
            overrides[name] = value
    if record is not None:
        overrides["record"] = Path(record)
    return replace(config, **overrides).validate()


def _read_file(path: Path) -> ServeConfig:
    if path.suffix.lower() in ZENOH_SUFFIXES:
        metadata = read_zenoh_file(path)
        table = metadata.get("taskctl", {})
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: metadata.taskctl must be an object")
        if "zenoh" in table:
            raise ConfigError(
                f"{path}: metadata.taskctl.zenoh is not allowed; this file is the Zenoh config"
            )
        config = _from_table(table, path, "metadata.taskctl.")
        return replace(config, link=replace(config.link, config_file=path))
    if path.suffix.lower() != ".toml":
        raise ConfigError(
            f"{path}: unknown config type; expected .toml or a Zenoh {', '.join(ZENOH_SUFFIXES)}"
        )
    try:
        with path.open("rb") as f:
            table = tomllib.load(f)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text") from exc
    return _from_table(table, path, "")


def _from_table(table: dict[str, Any], path: Path, prefix: str) -> ServeConfig:
    """The ServeConfig of a file's table (its types checked by config_file.ServeFile)."""
    base = path.parent
    f = read_serve_file(table, path, prefix)
    out: dict[str, Any] = {"source": str(path)}
    if f.robots is not None:
        out["robots"] = tuple(_resolve(base, r) for r in f.robots)
    for name in (
        "rate_hz",
        "status_rate_hz",
        "state_timeout_s",
        "goal_rate_hz",
        "goal_burst",
        "goal_total_rate_hz",
        "realtime_priority",
        "fixed_rate",
        "solver",
        "qp",
    ):
        value = getattr(f, name)
        if value is not None:
            out[name] = value
    for name in ("record", "recording_dir"):
        if getattr(f, name) is not None:
            out[name] = _resolve(base, getattr(f, name))
    if f.envelope is not None:
        out["envelopes"] = {
            robot: _envelope(sub, f"{path}: {prefix}envelope.{robot}")
            for robot, sub in f.envelope.items()
        }
    if f.collision is not None:
        out["collisions"] = collisions_from_table(f.collision, path, prefix)
    if f.stack is not None:
        out["stacks"] = stacks_from_table(f.stack, path, prefix)
    link = LinkSettings() if f.zenoh is None else _link(f.zenoh, path, base)
    return ServeConfig(link=link, **out)


def _envelope(table: EnvelopeTable, where: str) -> Envelope:
    """The Envelope of one [envelope.<robot>] table; its own checks' errors name `where`."""
    box, sphere = table.workspace_box, table.workspace_sphere
    acceleration = table.max_joint_acceleration
    try:
        return Envelope(
            box=None if box is None else Box(_point(box.lower), _point(box.upper)),
            sphere=None if sphere is None else Sphere(_point(sphere.center), sphere.radius),
            max_goal_step=table.max_goal_step_m,
            max_joint_acceleration=tuple(acceleration)
            if isinstance(acceleration, list)
            else acceleration,
            **{
                name: getattr(table, name)
                for name in ("max_ee_linear_speed", "max_ee_angular_speed")
                if getattr(table, name) is not None
            },
        )
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _point(values: list[float]) -> tuple[float, float, float]:
    x, y, z = values  # three, checked by config_file.Point
    return (x, y, z)


def _link(table: ZenohTable, path: Path, base: Path) -> LinkSettings:
    config_file = None
    if table.config is not None:
        config_file = _resolve(base, table.config)
        if not config_file.is_file():
            raise ConfigError(f"{path}: zenoh.config {config_file} does not exist")
    mode = None if table.mode is None else _mode(table.mode, f"{path}: zenoh.mode")
    return LinkSettings(
        listen=tuple(table.listen),
        connect=tuple(table.connect),
        mode=mode,
        config_file=config_file,
    )


def _mode(value: object, where: str) -> Mode:
    for mode in MODES:
        if value == mode:
            return mode
    raise ConfigError(f"{where}: unknown mode {value!r}; modes: {', '.join(MODES)}")


def _resolve(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p
