"""hapticnet's host side, and the Python API of the framework (docs/api.md)::

    import asyncio
    import host

    async def main():
        async with host.connect("127.0.0.1:5005", device="spbs") as dev:
            result = await dev.run("wall", duration_s=5.0)      # the framework owns the loop
            state = await dev.step(force=(0.0, 0.0, -1.0))      # or the user does
        print(result.as_dict())

    asyncio.run(main())

Every name below is defined once elsewhere and re-exported here; the closing section of
docs/api.md lists where.
"""

from importlib import metadata as _metadata

from devices import DeviceModel, load_device
from devices import register_family as register_device_family
from host.drivers import Driver, DriverSpec, available_drivers, register_driver
from host.options import LinkOptions, OptionError
from host.rendering import Effect, Scene, as_scene, load_scene, register_effect
from host.results import DeviceState, Outcome, RunResult
from host.sdk import Servo, open
from host.session import DeviceMismatchError, HapticDevice, connect
from protocol.errors import ConfigurationError, HapticError, HapticTimeoutError, LinkLostError

try:
    __version__ = _metadata.version("hapticnet")
except _metadata.PackageNotFoundError:  # run from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = [
    "ConfigurationError",
    "DeviceMismatchError",
    "DeviceModel",
    "DeviceState",
    "Driver",
    "DriverSpec",
    "Effect",
    "HapticDevice",
    "HapticError",
    "HapticTimeoutError",
    "LinkLostError",
    "LinkOptions",
    "OptionError",
    "Outcome",
    "RunResult",
    "Scene",
    "Servo",
    "__version__",
    "as_scene",
    "available_drivers",
    "connect",
    "load_device",
    "load_scene",
    "open",
    "register_device_family",
    "register_driver",
    "register_effect",
]
