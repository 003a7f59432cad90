"""`taskctl serve` from the command line: flags and the config file → ServeConfig → the daemon."""

from __future__ import annotations

import dataclasses
from typing import Any

from taskctl.cli.run import split_connect
from taskctl.errors import ConfigError
from taskctl.runtime.signals import run_with_signals
from taskctl.serve.config import load_serve_config
from taskctl.serve.daemon import run_serve


def serve_command(args: Any) -> int:
    """The `taskctl serve` handler: config from file and flags, signals, exit status."""
    endpoints, viewers = split_connect(args.connect)
    if len(viewers) > 1:
        raise ConfigError(f"--connect: one viewer URL at most, got {', '.join(viewers)}")
    config = load_serve_config(
        args.config,
        robots=args.robot_files,
        rate_hz=args.rate,
        solver=args.solver,
        qp=args.qp,
        state_timeout_s=args.state_timeout,
        status_rate_hz=args.status_rate,
        realtime_priority=args.realtime_priority,
        fixed_rate=args.fixed_rate,
        record=args.record,
        listen=args.listen,
        connect=endpoints or None,
        zenoh_config=args.zenoh_config,
    )
    if args.spawn or viewers:
        config = dataclasses.replace(
            config, viewer_spawn=bool(args.spawn), viewer_connect=viewers[0] if viewers else None
        )
    return run_with_signals(lambda stop: run_serve(config, stop), "taskctl serve")
