"""The whole closed loop: this process runs the host (SPBS, the wall scene) against an
emulator subprocess (the wall-push operator), beside a raw ping-pong of the same packet
sizes between two plain Python processes, measured in the same run, transport by transport.

Two drivers: the asyncio host beside a blocking-socket ping-pong (goal: at least 0.8 of its
rate), and the busy-poll host (against the emulator's ``--busy-poll`` UDP path; its TCP stays
on the event loop) beside a ping-pong whose two ends both spin (goal: at least 0.5).
"""

from __future__ import annotations

import argparse
import json

from rich.table import Table

import host
from bench.pingpong import measure as ping_measure
from bench.timing import comma_choices, positive_float, report_console
from host.testing import EmulatorProcess
from runtime.aio import run as run_async
from runtime.options import add_packet_size_arguments

GOALS = {"asyncio": 0.8, "busy-poll": 0.5}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=3.0,
        metavar="S",
        help="seconds per measurement (default %(default)g)",
    )
    parser.add_argument(
        "--transport",
        type=comma_choices("udp", "tcp"),
        default="udp,tcp",
        help="udp, tcp or udp,tcp (default)",
    )
    parser.add_argument(
        "--driver",
        type=comma_choices(*GOALS),
        default="asyncio,busy-poll",
        help="asyncio, busy-poll or asyncio,busy-poll (default)",
    )
    add_packet_size_arguments(
        parser, rx_help="sample size the box sends", tx_help="command size the host sends"
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def closed_loop(transport: str, driver: str, rx: int, tx: int, duration_s: float):
    args = ["--device", "spbs", "--operator", "wall-push", "--quiet"]
    if driver == "busy-poll" and transport == "udp":
        # both ends spin, like the raw busy-poll ping-pong (the emulator spins on UDP only:
        # a spinning thread would starve its event loop, which serves TCP)
        args.append("--busy-poll")
    with EmulatorProcess(args) as emu:
        return run_wall(emu, transport, driver, rx, tx, duration_s)


def run_wall(
    emu: EmulatorProcess, transport: str, driver: str, rx: int, tx: int, duration_s: float
) -> host.RunResult:
    """One closed-loop run of SPBS against the wall, through the public API."""

    async def go() -> host.RunResult:
        async with host.connect(
            emu.das,
            mgmt_port=emu.mgmt_port,
            device="spbs",
            transport=transport,
            driver=driver,
            rx_bytes=rx,
            tx_bytes=tx,
            connect_timeout_s=2.0,
        ) as dev:
            return await dev.run("wall", duration_s=duration_s, stability="warn")

    return run_async(go())


def measure(transports, drivers, rx: int, tx: int, duration_s: float) -> list[dict]:
    rows = []
    for transport in transports:
        for driver in drivers:
            busy = driver == "busy-poll"
            raw_before = ping_measure(transport, rx, tx, duration_s / 2, busy_poll=busy)
            result = closed_loop(transport, driver, rx, tx, duration_s)
            raw_after = ping_measure(transport, rx, tx, duration_s / 2, busy_poll=busy)
            raw = (raw_before.rate_hz + raw_after.rate_hz) / 2  # brackets the drift
            rows.append(
                {
                    "transport": transport,
                    "driver": driver,
                    "rx": rx,
                    "tx": tx,
                    "loop_rate_hz": result.rate_hz,
                    "loop_rtt_p50_us": result.rtt_us["p50"],
                    "loop_rtt_p99_us": result.rtt_us["p99"],
                    "raw_rate_hz": raw,
                    "ratio": result.rate_hz / raw if raw else 0.0,
                    "goal": GOALS[driver],
                    "lost": result.lost,
                    "max_force_n": result.max_force_n,
                }
            )
    return rows


def run(args: argparse.Namespace) -> int:
    transports = [t.strip() for t in args.transport.split(",") if t.strip()]
    drivers = [d.strip() for d in args.driver.split(",") if d.strip()]
    rows = measure(transports, drivers, args.rx_bytes, args.tx_bytes, args.duration)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    t = Table(title=f"closed loop (SPBS, wall, {args.rx_bytes}/{args.tx_bytes} B) beside a raw "
              "ping-pong, same run")  # fmt: skip
    for col in ("transport", "driver", "loop Hz", "rtt p50 us", "rtt p99 us", "raw Hz",
                "ratio", "goal"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        ok = r["ratio"] >= r["goal"]
        t.add_row(
            r["transport"],
            r["driver"],
            f"{r['loop_rate_hz']:.0f}",
            f"{r['loop_rtt_p50_us']:.0f}",
            f"{r['loop_rtt_p99_us']:.0f}",
            f"{r['raw_rate_hz']:.0f}",
            f"[{'green' if ok else 'red'}]{r['ratio']:.2f}[/]",
            f">= {r['goal']}",
        )
    report_console().print(t)
    return 0
