"""Where ``HapticDevice`` and ``connect`` were defined before the session was split by job;
kept so that ``from host.device import ...`` goes on working. The session is
``host.session``, one run ``host.run``, the options ``host.options``."""

from host.options import device_label, parse_das, resolve_device
from host.session import DeviceMismatchError, HapticDevice, connect
from runtime.options import check_port

__all__ = [
    "DeviceMismatchError",
    "HapticDevice",
    "check_port",
    "connect",
    "device_label",
    "parse_das",
    "resolve_device",
]
