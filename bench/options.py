"""The command-line options the benchmarks share, written once: their value types (a bad
value is refused while the arguments are parsed, as one line, before anything is measured)
and the options themselves (``--duration``, ``--repeat``, ``--transport``, ``--driver``,
``--cpus``, the packet sizes, ``--json``)."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable

from bench.placement import Placement, can_pin, default_placement
from runtime.options import TRANSPORTS, add_packet_size_arguments

# ---- value types ---------------------------------------------------------------------------


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def comma_choices(*choices: str) -> Callable[[str], str]:
    """A type for an option taking one or several of ``choices`` separated by commas; the
    value is given back normalised (``"udp, tcp"`` -> ``"udp,tcp"``)."""

    def parse(text: str) -> str:
        items = [item.strip() for item in text.split(",") if item.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"choose one or more of {', '.join(choices)}")
        for item in items:
            if item not in choices:
                raise argparse.ArgumentTypeError(
                    f"unknown value {item!r}; choose {' or '.join(choices)}, or several "
                    f"separated by commas ({','.join(choices)})"
                )
        return ",".join(items)

    parse.__name__ = "choices"
    return parse


def items(text: str) -> list[str]:
    """The items of a ``comma_choices`` value, in order."""
    return [item.strip() for item in text.split(",") if item.strip()]


def known_device(text: str) -> str:
    """A device name or parameter file that loads (``devices.load_device``)."""
    from devices import DeviceError, load_device

    try:
        load_device(text)
    except DeviceError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def cpu_placement(text: str) -> Placement | None:
    """``HOST,BOX`` (two CPU numbers this process may use), ``none`` (no pinning: the
    scheduler decides) or ``default`` (``default_placement``)."""
    text = text.strip().lower()
    if text == "none":
        return None
    if text == "default":
        return default_placement()
    parts = text.split(",")
    try:
        host, box = (int(part) for part in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected HOST,BOX (two CPU numbers, e.g. 0,1) or none, got {text!r}"
        ) from None
    if not can_pin():
        raise argparse.ArgumentTypeError("this platform cannot pin processes: use --cpus none")
    available = os.sched_getaffinity(0)
    for cpu in (host, box):
        if cpu not in available:
            listing = ",".join(str(c) for c in sorted(available))
            raise argparse.ArgumentTypeError(
                f"CPU {cpu} does not exist here (this process may use CPUs {listing}); "
                "give two of those, or none"
            )
    return Placement(host, box)


# ---- the options ---------------------------------------------------------------------------


def add_duration_argument(parser: argparse.ArgumentParser, default: float, what: str) -> None:
    """``--duration S``: ``what`` (e.g. "seconds per run"), a positive number; ``what`` says
    the default itself where it is not at the end."""
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=default,
        metavar="S",
        help=what if "%(default)" in what else f"{what} (default %(default)g)",
    )


def add_repeat_argument(
    parser: argparse.ArgumentParser,
    default: int,
    what: str,
    *aliases: str,
    dest: str | None = None,
    metavar: str | None = "N",
) -> None:
    """``--repeat N`` (and ``aliases``): ``what``, a whole number >= 1; ``what`` says the
    default itself where it is not at the end."""
    help_text = what if "%(default)" in what else f"{what} (default %(default)s)"
    parser.add_argument(
        "--repeat",
        *aliases,
        dest=dest or "repeat",
        type=positive_int,
        default=default,
        metavar=metavar,
        help=help_text,
    )


def add_transport_argument(parser: argparse.ArgumentParser, *, several: bool = False) -> None:
    """``--transport``: udp or tcp (default udp), or with ``several`` one or both, comma
    separated (default both)."""
    if several:
        parser.add_argument(
            "--transport",
            type=comma_choices(*TRANSPORTS),
            default=",".join(TRANSPORTS),
            help="udp, tcp or udp,tcp (default)",
        )
    else:
        parser.add_argument(
            "--transport", choices=TRANSPORTS, default="udp", help="udp (default) or tcp"
        )


def add_driver_argument(
    parser: argparse.ArgumentParser,
    *,
    several: bool = False,
    default: str = "asyncio",
    help: str | None = None,
) -> None:
    """``--driver``: one of the shipped drivers (``host.drivers.DRIVERS``), or with
    ``several`` one or more, comma separated."""
    # here, not at the top: the raw ping-pong's processes (bench.pingpong) import this module
    # for its value types, and stay plain Python processes without the host
    from host.drivers import DRIVERS

    if several:
        parser.add_argument(
            "--driver",
            type=comma_choices(*DRIVERS),
            default=default,
            help=help or f"{', '.join(DRIVERS[:-1])} or {DRIVERS[-1]} (default %(default)s)",
        )
    else:
        parser.add_argument(
            "--driver",
            choices=DRIVERS,
            default=default,
            help=help or "the host's driver (default %(default)s)",
        )


def add_cpus_argument(parser: argparse.ArgumentParser) -> None:
    """``--cpus HOST,BOX``: where the host side and the box side run (``bench.placement``)."""
    parser.add_argument(
        "--cpus",
        type=cpu_placement,
        default="default",
        metavar="HOST,BOX",
        help="the CPU of the host side (this process, the ping-pong's client) and of the box "
        "side (the emulator, the ping-pong's echo server); default 0,1 (two different "
        "cores); none: the scheduler decides",
    )


def add_packet_sizes(parser: argparse.ArgumentParser) -> None:
    """``--rx-bytes`` and ``--tx-bytes`` of a benchmark with a box and a host."""
    add_packet_size_arguments(
        parser, rx_help="sample size the box sends", tx_help="command size the host sends"
    )


def add_json_argument(parser: argparse.ArgumentParser, what: str = "rows") -> None:
    """``--json``: print ``what`` as JSON instead of the report."""
    parser.add_argument("--json", action="store_true", help=f"print the {what} as JSON")
