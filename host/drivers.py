"""Drivers: what moves the lock-step core's bytes over a socket. Both shipped drivers run the
same pure ``LockStepCore`` (``host.link``) and implement one ``Driver`` protocol:

- ``asyncio`` (``host.transport.DataLink``): the event loop sleeps between packets;
- ``busy-poll`` (``host.busypoll.BusyPollLink``): a thread spins on a non-blocking socket
  (lower latency, one core at 100 %).

Another installed package adds a driver under the entry-point group ``hapticnet.drivers``
(name -> a factory ``factory(transport, host, port) -> Driver``), or a program registers one
with ``register_driver(name, factory)``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from importlib import metadata
from typing import Protocol, runtime_checkable

from host.busypoll import BusyPollLink
from host.link import LockStepCore
from host.transport import DataLink
from protocol.errors import ConfigurationError

ENTRY_POINT_GROUP = "hapticnet.drivers"


@runtime_checkable
class Driver(Protocol):
    """A connected data socket that runs a ``LockStepCore``."""

    kind: str  # "udp" or "tcp"
    # a driver that keeps its CPU busy between packets sets ``spins = True``: it is refused
    # real-time priority (``HapticDevice.run(realtime_priority=...)``)
    local_port: int | None  # known after ``connect``, before the box is claimed

    async def connect(self, timeout_s: float = 1.0) -> None:
        """Open the data socket; a ``HapticError`` naming the address if it cannot."""

    async def run(
        self,
        core: LockStepCore,
        *,
        duration_s: float | None = None,
        stop: asyncio.Event | None = None,
        first_reply_timeout_s: float = 1.0,
    ) -> None:
        """The framework-owned loop: until the duration is over or ``stop`` is set; raises
        ``LinkLostError`` or another ``HapticError`` when the link fails."""

    async def exchange(
        self, core: LockStepCore, command: bytes, *, first_reply_timeout_s: float = 1.0
    ) -> None:
        """One command of a loop the user owns; returns once its reply has been taken."""

    def send_final(self, commands: list[bytes]) -> None:
        """Best-effort send of the stopping commands; never raises."""

    async def close(self) -> None:
        """Close the socket."""


DriverFactory = Callable[[str, str, int], Driver]

_DRIVERS: dict[str, DriverFactory] = {"asyncio": DataLink, "busy-poll": BusyPollLink}
#: the shipped drivers' names, for command-line choices
DRIVERS: tuple[str, ...] = tuple(_DRIVERS)


def register_driver(name: str, factory: DriverFactory, *, replace: bool = False) -> None:
    """Make ``driver=name`` (and ``--driver name`` where a program lists it) use ``factory``."""
    if not name or not isinstance(name, str):
        raise ConfigurationError(f"a driver name must be a non-empty string, got {name!r}")
    if name in _DRIVERS and _DRIVERS[name] is not factory and not replace:
        raise ConfigurationError(f"driver {name!r} is already registered (pass replace=True)")
    _DRIVERS[name] = factory


def available_drivers() -> list[str]:
    """Registered driver names, entry points of installed packages included."""
    names = set(_DRIVERS)
    names.update(ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def driver_factory(name: str) -> DriverFactory:
    """The factory registered as ``name``, looking at installed entry points last."""
    factory = _DRIVERS.get(name)
    if factory is not None:
        return factory
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                factory = ep.load()
            except Exception as exc:  # a broken plug-in: say which
                raise ConfigurationError(
                    f"driver {name!r} from entry point {ep.value!r} cannot be loaded: {exc}"
                ) from None
            _DRIVERS[name] = factory
            return factory
    raise ConfigurationError(
        f"unknown driver {name!r}; available: {', '.join(available_drivers())}"
    )


def make_driver(name: str, transport: str, host: str, port: int) -> Driver:
    """A new, unconnected driver ``name`` for ``transport`` ("udp" or "tcp") to host:port."""
    if transport not in ("udp", "tcp"):
        raise ConfigurationError(f"transport must be udp or tcp, got {transport!r}")
    return driver_factory(name)(transport, host, port)
