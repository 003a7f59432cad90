"""The robot driver interface: what `taskctl robot` needs from a simulator or a real arm.

The robot process owns the loop, at its rate (see taskctl.robot.process)::

    state = driver.read()                 # MEASURED q, q̇ (and effort where the driver has it)
    ... the guard checks the latest command (limits, freshness, lease, e-stop) ...
    driver.command_velocity(qdot)         # or command_position(q_target), or stop()
    driver.step(dt)                       # a simulator advances dt; hardware does nothing
    publish(state)

Every vector is in the robot file's joint order, in rad (revolute) or m (prismatic), and
rad/s or m/s for velocities; efforts are N·m or N. Commands reach a driver only after the
guard has checked them: a driver does not re-check limits, it only refuses what it cannot do.

Drivers are found by name: the built-ins below, then any installed distribution's entry
point in the group ``taskctl.robot_drivers`` (``name = "package.module:DriverClass"``).
"""

from __future__ import annotations

import abc
import importlib
import importlib.metadata
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from taskctl.errors import ConfigError
from taskctl.model.robot_model import RobotModel
from urdf_gen.robot_file import RobotFile

FloatArray = NDArray[np.float64]

Interface = Literal["velocity", "position"]
"""How a driver takes commands: joint velocities (ros2_control velocity, UR speedj) or
joint positions (ros2_control position, a servo's set point)."""

ENTRY_POINT_GROUP = "taskctl.robot_drivers"
"""The entry point group third-party drivers register in (value: ``module:Class``)."""

BUILTIN_DRIVERS: dict[str, str] = {
    "kinematic": "taskctl.robot.drivers.kinematic:KinematicDriver",
    "mujoco": "taskctl.robot.drivers.mujoco:MujocoDriver",
    "ros2": "taskctl.robot.drivers.ros2:Ros2Driver",
}
"""name → ``module:Class`` of the drivers shipped with taskctl, imported only when chosen
(mujoco needs the `physics` extra)."""

EXTRA_OF: dict[str, str] = {"mujoco": "physics", "ros2": "ros2"}
"""The pip extra a built-in driver's dependencies come from."""


class MeasuredState(NamedTuple):
    """One measurement of the arm, in the robot file's joint order.

    q: joint positions [rad or m]; qdot: joint velocities [rad/s or m/s]; effort: joint
    torques [N·m] or forces [N] where the driver measures them, else None; stamp: when it was
    measured [s] on the driver's clock (time.time() for real-time drivers, simulated time for
    a simulator stepped faster than real time).
    """

    q: FloatArray
    qdot: FloatArray
    effort: FloatArray | None
    stamp: float


@dataclass(frozen=True)
class DriverContext:
    """What a driver is built from.

    robot: the Pinocchio model (joint order, limits, URDF text); robot_file: the parsed robot
    file it came from (None when built from URDF text alone); rate_hz: the robot loop's rate;
    options: driver-specific settings as text (``--driver-option KEY=VALUE``), each driver
    parses and checks its own and raises ConfigError naming an unknown key (see
    taskctl.robot.drivers.options); clock: the time source of MeasuredState.stamp [s]
    (a benchmark that steps a simulator faster than real time passes simulated time); stop:
    set by the robot process's SIGINT/SIGTERM handler: a driver that waits while it starts
    (for a router, a first measurement) gives up at once when it is set, raising LinkError.
    """

    robot: RobotModel
    robot_file: RobotFile | None = None
    rate_hz: float = 500.0
    options: Mapping[str, str] = field(default_factory=dict)
    clock: Callable[[], float] = time.time
    stop: threading.Event = field(default_factory=threading.Event)


class RobotDriver(abc.ABC):
    """One arm, simulated or real, behind the robot process's guard.

    `interface` says which command the driver follows (the process sends the command's
    q̇ to a velocity driver, its q target to a position driver); a driver may accept the
    other kind too. Methods are called from the robot loop's thread only.
    """

    name: ClassVar[str]
    dynamics: ClassVar[bool] = False
    """True for a driver whose arm has mass (a physics simulator): it uses the inertials."""
    interface: Interface
    max_state_age_s: float | None = None
    """A measurement older than this [s] (its stamp against the driver's clock) is stale: the
    robot process publishes no state, which holds the controller, and stops the arm until a
    fresh one arrives. None: never stale (a simulator measures every step)."""

    @abc.abstractmethod
    def __init__(self, context: DriverContext) -> None:
        """Build the driver; raise ConfigError (bad option) or TaskctlError (cannot start)."""

    @abc.abstractmethod
    def read(self) -> MeasuredState:
        """The latest measured state (a copy the caller may keep)."""

    @abc.abstractmethod
    def command_velocity(self, qdot: FloatArray) -> None:
        """Follow joint velocities q̇ [rad/s or m/s] until the next command."""

    @abc.abstractmethod
    def command_position(self, q: FloatArray) -> None:
        """Servo to joint positions q [rad or m] until the next command."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop the arm: zero velocity (velocity interface) or hold the measured position."""

    @abc.abstractmethod
    def step(self, dt: float) -> None:
        """Advance a simulator by dt [s]; a hardware driver does nothing."""

    @abc.abstractmethod
    def health(self) -> dict[str, Any]:
        """Driver-specific health, JSON-ready (e.g. torque saturation, tracking error)."""

    def close(self) -> None:  # noqa: B027 - drivers without resources need not override it
        """Release the driver's resources (connections, simulator state)."""

    def __enter__(self) -> RobotDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def driver_names() -> list[str]:
    """The names `load_driver` knows: the built-ins, then registered entry points, sorted."""
    return sorted(set(BUILTIN_DRIVERS) | set(_entry_points()))


def _import_target(name: str, target: str) -> object:
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        extra = EXTRA_OF.get(name)
        hint = f"; install it with pip install 'taskctl[{extra}]'" if extra else ""
        raise ConfigError(
            f"robot driver {name!r} cannot be imported ({module_name}: {exc}){hint}"
        ) from exc
    try:
        return getattr(module, attr) if attr else module
    except AttributeError as exc:
        raise ConfigError(f"robot driver {name!r}: {module_name} has no {attr!r}") from exc


def load_driver(name: str) -> type[RobotDriver]:
    """The driver class called `name`, or ConfigError listing the known names."""
    if name in BUILTIN_DRIVERS:
        cls = _import_target(name, BUILTIN_DRIVERS[name])
    else:
        points = _entry_points()
        if name not in points:
            known = ", ".join(driver_names())
            raise ConfigError(f"unknown robot driver {name!r}; known drivers: {known}")
        try:
            cls = points[name].load()
        except Exception as exc:  # a third party's import error of any kind
            raise ConfigError(
                f"robot driver {name!r} (entry point {points[name].value}) cannot be loaded: {exc}"
            ) from exc
    if not (isinstance(cls, type) and issubclass(cls, RobotDriver)):
        raise ConfigError(f"robot driver {name!r} is not a taskctl RobotDriver subclass: {cls!r}")
    return cls
