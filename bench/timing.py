"""Shared timing helper: best-of-N per-call cost, so every benchmark measures the same way;
and the command-line value types the benchmarks share."""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable


def per_call_ns(fn: Callable[[], object], *, number: int = 20000, repeat: int = 7) -> float:
    """Minimum over ``repeat`` runs of the mean cost of one ``fn()`` call, in nanoseconds.

    The minimum is the least disturbed estimate on a shared, noisy machine; compare figures
    only within one run.
    """
    best = float("inf")
    clock = time.perf_counter_ns
    for _ in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        best = min(best, (clock() - t0) / number)
    return best


def calibrate_number(fn: Callable[[], object], target_s: float = 0.05) -> int:
    """A loop count that makes one timing run last about ``target_s`` seconds."""
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= target_s / 10 or n >= 10_000_000:
            return max(1, int(n * target_s / max(dt, 1e-9)))
        n *= 10


def report_console():
    """A rich console that keeps every column readable when the report goes to a file."""
    import sys

    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=170)


# ---- command-line values shared by the benchmarks ----------------------------------------
# Types for argparse: a bad value is refused while the arguments are parsed, as one line,
# before anything is measured.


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


def comma_choices(*choices: str):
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


def known_device(text: str) -> str:
    """A device name or parameter file that loads (``devices.load_device``)."""
    from devices import DeviceError, load_device

    try:
        load_device(text)
    except DeviceError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text
