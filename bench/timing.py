"""Shared timing helpers, so that every benchmark measures and reports the same way: best-of-N
per-call cost, the report's console and the progress bar, medians of paired runs. The
command-line options are in ``bench.options``, where the processes run in
``bench.placement``."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TypedDict

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress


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


def report_console() -> Console:
    """A rich console that keeps every column readable when the report goes to a file."""
    import sys

    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=170)


def progress_bar(console: Console, **options: Any) -> Progress:
    """A rich progress bar of one task (what runs now, done/total, elapsed and remaining
    time) on ``console``; ``options`` for ``rich.progress.Progress``."""
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    return Progress(*columns, console=console, **options)


# ---- medians of paired runs ----------------------------------------------------------------


class PairedRatios(TypedDict):
    """What ``paired_ratios`` returns."""

    ratio: float
    ratio_min: float
    ratio_max: float
    ratios: list[float]


def paired_ratios(pairs: Sequence[tuple[float, float]]) -> PairedRatios:
    """Framework/baseline pairs measured alternately (A B A B ...): the ratio of each pair,
    their median and their spread (min..max)."""
    ratios = [a / b if b else 0.0 for a, b in pairs]
    return {
        "ratio": statistics.median(ratios),
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "ratios": ratios,
    }
