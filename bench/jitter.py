"""Period jitter of the fixed-rate servo: this process runs the host (SPBS, the wall scene) at
``--rate`` Hz against an emulator subprocess (the wall-push operator) for ``--duration`` s per
variant, and the variants run one after the other in the same run, so that what the
dashboard costs the loop shows beside the loop without it:

- ``plain``: no dashboard (``python -m host run --json``);
- ``dashboard``: the live dashboard at its default refresh rate, drawn to a null console
  (every frame is built and rendered to ANSI text as for a terminal; the bytes go to
  /dev/null);
- ``dashboard-25hz``: the same at 25 frames a second.

Per variant: the period error (|command period - 1 / rate|, us) at p99.9 and its maximum,
the command periods longer than ``--over-ms`` (2 ms; count, and per minute), overruns,
resends and cycles. The periods come from the run's own recording (its ``period_error_us``
column). Figures drift between runs on a shared machine: compare the variants of one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
from rich.table import Table

import host
from bench.timing import comma_choices, positive_float, report_console
from host.dashboard import DEFAULT_REFRESH_HZ
from host.pacing import check_rate
from host.testing import EmulatorProcess
from protocol.errors import HapticError
from runtime.aio import run as run_async
from runtime.recording import read_recording

#: variant -> dashboard frames a second (None: no dashboard)
VARIANTS: dict[str, float | None] = {
    "plain": None,
    "dashboard": DEFAULT_REFRESH_HZ,
    "dashboard-25hz": 25.0,
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=60.0,
        metavar="S",
        help="seconds per variant (default %(default)g)",
    )
    parser.add_argument(
        "--rate",
        type=positive_float,
        default=1000.0,
        metavar="HZ",
        help="the servo rate (default %(default)g)",
    )
    parser.add_argument(
        "--driver",
        type=comma_choices("asyncio", "busy-poll"),
        default="asyncio",
        help="asyncio (default), busy-poll, or asyncio,busy-poll",
    )
    parser.add_argument(
        "--variants",
        type=comma_choices(*VARIANTS),
        default="plain,dashboard",
        help=f"which of {', '.join(VARIANTS)} to run (default %(default)s)",
    )
    parser.add_argument(
        "--over-ms",
        type=positive_float,
        default=2.0,
        metavar="MS",
        help="count the command periods longer than this (default %(default)g ms)",
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def run_variant(
    variant: str, driver: str, rate_hz: float, duration_s: float, over_ms: float
) -> dict:
    """One run of SPBS against the wall at ``rate_hz``, with the variant's dashboard."""
    refresh_hz = VARIANTS[variant]
    args = ["--device", "spbs", "--operator", "wall-push", "--quiet"]
    with EmulatorProcess(args) as emu, tempfile.TemporaryDirectory() as tmp:
        record = Path(tmp) / "jitter.npz"

        async def go() -> host.RunResult:
            async with host.connect(
                emu.das, mgmt_port=emu.mgmt_port, device="spbs", driver=driver,
                connect_timeout_s=2.0,
            ) as dev:  # fmt: skip
                run = dev.run(
                    "wall",
                    duration_s=duration_s,
                    rate_hz=rate_hz,
                    record=record,
                    stability="warn",
                    handle_signals=False,
                )
                if refresh_hz is None:
                    return await run
                from rich.console import Console

                from host.dashboard import Dashboard

                with open(os.devnull, "w") as null:
                    console = Console(
                        file=null, force_terminal=True, width=100, color_system="truecolor"
                    )
                    with Dashboard(dev.snapshot, refresh_hz=refresh_hz, console=console):
                        return await run

        result = run_async(go())
        if not result.ok:
            raise HapticError(f"jitter run ({variant}, {driver}) failed: {result.error}")
        _, columns = read_recording(record) if record.exists() else ({}, {})
    errors_us = np.asarray(columns.get("period_error_us", np.empty(0)), dtype=np.float64)
    errors_us = errors_us[np.isfinite(errors_us)]
    periods_ms = 1e3 / rate_hz + errors_us * 1e-3
    over = int(np.count_nonzero(periods_ms > over_ms))
    minutes = result.elapsed_s / 60.0
    return {
        "variant": variant,
        "driver": driver,
        "dashboard_hz": refresh_hz,
        "rate_set_hz": rate_hz,
        "rate_hz": result.rate_hz,
        "cycles": result.cycles,
        "elapsed_s": result.elapsed_s,
        "period_error_p999_us": result.period_error_us.get("p999"),
        "period_error_max_us": result.period_error_us.get("max"),
        "over_ms": over_ms,
        "periods_over": over,
        "periods_over_per_min": over / minutes if minutes > 0 else math.nan,
        "overruns": result.overruns,
        "resends": result.resends,
        "lost": result.lost,
        "late": result.late,
    }


def measure(
    variants: list[str], drivers: list[str], rate_hz: float, duration_s: float, over_ms: float
) -> list[dict]:
    return [
        run_variant(variant, driver, rate_hz, duration_s, over_ms)
        for driver in drivers
        for variant in variants
    ]


def _fmt(x, spec: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def run(args: argparse.Namespace) -> int:
    check_rate(args.rate, "--rate")  # before anything is started
    variants = [v for v in args.variants.split(",") if v]
    drivers = [d for d in args.driver.split(",") if d]
    rows = measure(variants, drivers, args.rate, args.duration, args.over_ms)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    t = Table(
        title=f"fixed-rate servo jitter (SPBS, wall, {args.rate:g} Hz, {args.duration:g} s "
        "per variant, same run)"
    )
    for col in ("driver", "variant", "rate Hz", "err p99.9 us", "err max us",
                f"> {args.over_ms:g} ms", "per min", "overruns", "resends"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(
            r["driver"],
            r["variant"],
            _fmt(r["rate_hz"], ".1f"),
            _fmt(r["period_error_p999_us"], ".1f"),
            _fmt(r["period_error_max_us"], ".1f"),
            str(r["periods_over"]),
            _fmt(r["periods_over_per_min"], ".1f"),
            str(r["overruns"]),
            str(r["resends"]),
        )
    report_console().print(t)
    return 0
