"""Shared timing helper: best-of-N per-call cost, so every benchmark measures the same way;
the command-line value types the benchmarks share; where the processes of a benchmark that
crosses processes run (``--cpus``); medians of paired runs."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from protocol.errors import ConfigurationError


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


# ---- where the processes run -------------------------------------------------------------
# Where the scheduler puts the host and the box changes a baseline several-fold between runs
# (docs/design.md, "Performance"): the benchmarks that cross processes pin them.


@dataclass(frozen=True, slots=True)
class Placement:
    """The CPU of the host side (this process: the host, or the raw ping-pong's client) and
    the CPU of the box side (the emulator subprocess, or the ping-pong's echo server)."""

    host: int
    box: int

    def as_dict(self) -> dict[str, int]:
        return {"host": self.host, "box": self.box}

    def __str__(self) -> str:
        return f"host on CPU {self.host}, box on CPU {self.box}"


def can_pin() -> bool:
    """Whether this platform can pin a process to a CPU (Linux can)."""
    return hasattr(os, "sched_setaffinity") and hasattr(os, "sched_getaffinity")


def default_placement() -> Placement | None:
    """Host on CPU 0 and box on CPU 1, on two different cores; where this process may not
    use both, the first two CPUs it may use (one CPU: both on it); None where nothing can be
    pinned."""
    if not can_pin():
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if 0 in cpus and 1 in cpus:
        return Placement(0, 1)
    return Placement(cpus[0], cpus[1] if len(cpus) > 1 else cpus[0])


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


def add_cpus_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cpus",
        type=cpu_placement,
        default="default",
        metavar="HOST,BOX",
        help="the CPU of the host side (this process, the ping-pong's client) and of the box "
        "side (the emulator, the ping-pong's echo server); default 0,1 (two different "
        "cores); none: the scheduler decides",
    )


def _thread_ids(pid: int) -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:  # no /proc: the process' main thread only
        return [pid]


def pin(pid: int, cpu: int) -> None:
    """Every thread of process ``pid`` onto ``cpu`` (threads it starts later inherit it from
    their parent thread). ``ConfigurationError`` if the CPU cannot be used."""
    for tid in _thread_ids(pid):
        try:
            os.sched_setaffinity(tid, {cpu})
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
        except OSError as exc:
            raise ConfigurationError(
                f"--cpus: cannot run process {pid} on CPU {cpu}: {exc.strerror or exc}"
            ) from None


@contextlib.contextmanager
def host_placed(placement: Placement | None) -> Iterator[None]:
    """Inside the block every thread of this process runs on ``placement.host`` (None:
    nothing changes); the threads' CPUs are given back at the end."""
    if placement is None:
        yield
        return
    pid = os.getpid()
    before = {}
    for tid in _thread_ids(pid):
        with contextlib.suppress(OSError):
            before[tid] = os.sched_getaffinity(tid)
    pin(pid, placement.host)
    try:
        yield
    finally:
        everywhere = before.get(pid, os.sched_getaffinity(0))
        for tid in _thread_ids(pid):
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, before.get(tid, everywhere))


# ---- medians of paired runs ----------------------------------------------------------------


def paired_ratios(pairs: Sequence[tuple[float, float]]) -> dict[str, float | list[float]]:
    """Framework/baseline pairs measured alternately (A B A B ...): the ratio of each pair,
    their median and their spread (min..max)."""
    ratios = [a / b if b else 0.0 for a, b in pairs]
    return {
        "ratio": statistics.median(ratios),
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "ratios": ratios,
    }
