"""ServeConfig: what `taskctl serve` runs, from a TOML file (or a Zenoh JSON5 file) and flags.

A TOML file (see deploy/serve.toml)::

    robots = ["../robots/zrobot.dh", "../robots/ur5.dh"]  # relative to this file
    rate_hz = 500              # controller ticks per second, per robot
    status_rate_hz = 20        # status messages per second, per robot
    solver = "hqp"             # hqp | weighted | pinv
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
the session's Zenoh config. Flags override the file; unknown keys are rejected.

Every envelope key is optional; a goal outside the workspace (in every shape given) or farther
than max_goal_step_m from the goal in force is rejected with its reason in status, and the
goal in force stays. See taskctl.serve.envelope and docs/security.md.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from taskctl.errors import ConfigError
from taskctl.link.session import MODES, LinkSettings, Mode, read_zenoh_file
from taskctl.runtime.realtime import check_realtime_priority
from taskctl.serve.envelope import Box, Envelope, Sphere

SOLVERS = ("hqp", "weighted", "pinv")
TOP_KEYS = (
    "robots",
    "rate_hz",
    "status_rate_hz",
    "solver",
    "state_timeout_s",
    "record",
    "recording_dir",
    "goal_rate_hz",
    "goal_burst",
    "goal_total_rate_hz",
    "realtime_priority",
    "fixed_rate",
    "envelope",
    "zenoh",
)
ENVELOPE_KEYS = (
    "workspace_box",
    "workspace_sphere",
    "max_goal_step_m",
    "max_joint_acceleration",
    "max_ee_linear_speed",
    "max_ee_angular_speed",
)
ALL_ROBOTS = "*"
"""The envelope table that applies to every robot without a table of its own."""
ZENOH_KEYS = ("config", "mode", "listen", "connect")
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
    robot name ("*": every other robot), see `envelope_for`. realtime_priority: run the
    control-loop thread under SCHED_FIFO at this priority (1-99; 0: the normal policy), see
    runtime.realtime.set_realtime. fixed_rate: strictly periodic ticks; by default an accepted
    goal starts a tick at once and the schedule restarts from it (taskctl.runtime.ticker.Ticker).
    """

    robots: tuple[Path, ...] = ()
    rate_hz: float = 500.0
    status_rate_hz: float = 20.0
    solver: str = "hqp"
    state_timeout_s: float = 0.2
    record: Path | None = None
    recording_dir: Path | None = None
    link: LinkSettings = field(default_factory=LinkSettings)
    source: str = "<flags>"
    goal_rate_hz: float = 500.0
    goal_burst: float = 100.0
    goal_total_rate_hz: float = 2000.0
    envelopes: dict[str, Envelope] = field(default_factory=dict)
    viewer_spawn: bool = False
    viewer_connect: str | None = None
    realtime_priority: int = 0
    fixed_rate: bool = False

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
    base = path.parent
    unknown = [k for k in table if k not in TOP_KEYS]
    if unknown:
        raise ConfigError(
            f"{path}: unknown key {prefix}{unknown[0]!r}; keys: {', '.join(TOP_KEYS)}"
        )
    out: dict[str, Any] = {"source": str(path)}
    if "robots" in table:
        robots = table["robots"]
        if not (isinstance(robots, list) and all(isinstance(r, str) for r in robots)):
            raise ConfigError(f"{path}: {prefix}robots must be a list of file paths")
        out["robots"] = tuple(_resolve(base, r) for r in robots)
    for name in (
        "rate_hz",
        "status_rate_hz",
        "state_timeout_s",
        "goal_rate_hz",
        "goal_burst",
        "goal_total_rate_hz",
    ):
        if name in table:
            value = table[name]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{path}: {prefix}{name} must be a number, got {value!r}")
            out[name] = float(value)
    if "realtime_priority" in table:
        name = f"{path}: {prefix}realtime_priority"
        out["realtime_priority"] = check_realtime_priority(table["realtime_priority"], name)
    if "fixed_rate" in table:
        if not isinstance(table["fixed_rate"], bool):
            raise ConfigError(
                f"{path}: {prefix}fixed_rate must be true or false, got {table['fixed_rate']!r}"
            )
        out["fixed_rate"] = table["fixed_rate"]
    if "solver" in table:
        if not isinstance(table["solver"], str):
            raise ConfigError(f"{path}: {prefix}solver must be a string")
        out["solver"] = table["solver"]
    for name in ("record", "recording_dir"):
        if name in table:
            if not isinstance(table[name], str):
                raise ConfigError(f"{path}: {prefix}{name} must be a path")
            out[name] = _resolve(base, table[name])
    if "envelope" in table:
        out["envelopes"] = _envelopes_from_table(table["envelope"], path, prefix)
    link = LinkSettings()
    if "zenoh" in table:
        link = _link_from_table(table["zenoh"], path, base)
    return ServeConfig(link=link, **out)


def _envelopes_from_table(table: object, path: Path, prefix: str) -> dict[str, Envelope]:
    if not isinstance(table, dict):
        raise ConfigError(
            f"{path}: {prefix}envelope must be a table of robot names ([envelope.<robot>])"
        )
    envelopes: dict[str, Envelope] = {}
    for robot, sub in table.items():
        where = f"{path}: {prefix}envelope.{robot}"
        if not isinstance(sub, dict):
            raise ConfigError(f"{where} must be a table; keys: {', '.join(ENVELOPE_KEYS)}")
        unknown = [k for k in sub if k not in ENVELOPE_KEYS]
        if unknown:
            raise ConfigError(
                f"{where}: unknown key {unknown[0]!r}; keys: {', '.join(ENVELOPE_KEYS)}"
            )
        try:
            envelopes[robot] = _envelope(sub, where)
        except ConfigError as exc:
            if str(exc).startswith(where):
                raise
            raise ConfigError(f"{where}: {exc}") from exc
    return envelopes


def _envelope(table: dict[str, Any], where: str) -> Envelope:
    box = sphere = None
    if "workspace_box" in table:
        value = table["workspace_box"]
        if not (isinstance(value, dict) and set(value) == {"lower", "upper"}):
            raise ConfigError(
                f"{where}: workspace_box must be {{ lower = [x, y, z], upper = [x, y, z] }} [m]"
            )
        lower = _point(value["lower"], where, "workspace_box.lower")
        box = Box(lower, _point(value["upper"], where, "workspace_box.upper"))
    if "workspace_sphere" in table:
        value = table["workspace_sphere"]
        if not (isinstance(value, dict) and set(value) == {"center", "radius"}):
            raise ConfigError(
                f"{where}: workspace_sphere must be {{ center = [x, y, z], radius = r }} [m]"
            )
        radius = _config_number(value["radius"], where, "workspace_sphere.radius")
        sphere = Sphere(_point(value["center"], where, "workspace_sphere.center"), radius)
    step = None
    if "max_goal_step_m" in table:
        step = _config_number(table["max_goal_step_m"], where, "max_goal_step_m")
    acceleration: float | tuple[float, ...] | None = None
    if "max_joint_acceleration" in table:
        value = table["max_joint_acceleration"]
        if isinstance(value, list):
            acceleration = tuple(
                _config_number(v, where, f"max_joint_acceleration[{i}]")
                for i, v in enumerate(value)
            )
        else:
            acceleration = _config_number(value, where, "max_joint_acceleration")
    speeds = {
        name: _config_number(table[name], where, name)
        for name in ("max_ee_linear_speed", "max_ee_angular_speed")
        if name in table
    }
    return Envelope(
        box=box, sphere=sphere, max_goal_step=step, max_joint_acceleration=acceleration, **speeds
    )


def _config_number(value: object, where: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
    return float(value)


def _point(value: object, where: str, name: str) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3):
        raise ConfigError(f"{where}: {name} must be 3 numbers [m], got {value!r}")
    x, y, z = (_config_number(v, where, name) for v in value)
    return (x, y, z)


def _link_from_table(table: object, path: Path, base: Path) -> LinkSettings:
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [zenoh] must be a table")
    unknown = [k for k in table if k not in ZENOH_KEYS]
    if unknown:
        raise ConfigError(
            f"{path}: unknown key zenoh.{unknown[0]!r}; keys: {', '.join(ZENOH_KEYS)}"
        )
    endpoints: dict[str, tuple[str, ...]] = {}
    for name in ("listen", "connect"):
        value = table.get(name, [])
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{path}: zenoh.{name} must be a list of endpoints")
        endpoints[name] = tuple(value)
    config_file = None
    if "config" in table:
        if not isinstance(table["config"], str):
            raise ConfigError(f"{path}: zenoh.config must be a path")
        config_file = _resolve(base, table["config"])
        if not config_file.is_file():
            raise ConfigError(f"{path}: zenoh.config {config_file} does not exist")
    mode = _mode(table["mode"], f"{path}: zenoh.mode") if "mode" in table else None
    return LinkSettings(
        listen=endpoints["listen"],
        connect=endpoints["connect"],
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
