"""Robot drivers: one interface (driver.py) in front of a simulator or a real arm."""

from taskctl.robot.drivers.driver import (
    ENTRY_POINT_GROUP,
    DriverContext,
    Interface,
    MeasuredState,
    RobotDriver,
    driver_names,
    load_driver,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "DriverContext",
    "Interface",
    "MeasuredState",
    "RobotDriver",
    "driver_names",
    "load_driver",
]
