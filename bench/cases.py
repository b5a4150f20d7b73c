"""The rows of the closed-loop benchmarks (``bench loop``, and its live-view rows,
``bench.page``): which device and scene the host runs, the emulated physics the box runs,
and the fresh emulator subprocess each row runs against, on the box's CPU."""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterable, Iterator
from typing import Any, NamedTuple

import host
from bench.placement import Placement, pin
from host.testing import EmulatorProcess

#: the scene of the null row: a list of no effects, free space (``host.as_scene``)
NULL_SCENE: list[object] = []


class Case(NamedTuple):
    """What a row runs: the device the host and the emulator run, the scene, what the report
    calls it, and the emulator's physics (its command-line options)."""

    model: str
    scene: object
    label: str
    physics: tuple[str, ...]


#: device -> its ``Case``: SPBS with its multibody plant and the operator's hand pushing into
#: the wall; the null device with the simple plant and no hand, since its row is the
#: framework's own cost, and the emulated physics is the box's work, not the framework's
#: (MuJoCo and the hand took the box's CPU to 0.96 at 10 kHz, and the loop from 12.9 to
#: 7.9-9.8 kHz, when the null row ran them)
CASES = {
    "spbs": Case("spbs", "wall", "wall", ("--operator", "wall-push")),
    "null": Case("null", NULL_SCENE, "null scene", ("--plant", "simple", "--operator", "idle")),
}


def rows(
    devices: Iterable[str], transports: Iterable[str], drivers: Iterable[str]
) -> Iterator[tuple[str, str, str]]:
    """Every (device, transport, driver) row, in the report's order."""
    return itertools.product(devices, transports, drivers)


def emulator_args(device: str, transport: str, driver: str) -> list[str]:
    """The emulator's command line for a row of ``device`` (a key of ``CASES``)."""
    case = CASES[device]
    args = ["--device", case.model, *case.physics, "--quiet"]
    if driver == "busy-poll" and transport == "udp":
        # both ends spin, like the raw busy-poll ping-pong (the emulator spins on UDP only:
        # a spinning thread would starve its event loop, which serves TCP)
        args.append("--busy-poll")
    return args


@contextlib.contextmanager
def box(
    device: str, transport: str, driver: str, placement: Placement | None
) -> Iterator[EmulatorProcess]:
    """A fresh emulator subprocess for a row, on the box's CPU (``placement.box``)."""
    with EmulatorProcess(emulator_args(device, transport, driver)) as emu:
        if placement is not None:
            assert emu.proc is not None  # the with block started it
            pin(emu.proc.pid, placement.box)
        yield emu


def connect(
    emu: EmulatorProcess | None,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    *,
    device: str,
    das: str | None = None,
    **options: Any,
) -> host.HapticDevice:
    """The host of a row (not opened yet), through the public API: against the emulator
    ``emu``, or (``emu`` None) against the box without a management channel at ``das``
    (``raw=True``); ``options`` for ``host.connect``."""
    if emu is not None:
        where: dict[str, Any] = {"das": emu.das, "mgmt_port": emu.mgmt_port}
    else:
        where = {"das": das, "raw": True, "check_device": False}
    return host.connect(
        **where,
        device=device,
        transport=transport,
        driver=driver,
        rx_bytes=rx,
        tx_bytes=tx,
        connect_timeout_s=2.0,
        **options,
    )
