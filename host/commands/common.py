"""Options shared by the host commands that talk to a box."""

from __future__ import annotations

import argparse
import math

from host.cli import CliError
from host.device import check_port
from host.device import parse_das as _parse_das
from protocol.errors import ConfigurationError
from runtime.secrets import read_secret_file

DEFAULT_DAS = "127.0.0.1:5005"


def parse_das(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port), with a message a person can act on."""
    return _parse_das(text, "--das")


def mgmt_port(args: argparse.Namespace) -> int | None:
    """``--mgmt-port``, range-checked like ``--das``."""
    if args.mgmt_port is None:
        return None
    try:
        return check_port(args.mgmt_port, "--mgmt-port")
    except ConfigurationError as exc:
        raise CliError(str(exc)) from None


def timeout_s(args: argparse.Namespace) -> float:
    """``--timeout``, a positive finite number of seconds."""
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError(f"--timeout must be a positive number of seconds, got {args.timeout:g}")
    return args.timeout


def secret_from_args(args: argparse.Namespace) -> bytes | None:
    """The secret of ``--secret-file``, or None without it."""
    path = getattr(args, "secret_file", None)
    return None if path is None else read_secret_file(path)


def add_secret_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--secret-file",
        default=None,
        metavar="FILE",
        help="the box's shared secret (the file's bytes, surrounding whitespace stripped; "
        "not readable by other users): needed to claim a box started with --secret-file",
    )


def add_das_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--das",
        default=DEFAULT_DAS,
        metavar="HOST:PORT",
        help="the box's data port (default %(default)s); a real box or python -m das_emulator",
    )
    parser.add_argument(
        "--mgmt-port",
        type=int,
        default=None,
        metavar="PORT",
        help="the box's management port (default: the data port + 1)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="seconds to wait for the box to answer when connecting (default %(default)g)",
    )
    add_secret_argument(parser)
