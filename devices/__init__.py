"""Device models for every device of the five papers (docs/papers.md), behind one interface
(``base``); device families are pluggable (``register_family``, the ``hapticnet.devices``
entry-point group) and parameter files are read with messages naming the file and the key
(``params_common``)."""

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
from devices.params_common import ParamError, Params, parse_joints
from devices.registry import (
    DEFAULT_DEVICE,
    ENTRY_POINT_GROUP,
    available_devices,
    family_class,
    known_families,
    load_device,
    read_params,
    register_family,
)

__all__ = [
    "DEFAULT_DEVICE",
    "ENTRY_POINT_GROUP",
    "ActuatorSpec",
    "CountUnwrapper",
    "DeviceError",
    "DeviceModel",
    "EncoderSpec",
    "ForwardSolution",
    "JointLimitError",
    "NoValidSolutionError",
    "ParamError",
    "Params",
    "SingularityError",
    "UnknownDeviceError",
    "available_devices",
    "family_class",
    "known_families",
    "load_device",
    "parse_joints",
    "read_params",
    "register_family",
]
