"""Command-line options shared by every program that speaks the real-time protocol (the
emulator, the host), so that the packet sizes, their defaults and their checks are written
once."""

from __future__ import annotations

import argparse

from protocol.layouts import CONTROL_BASE_SIZE, CONTROL_SIZES, SAMPLE_BASE_SIZE, SAMPLE_SIZES


def add_packet_size_arguments(parser: argparse.ArgumentParser, *, rx_help: str, tx_help: str):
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
