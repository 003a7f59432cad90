"""What `taskctl --help` tells a newcomer: what taskctl is, first commands, where the docs are."""

from __future__ import annotations

DESCRIPTION = """\
taskctl moves a serial robot arm to end-effector goals with prioritised tasks (reach a point,
align the tool, keep a posture) under joint position and velocity limits. It reads a robot
file (the seed's DH format, TOML, or a URDF), runs the controller in-process or as a daemon
that talks to robots over Zenoh, and records sessions for the Rerun viewer."""

EPILOG = """\
first steps:
  taskctl info robots/ur5.dh                         joints, limits, tasks of a robot file
  taskctl run robots/ur5.dh --goal 0.4 -0.1 0.5      drive a simulated arm to a goal
  taskctl serve robots/ur5.dh & taskctl robot robots/ur5.dh --sim &
  taskctl goal ur5 0.4 -0.1 0.5 --rpy 3.1416 0 0     the daemon, a simulated robot, a goal

Every command has --help. Exit codes: 0 done, 1 ran but did not reach the goal, 2 bad input,
3 could not start. Errors are one line: 'taskctl <command>: error: ...'.
Docs: README.md (quick start, commands), docs/robot-files.md (robot file formats),
docs/protocol.md (Zenoh keys and messages), docs/security.md, docs/benchmarks.md."""
