"""ServeConfig: what `taskctl serve` runs, from a TOML file (or a Zenoh JSON5 file) and flags.

A TOML file (see deploy/serve.toml)::

    robots = ["../robots/zrobot.dh", "../robots/ur5.dh"]  # relative to this file
    rate_hz = 500              # controller ticks per second, per robot
    status_rate_hz = 20        # status messages per second, per robot
    solver = "hqp"             # hqp | weighted | pinv
    state_timeout_s = 0.2      # hold when the latest state is older than this
    recording_dir = "recordings"   # a serve-<time>.rrd per run (`record` names one file)

    [zenoh]
    config = "router.json5"    # optional standard Zenoh JSON5 file, relative to this file
    mode = "client"            # peer | client | router (default: peer if it listens)
    listen = []
    connect = ["tcp/127.0.0.1:7447"]

The same settings can come from a standard Zenoh JSON5 file given as `--config FILE.json5`:
its `metadata.taskctl` object holds the keys above (without `[zenoh]`), and the file itself is
the session's Zenoh config. Flags override the file; unknown keys are rejected.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from taskctl.errors import ConfigError
from taskctl.link import MODES, LinkSettings, Mode, read_zenoh_file

SOLVERS = ("hqp", "weighted", "pinv")
TOP_KEYS = (
    "robots",
    "rate_hz",
    "status_rate_hz",
    "solver",
    "state_timeout_s",
    "record",
    "recording_dir",
    "zenoh",
)
ZENOH_KEYS = ("config", "mode", "listen", "connect")
ZENOH_SUFFIXES = (".json5", ".json", ".yaml", ".yml")


@dataclass(frozen=True)
class ServeConfig:
    """Settings of one `taskctl serve` process.

    robots: robot files, one controller each. rate_hz: control ticks per second [Hz];
    status_rate_hz: status messages per second [Hz]; state_timeout_s: hold when the latest
    joint state is older [s]. record: a .rrd file; recording_dir: a folder for one
    serve-<UTC time>.rrd per run (record wins). link: Zenoh session settings.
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

    def recording_path(self) -> Path | None:
        """The recording file for this run, or None if nothing is recorded."""
        if self.record is not None:
            return self.record
        if self.recording_dir is not None:
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            return self.recording_dir / f"serve-{stamp}.rrd"
        return None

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
        if self.solver not in SOLVERS:
            raise ConfigError(
                f"{where}: unknown solver {self.solver!r}; solvers: {', '.join(SOLVERS)}"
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
    for name in ("rate_hz", "status_rate_hz", "state_timeout_s"):
        if name in table:
            value = table[name]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{path}: {prefix}{name} must be a number, got {value!r}")
            out[name] = float(value)
    if "solver" in table:
        if not isinstance(table["solver"], str):
            raise ConfigError(f"{path}: {prefix}solver must be a string")
        out["solver"] = table["solver"]
    for name in ("record", "recording_dir"):
        if name in table:
            if not isinstance(table[name], str):
                raise ConfigError(f"{path}: {prefix}{name} must be a path")
            out[name] = _resolve(base, table[name])
    link = LinkSettings()
    if "zenoh" in table:
        link = _link_from_table(table["zenoh"], path, base)
    return ServeConfig(link=link, **out)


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
