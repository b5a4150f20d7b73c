"""Device models for every device of the seed papers, behind one interface (``base``)."""

from devices.base import (
    ActuatorSpec,
    CountUnwrapper,
    DeviceError,
    DeviceModel,
    EncoderSpec,
    ForwardSolution,
    JointLimitError,
    NoValidSolutionError,
    SingularityError,
    UnknownDeviceError,
)
from devices.registry import DEFAULT_DEVICE, available_devices, load_device, read_params

__all__ = [
    "DEFAULT_DEVICE",
    "ActuatorSpec",
    "CountUnwrapper",
    "DeviceError",
    "DeviceModel",
    "EncoderSpec",
    "ForwardSolution",
    "JointLimitError",
    "NoValidSolutionError",
    "SingularityError",
    "UnknownDeviceError",
    "available_devices",
    "load_device",
    "read_params",
]
