"""Drivers: what moves the lock-step core's bytes over a socket. Both shipped drivers run the
same pure ``LockStepCore`` (``host.link``) and implement one ``Driver`` protocol:

- ``asyncio`` (``host.transport.DataLink``): the event loop sleeps between packets;
- ``busy-poll`` (``host.busypoll.BusyPollLink``): a thread spins on a non-blocking socket
  (lower latency, one core at 100 %).

A driver is registered as a ``DriverSpec``: its factory ``factory(transport, host, port,
**options) -> Driver``, whether it spins (then it is refused real-time priority), and
optionally the command-line options of its own (the ``add_args`` shape of moteus's
transports): ``add_arguments(parser)`` adds them to ``python -m host run`` and ``demo``, and
``options_from_args(args)`` turns the parsed arguments into the factory's ``options``. A
program registers one with ``register_driver(name, factory, ...)``; another installed package
adds one under the entry-point group ``hapticnet.drivers`` (name -> a ``DriverSpec``, or a
bare factory).
"""

from __future__ import annotations

import argparse
import asyncio
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from host.busypoll import BusyPollLink
from host.link import LockStepCore
from host.transport import DataLink
from protocol.errors import ConfigurationError
from runtime.options import check_transport
from runtime.plugins import Registry

ENTRY_POINT_GROUP = "hapticnet.drivers"


@runtime_checkable
class Driver(Protocol):
    """A connected data socket that runs a ``LockStepCore``."""

    kind: str  # "udp" or "tcp"
    # it keeps its CPU busy between packets: it is refused real-time priority
    # (``HapticDevice.run(realtime_priority=...)``); its ``DriverSpec.spins`` says the same
    # before it is built (``--realtime`` on the command line)
    spins: bool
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


#: ``factory(transport, host, port, **options)``: a new, unconnected driver
DriverFactory = Callable[..., Driver]


class ArgumentAdder(Protocol):
    """Where a driver adds its options: an ``argparse`` parser or argument group."""

    def add_argument(self, *name_or_flags: str, **kwargs: Any) -> argparse.Action: ...


@dataclass(frozen=True, slots=True)
class DriverSpec:
    """A registered driver: how to build it, and what the rest of the framework must know
    of it before it is built.

    ``spins``: the driver keeps its CPU busy between packets, so it is refused real-time
    priority (``HapticDevice.run(realtime_priority=...)``, ``--realtime``).
    ``add_arguments(parser)``: adds the driver's own command-line options (name them
    ``--DRIVER-...``, so that two drivers' options never clash); ``options_from_args(args)``:
    the keyword ``options`` of its factory from the parsed arguments.
    """

    factory: DriverFactory
    spins: bool = False
    add_arguments: Callable[[ArgumentAdder], None] | None = None
    options_from_args: Callable[[argparse.Namespace], Mapping[str, Any]] | None = None


def _driver_problem(obj: object) -> str | None:
    if isinstance(obj, DriverSpec):
        obj = obj.factory
    return None if callable(obj) else f"{obj!r} is not a driver factory (not callable)"


#: the registry's objects: a ``DriverSpec``, or (from an entry point) a bare factory
DriverEntry = DriverSpec | DriverFactory

#: every driver: shipped, registered, and those of the ``hapticnet.drivers`` entry points
REGISTRY: Registry[DriverEntry] = Registry(
    "driver",
    builtins={
        "asyncio": DriverSpec(DataLink, spins=DataLink.spins),
        "busy-poll": DriverSpec(BusyPollLink, spins=BusyPollLink.spins),
    },
    group=ENTRY_POINT_GROUP,
    check=_driver_problem,
    unknown="unknown driver {name!r}; available: {known}",
    taken="driver {name!r} is already registered (pass replace=True)",
)
#: the shipped drivers' names, for command-line choices
DRIVERS: tuple[str, ...] = ("asyncio", "busy-poll")
DEFAULT_DRIVER = "asyncio"


def register_driver(
    name: str,
    factory: DriverFactory | DriverSpec,
    *,
    replace: bool = False,
    spins: bool = False,
    add_arguments: Callable[[ArgumentAdder], None] | None = None,
    options_from_args: Callable[[argparse.Namespace], Mapping[str, Any]] | None = None,
) -> None:
    """Make ``driver=name`` (and ``--driver name`` on the command line) use ``factory``, a
    ``DriverSpec`` or a factory with the ``DriverSpec`` fields given as keywords. A taken
    name needs ``replace``; the same driver again is a no-op."""
    spec = (
        factory
        if isinstance(factory, DriverSpec)
        else DriverSpec(factory, spins, add_arguments, options_from_args)
    )
    REGISTRY.register(name, spec, replace=replace)


def available_drivers() -> list[str]:
    """Registered driver names, entry points of installed packages included."""
    return sorted(REGISTRY.names())


def driver_spec(name: str) -> DriverSpec:
    """The ``DriverSpec`` registered as ``name``, looking at installed entry points last."""
    entry = REGISTRY.get(name)
    return entry if isinstance(entry, DriverSpec) else DriverSpec(entry)


def driver_factory(name: str) -> DriverFactory:
    """The factory registered as ``name``, looking at installed entry points last."""
    return driver_spec(name).factory


def make_driver(
    name: str, transport: str, host: str, port: int, options: Mapping[str, Any] | None = None
) -> Driver:
    """A new, unconnected driver ``name`` for ``transport`` ("udp" or "tcp") to host:port,
    its factory given ``options`` (``driver_options``) as keywords; ConfigurationError if
    what the factory built is not a ``Driver``."""
    check_transport(transport)
    driver = driver_spec(name).factory(transport, host, port, **(options or {}))
    if not isinstance(driver, Driver):
        raise ConfigurationError(
            f"driver {name!r}: what its factory built ({type(driver).__name__}) is not a "
            "host.Driver (kind, spins, local_port, connect, run, exchange, send_final, close)"
        )
    return driver


# ---- the command line -----------------------------------------------------------------------


def add_driver_arguments(
    parser: argparse.ArgumentParser, *, default: str = DEFAULT_DRIVER, help: str | None = None
) -> None:
    """``--driver NAME`` (every available driver) and each driver's own options, in an
    argument group of its own. A driver that cannot be loaded adds none: choosing it says
    why."""
    parser.add_argument(
        "--driver",
        choices=available_drivers(),
        default=default,
        help=help or "the host's driver (default %(default)s)",
    )
    for name in available_drivers():
        try:
            spec = driver_spec(name)
        except ConfigurationError:
            continue
        if spec.add_arguments is not None:
            spec.add_arguments(parser.add_argument_group(f"the {name} driver"))


def driver_options(args: argparse.Namespace, name: str | None = None) -> dict[str, Any]:
    """The factory options of driver ``name`` (default ``args.driver``) from the parsed
    arguments: what its ``options_from_args`` makes of them, none without one."""
    spec = driver_spec(args.driver if name is None else name)
    return {} if spec.options_from_args is None else dict(spec.options_from_args(args))
