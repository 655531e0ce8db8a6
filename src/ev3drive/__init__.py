"""ev3drive: the EV3 drive-wheel modelling and control lab, without MATLAB or Simulink.

The data flows one way::

    params -> plant + signals + controllers -> sim -> ident / design -> analysis -> plots -> report

Only the names in ``__all__`` are the public API.
"""

from __future__ import annotations

from .errors import Ev3DriveError, ParameterError
from .params import (
    LAB_ALIASES,
    BatteryParams,
    BodyParams,
    DisturbanceParams,
    FirmwareParams,
    LabParams,
    ModelRanges,
    MotorParams,
    Push,
    RobotParams,
    SensorParams,
    default_robot,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "Ev3DriveError",
    "ParameterError",
    "LAB_ALIASES",
    "BatteryParams",
    "BodyParams",
    "DisturbanceParams",
    "FirmwareParams",
    "LabParams",
    "ModelRanges",
    "MotorParams",
    "Push",
    "RobotParams",
    "SensorParams",
    "default_robot",
]
