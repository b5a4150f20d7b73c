"""Command-line options shared by every program that speaks the real-time protocol (the
emulator, the host), so that the packet sizes, their defaults and their checks are written
once."""

from __future__ import annotations

import argparse
from typing import Any, Literal, NoReturn, cast

from protocol.errors import ConfigurationError
from protocol.layouts import CONTROL_BASE_SIZE, CONTROL_SIZES, SAMPLE_BASE_SIZE, SAMPLE_SIZES

#: the data port's transports: datagrams, or a stream of fixed-size frames
Transport = Literal["udp", "tcp"]
TRANSPORTS: tuple[Transport, ...] = ("udp", "tcp")
MAX_PORT = 65535


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr, ``error: PROG: MESSAGE (see
    PROG --help)``, exit status 2, instead of argparse's usage block; its subparsers are of this
    class too (argparse makes them of the parent's class)."""

    def error(self, message: str) -> NoReturn:
        message = " ".join(message.splitlines())
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def check_transport(value: Any, what: str = "transport") -> Transport:
    """``value`` if it is "udp" or "tcp"; a ConfigurationError naming ``what`` otherwise."""
    if value not in TRANSPORTS:
        raise ConfigurationError(f"{what} must be udp or tcp, got {value!r}")
    return cast(Transport, value)


def check_port(number: Any, what: str, *, allow_zero: bool = False) -> int:
    """A port number (1..65535; 0 too with ``allow_zero``: any free one, for a server), or a
    ConfigurationError naming ``what``."""
    low = 0 if allow_zero else 1
    if isinstance(number, bool) or not isinstance(number, int) or not low <= number <= MAX_PORT:
        tail = "; 0 picks a free one" if allow_zero else ""
        raise ConfigurationError(
            f"{what} {number!r} is not a port number ({low}..{MAX_PORT}{tail})"
        )
    return number


def add_packet_size_arguments(
    parser: argparse.ArgumentParser, *, rx_help: str, tx_help: str
) -> None:
    """``--rx-bytes`` (the sample size) and ``--tx-bytes`` (the command size), defaulting to
    the SPBS paper's base packets and limited to the sizes ``protocol.layouts`` defines."""
    parser.add_argument(
        "--rx-bytes",
        type=int,
        default=SAMPLE_BASE_SIZE,
        choices=SAMPLE_SIZES,
        metavar="N",
        help=f"{rx_help} (even, {SAMPLE_SIZES[0]}..{SAMPLE_SIZES[-1]}; default {SAMPLE_BASE_SIZE})",
    )
    parser.add_argument(
        "--tx-bytes",
        type=int,
        default=CONTROL_BASE_SIZE,
        choices=CONTROL_SIZES,
        metavar="N",
        help=f"{tx_help} (even, {CONTROL_SIZES[0]}..{CONTROL_SIZES[-1]}; default "
        f"{CONTROL_BASE_SIZE})",
    )


def realtime_priority_arg(text: str) -> int:
    """argparse type of ``--realtime``: a SCHED_FIFO priority, 1..99."""
    from runtime.realtime import RealtimeError, check_realtime_priority

    try:
        priority = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a priority is a whole number, got {text!r}") from None
    try:
        return check_realtime_priority(priority, "--realtime")
    except RealtimeError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_realtime_argument(parser: argparse.ArgumentParser, *, what: str) -> None:
    """``--realtime [PRIORITY]``: ``what`` at Linux's SCHED_FIFO (``runtime.realtime``)."""
    from runtime.realtime import DEFAULT_REALTIME_PRIORITY

    parser.add_argument(
        "--realtime",
        nargs="?",
        type=realtime_priority_arg,
        const=DEFAULT_REALTIME_PRIORITY,
        default=None,
        metavar="PRIORITY",
        help=f"run {what} at real-time priority (SCHED_FIFO, 1-99, default "
        f"{DEFAULT_REALTIME_PRIORITY}), so that no normal thread, the kernel's included, takes "
        "its CPU for milliseconds; needs root, CAP_SYS_NICE or an rtprio limit (ulimit -r); "
        "not with --busy-poll/--driver busy-poll, which spin (default: the normal policy)",
    )
