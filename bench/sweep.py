"""The payload sweep of the SPBS paper, section 4.1: the closed loop run for every (rx, tx) row of
Table 3 over UDP (and the TCP rows of Table 2), N trials of S seconds each, against an
emulator subprocess, with a raw ping-pong baseline of the same sizes measured in the same
run, row by row.

Output: a table in the paper's layout (total, rx, tx; mean sampling rate in Hz and mean
throughput in bytes/s) plus the spread across trials, round-trip p50 and p99, loss, the
paper's value and the ratio to it; optionally the same rows as JSON and CSV, and a PNG of
rate against payload with the paper's points.

With ``--profile netburner-2010`` the emulator paces its replies to the line fitted to the
paper's Tables 2 and 3 (``das_emulator.profiles``), so the sweep should reproduce the paper's
Linux UDP and TCP columns: this checks that the harness measures what the box does.

Like with like (docs/design.md, "Performance"): the host side (this process, and the
ping-pong's client) runs on one CPU and the box side (the emulator, and the ping-pong's echo
server) on another (``--cpus HOST,BOX``, default 0,1); each trial (a fresh emulator) is
followed by its baseline run, A B A B ..., and "/ raw" is the median of the trials' ratios,
with their spread (min..max).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import sys
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from bench.loop import run_wall
from bench.pingpong import measure as ping_measure
from bench.timing import (
    Placement,
    add_cpus_argument,
    comma_choices,
    host_placed,
    paired_ratios,
    pin,
    positive_float,
    positive_int,
)
from das_emulator.profiles import PROFILES, TABLE2_TCP_WINXP_HZ, TABLE3_UDP_LINUX_HZ
from host.drivers import DRIVERS
from host.testing import EmulatorProcess
from protocol.errors import ConfigurationError
from protocol.layouts import CONTROL_SIZES, SAMPLE_SIZES

#: the paper's rows per transport: (rx, tx) -> mean sampling rate (Hz)
PAPER_RATES: dict[str, dict[tuple[int, int], float]] = {
    "udp": TABLE3_UDP_LINUX_HZ,
    "tcp": TABLE2_TCP_WINXP_HZ,
}
JSON_KEYS = (
    "transport",
    "total",
    "rx",
    "tx",
    "rate_hz",
    "throughput_bps",
    "rate_std",
    "rtt_us",
    "paper_rate_hz",
    "baseline_rate_hz",
    "ratio_to_baseline",
)


class SweepError(ConfigurationError):
    """A bad --sizes, --transport, ... value; the message says what is wanted."""


def parse_sizes(text: str, transport: str) -> list[tuple[int, int]]:
    """``paper`` (the transport's rows of Tables 2-3) or ``RX:TX,RX:TX,...``."""
    if text == "paper":
        return list(PAPER_RATES[transport])
    rows = []
    for item in text.split(","):
        rx_text, sep, tx_text = item.strip().partition(":")
        try:
            rx, tx = int(rx_text), int(tx_text)
        except ValueError:
            raise SweepError(
                f"--sizes wants paper or RX:TX,... (e.g. 8:16,24:24), got {item!r}"
            ) from None
        if not sep or rx not in SAMPLE_SIZES or tx not in CONTROL_SIZES:
            raise SweepError(
                f"--sizes {item!r}: rx must be even in 8..64 and tx even in 16..64 bytes"
            )
        rows.append((rx, tx))
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--transport",
        type=comma_choices(*PAPER_RATES),
        default="udp,tcp",
        help="udp, tcp or udp,tcp (default)",
    )
    p.add_argument(
        "--sizes",
        default="paper",
        help="paper (Table 3 over UDP, Table 2 over TCP; default) or RX:TX,...",
    )
    p.add_argument(
        "--repeat",
        "--trials",
        dest="trials",
        type=positive_int,
        default=3,
        metavar="N",
        help="trials per row, each followed by its baseline run (the SPBS paper: 10 trials; "
        "default %(default)s)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=1.0,
        metavar="S",
        help="seconds per trial (the SPBS paper: 60; default %(default)g)",
    )
    p.add_argument(
        "--profile",
        default="none",
        choices=sorted(PROFILES),
        help="the emulator's timing profile (default none)",
    )
    p.add_argument(
        "--driver", default="asyncio", choices=DRIVERS, help="the host's driver (default asyncio)"
    )
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write rows as JSON")
    p.add_argument("--csv", type=Path, default=None, metavar="FILE", help="write rows as CSV")
    p.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE.png",
        help="draw rate against payload (needs the plot extra)",
    )
    p.add_argument("--no-baseline", action="store_true", help="skip the raw ping-pong")
    add_cpus_argument(p)


def _trial(transport: str, rx: int, tx: int, args) -> dict:
    """One trial against a fresh emulator on the box's CPU."""
    placement: Placement | None = args.cpus
    with EmulatorProcess(_emulator_args(args)) as emu:
        if placement is not None:
            pin(emu.proc.pid, placement.box)
        r = run_wall(emu, transport, args.driver, rx, tx, args.duration)
    return {"rate_hz": r.rate_hz, "rtt_us": r.rtt_us, "lost": r.lost}


def _emulator_args(args) -> list[str]:
    return ["--device", "spbs", "--operator", "wall-push", "--profile", args.profile, "--quiet"]


def sweep(args, console: Console) -> list[dict]:
    transports = [t.strip() for t in args.transport.split(",") if t.strip()]
    for t in transports:
        if t not in PAPER_RATES:
            raise SweepError(f"--transport {t!r}: choose udp, tcp or udp,tcp")
    if args.trials < 1 or not args.duration > 0:
        raise SweepError("--trials must be >= 1 and --duration > 0")
    plan = [(t, rx, tx) for t in transports for rx, tx in parse_sizes(args.sizes, t)]
    rows = []
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    placement: Placement | None = args.cpus
    busy = args.driver == "busy-poll"
    with host_placed(placement), Progress(*columns, console=console) as progress:
        task = progress.add_task("sweep", total=len(plan) * args.trials)
        for transport, rx, tx in plan:
            trials, baselines = [], []
            for k in range(args.trials):  # A B A B ...: each trial, then its baseline
                progress.update(task, description=f"{transport} {rx}/{tx} trial {k + 1}")
                trials.append(_trial(transport, rx, tx, args))
                if not args.no_baseline:
                    progress.update(task, description=f"{transport} {rx}/{tx} raw ping-pong")
                    baselines.append(
                        ping_measure(
                            transport, rx, tx, min(args.duration, 1.0), busy, placement
                        ).rate_hz
                    )
                progress.advance(task)
            rates = [t["rate_hz"] for t in trials]
            rate = statistics.fmean(rates)
            paper = PAPER_RATES[transport].get((rx, tx))
            pairs = paired_ratios(list(zip(rates, baselines, strict=True))) if baselines else {}
            rows.append(
                {
                    "transport": transport,
                    "total": rx + tx,
                    "rx": rx,
                    "tx": tx,
                    "rate_hz": rate,
                    "throughput_bps": rate * (rx + tx),
                    "rate_std": statistics.stdev(rates) if len(rates) > 1 else 0.0,
                    "rtt_us": {
                        "p50": statistics.fmean(t["rtt_us"]["p50"] for t in trials),
                        "p99": statistics.fmean(t["rtt_us"]["p99"] for t in trials),
                    },
                    "paper_rate_hz": paper,
                    "baseline_rate_hz": statistics.median(baselines) if baselines else None,
                    "ratio_to_baseline": pairs.get("ratio"),
                    "ratio_to_paper": rate / paper if paper else None,
                    "lost": sum(t["lost"] for t in trials),
                    "rates_hz": rates,
                    "baseline_rates_hz": baselines,
                    "ratio_min": pairs.get("ratio_min"),
                    "ratio_max": pairs.get("ratio_max"),
                    "cpus": None if placement is None else placement.as_dict(),
                }
            )
    return rows


def print_report(rows: list[dict], args, console: Console) -> None:
    where = "not pinned" if args.cpus is None else str(args.cpus)
    title = (f"payload sweep: {args.trials} trial(s) x {args.duration:g} s, each followed by "
             f"its raw ping-pong, profile {args.profile}, driver {args.driver}, "
             f"{where}")  # fmt: skip
    t = Table(title=title)
    cols = (
        "transport",
        "total",
        "rx",
        "tx",
        "rate Hz",
        "+/- Hz",
        "throughput B/s",
        "rtt p50 us",
        "rtt p99 us",
        "lost",
        "paper Hz",
        "/ paper",
        "raw Hz",
        "/ raw",
        "min..max",
    )
    for c in cols:
        t.add_column(c, justify="right")
    for r in rows:
        paper = r["paper_rate_hz"]
        t.add_row(
            r["transport"], str(r["total"]), str(r["rx"]), str(r["tx"]),
            f"{r['rate_hz']:.0f}", f"{r['rate_std']:.0f}", f"{r['throughput_bps']:.0f}",
            f"{r['rtt_us']['p50']:.0f}", f"{r['rtt_us']['p99']:.0f}", str(r["lost"]),
            f"{paper:.0f}" if paper else "-",
            f"{r['ratio_to_paper']:.3f}" if paper else "-",
            f"{r['baseline_rate_hz']:.0f}" if r["baseline_rate_hz"] else "-",
            f"{r['ratio_to_baseline']:.3f}" if r["ratio_to_baseline"] else "-",
            f"{r['ratio_min']:.3f}..{r['ratio_max']:.3f}" if r["ratio_to_baseline"] else "-",
        )  # fmt: skip
    console.print(t)
    profile = PROFILES[args.profile]
    for transport in ("udp", "tcp"):
        model = profile.model(transport)
        if model is not None:
            console.print(
                f"{args.profile} {transport}: period = a + b x bytes with "
                f"a = {model.a_s * 1e6:.1f} us, b = {model.b_s_per_byte * 1e6:.3f} us/byte"
            )


#: the keys after JSON_KEYS: the per-trial rates and the spread of the pairs' ratios
EXTRA_KEYS = ("ratio_to_paper", "lost", "ratio_min", "ratio_max", "rates_hz",
              "baseline_rates_hz", "cpus")  # fmt: skip


def _flat(row: dict) -> dict:
    """One row for JSON: the documented keys, then the extras."""
    return {k: row[k] for k in (*JSON_KEYS, *EXTRA_KEYS)}


CSV_COLUMNS = (*JSON_KEYS[:7], "rtt_p50_us", "rtt_p99_us", *JSON_KEYS[8:], "ratio_to_paper",
               "lost", "ratio_min", "ratio_max")  # fmt: skip


def write_outputs(rows: list[dict], args) -> None:
    if args.json is not None:
        args.json.write_text(json.dumps([_flat(r) for r in rows], indent=2))
    if args.csv is not None:
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
            w.writeheader()
            for r in rows:
                flat = _flat(r)
                rtt = flat.pop("rtt_us")
                for key in ("rates_hz", "baseline_rates_hz", "cpus"):  # not one CSV cell each
                    flat.pop(key)
                w.writerow(flat | {"rtt_p50_us": rtt["p50"], "rtt_p99_us": rtt["p99"]})
    if args.plot is not None:
        plot(rows, args.plot, args)


def plot(rows: list[dict], path: Path, args) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise SweepError("--plot needs matplotlib: pip install 'hapticnet[plot]'") from None
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for transport, colour in (("udp", "tab:blue"), ("tcp", "tab:orange")):
        mine = [r for r in rows if r["transport"] == transport]
        if not mine:
            continue
        ax.errorbar([r["total"] for r in mine], [r["rate_hz"] for r in mine],
                    yerr=[r["rate_std"] for r in mine], marker="o", color=colour,
                    label=f"{transport.upper()} measured ({args.profile})")  # fmt: skip
        paper = PAPER_RATES[transport]
        source = "Table 3, Linux" if transport == "udp" else "Table 2"
        ax.plot([rx + tx for rx, tx in paper], list(paper.values()), "x--", color=colour,
                label=f"{transport.upper()} the SPBS paper ({source})")  # fmt: skip
    ax.set_xlabel("payload per cycle (bytes, rx + tx)")
    ax.set_ylabel("closed-loop rate (Hz)")
    ax.set_title("sampling rate against payload")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def check_arguments(args: argparse.Namespace) -> None:
    """Everything about the request that can be refused before a single trial runs: the
    sizes, and the output files (their directories, the plot's matplotlib)."""
    for transport in args.transport.split(","):
        parse_sizes(args.sizes, transport)
    for option, path in (("--json", args.json), ("--csv", args.csv), ("--plot", args.plot)):
        if path is None:
            continue
        if path.is_dir():
            raise SweepError(f"{option} {path}: is a directory")
        if not path.parent.is_dir():
            raise SweepError(f"{option} {path}: no directory {path.parent}")
        if not os.access(path.parent, os.W_OK | os.X_OK):
            raise SweepError(f"{option} {path}: directory {path.parent} is not writable")
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise SweepError("--plot needs matplotlib: pip install 'hapticnet[plot]'") from None


def run(args: argparse.Namespace) -> int:
    # a report written to a file or a pipe keeps every column readable
    console = Console() if sys.stdout.isatty() else Console(width=170)
    try:
        check_arguments(args)
        rows = sweep(args, console)
        print_report(rows, args, console)
        write_outputs(rows, args)
    except SweepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
