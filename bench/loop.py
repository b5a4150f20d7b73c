"""The whole closed loop: this process runs the host against an emulator subprocess (the
wall-push operator), beside a raw ping-pong of the same packet sizes between two plain
Python processes, measured in the same run, row by row.

Two drivers: the asyncio host beside a blocking-socket ping-pong (goal: at least 0.8 of its
rate), and the busy-poll host (against the emulator's ``--busy-poll`` UDP path; its TCP stays
on the event loop) beside a ping-pong whose two ends both spin (goal: at least 0.5).

Two devices: SPBS with the wall scene, and the null device (identity kinematics,
``devices/null.py``) with the null scene (no effect: free space), whose row is the
framework's own cost apart from the kinematics and the rendering: the goals are for it.

Like with like (docs/design.md, "Performance"): the host side (this process, and the
ping-pong's client) runs on one CPU and the box side (the emulator, and the ping-pong's echo
server) on another, ``--cpus HOST,BOX`` (default 0,1); each row runs the framework (A) and
its baseline (B) alternately, A B A B ..., ``--repeat`` times, each run ``--duration``
seconds, and reports the median of the pairs' ratios with their spread (min..max over the
pairs).
"""

from __future__ import annotations

import argparse
import json
import statistics

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

import host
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
    report_console,
)
from host.testing import EmulatorProcess
from protocol.errors import HapticError
from runtime.aio import run as run_async
from runtime.options import add_packet_size_arguments

GOALS = {"asyncio": 0.8, "busy-poll": 0.5}
#: the scene of the null row: a list of no effects, free space (``host.as_scene``)
NULL_SCENE: list = []
#: device -> (the device the host and the emulator run, the scene, what the report calls it)
CASES = {
    "spbs": ("spbs", "wall", "wall"),
    "null": ("null", NULL_SCENE, "null scene"),
}
#: the row the goals are for: the framework's own cost
GOAL_CASE = "null"
#: the emulator's simulated operator in every row
OPERATOR = "wall-push"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=2.0,
        metavar="S",
        help="seconds per run, framework and baseline alike (default %(default)g)",
    )
    parser.add_argument(
        "--repeat",
        type=positive_int,
        default=3,
        metavar="N",
        help="framework/baseline pairs per row, run alternately (default %(default)s)",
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
    parser.add_argument(
        "--device",
        type=comma_choices(*CASES),
        default="spbs,null",
        help="spbs (with the wall), null (identity kinematics, no force) or spbs,null (default)",
    )
    add_cpus_argument(parser)
    add_packet_size_arguments(
        parser, rx_help="sample size the box sends", tx_help="command size the host sends"
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def closed_loop(
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    device: str = "spbs",
    placement: Placement | None = None,
) -> host.RunResult:
    """One run of ``device`` (a key of ``CASES``) against a fresh emulator subprocess, the
    emulator on the box's CPU; the caller places this process."""
    model, scene, _ = CASES[device]
    args = ["--device", model, "--operator", OPERATOR, "--quiet"]
    if driver == "busy-poll" and transport == "udp":
        # both ends spin, like the raw busy-poll ping-pong (the emulator spins on UDP only:
        # a spinning thread would starve its event loop, which serves TCP)
        args.append("--busy-poll")
    with EmulatorProcess(args) as emu:
        if placement is not None:
            pin(emu.proc.pid, placement.box)
        return run_loop(emu, transport, driver, rx, tx, duration_s, device=model, scene=scene)


def run_loop(
    emu: EmulatorProcess,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    *,
    device: str = "spbs",
    scene: object = "wall",
) -> host.RunResult:
    """One closed-loop run of ``device`` over ``scene``, through the public API."""

    async def go() -> host.RunResult:
        async with host.connect(
            emu.das,
            mgmt_port=emu.mgmt_port,
            device=device,
            transport=transport,
            driver=driver,
            rx_bytes=rx,
            tx_bytes=tx,
            connect_timeout_s=2.0,
        ) as dev:
            return await dev.run(scene, duration_s=duration_s, stability="warn")

    return run_async(go())


def run_wall(
    emu: EmulatorProcess, transport: str, driver: str, rx: int, tx: int, duration_s: float
) -> host.RunResult:
    """One closed-loop run of SPBS against the wall, through the public API."""
    return run_loop(emu, transport, driver, rx, tx, duration_s)


def measure_row(
    device: str,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    repeat: int,
    placement: Placement | None,
    step=None,
) -> dict:
    """``repeat`` framework (A) and baseline (B) runs, A B A B ...; ``step(what)`` is told
    what runs next."""
    busy = driver == "busy-poll"
    runs, raws = [], []
    for k in range(repeat):
        if step is not None:
            step(f"{device} {transport} {driver}: loop {k + 1}/{repeat}")
        result = closed_loop(transport, driver, rx, tx, duration_s, device, placement)
        if not result.ok:
            raise HapticError(
                f"{device} {transport} {driver}: the loop ended {result.outcome.value}: "
                f"{result.error}"
            )
        runs.append(result)
        if step is not None:
            step(f"{device} {transport} {driver}: raw ping-pong {k + 1}/{repeat}")
        raws.append(ping_measure(transport, rx, tx, duration_s, busy, placement).rate_hz)
    rates = [r.rate_hz for r in runs]
    ratios = paired_ratios(list(zip(rates, raws, strict=True)))
    goal = GOALS[driver] if device == GOAL_CASE else None
    return {
        "device": device,
        "scene": CASES[device][2],
        "transport": transport,
        "driver": driver,
        "rx": rx,
        "tx": tx,
        "repeat": repeat,
        "duration_s": duration_s,
        "cpus": None if placement is None else placement.as_dict(),
        "loop_rate_hz": statistics.median(rates),
        "loop_rates_hz": rates,
        "loop_rtt_p50_us": statistics.median([r.rtt_us["p50"] for r in runs]),
        "loop_rtt_p99_us": statistics.median([r.rtt_us["p99"] for r in runs]),
        "raw_rate_hz": statistics.median(raws),
        "raw_rates_hz": raws,
        **ratios,
        "goal": goal,
        "goal_met": None if goal is None else ratios["ratio"] >= goal,
        "lost": sum(r.lost for r in runs),
        "max_force_n": max(r.max_force_n for r in runs),
    }


def measure(
    transports,
    drivers,
    rx: int,
    tx: int,
    duration_s: float,
    *,
    devices=("spbs", "null"),
    repeat: int = 3,
    placement: Placement | None = None,
    step=None,
) -> list[dict]:
    """Every (device, transport, driver) row, this process on the host's CPU throughout."""
    rows = []
    with host_placed(placement):
        for device in devices:
            for transport in transports:
                for driver in drivers:
                    rows.append(
                        measure_row(
                            device, transport, driver, rx, tx, duration_s, repeat, placement, step
                        )
                    )
    return rows


def _items(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def run(args: argparse.Namespace) -> int:
    transports, drivers, devices = _items(args.transport), _items(args.driver), _items(args.device)
    total = len(transports) * len(drivers) * len(devices) * args.repeat * 2
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    # on stderr, refreshed twice a second: it shares the host's CPU with what it measures
    console = Console(stderr=True)
    with Progress(*columns, console=console, transient=True, refresh_per_second=2) as progress:
        task = progress.add_task("loop", total=total)
        started = [False]

        def step(what: str) -> None:
            if started[0]:
                progress.advance(task)
            started[0] = True
            progress.update(task, description=what)

        rows = measure(
            transports,
            drivers,
            args.rx_bytes,
            args.tx_bytes,
            args.duration,
            devices=devices,
            repeat=args.repeat,
            placement=args.cpus,
            step=step,
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print_report(rows, args)
    return 0


def print_report(rows: list[dict], args: argparse.Namespace) -> None:
    where = "not pinned" if args.cpus is None else str(args.cpus)
    t = Table(
        title=f"closed loop ({args.rx_bytes}/{args.tx_bytes} B) beside a raw ping-pong, same "
        f"run: median of {args.repeat} alternating pairs of {args.duration:g} s, {where}"
    )
    for col in ("device, scene", "transport", "driver", "loop Hz", "rtt p50 us", "rtt p99 us",
                "raw Hz", "ratio", "min..max", "goal"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        goal = r["goal"]
        ratio = f"{r['ratio']:.2f}"
        if goal is not None:
            ratio = f"[{'green' if r['goal_met'] else 'red'}]{ratio}[/]"
        t.add_row(
            f"{r['device']}, {r['scene']}",
            r["transport"],
            r["driver"],
            f"{r['loop_rate_hz']:.0f}",
            f"{r['loop_rtt_p50_us']:.0f}",
            f"{r['loop_rtt_p99_us']:.0f}",
            f"{r['raw_rate_hz']:.0f}",
            ratio,
            f"{r['ratio_min']:.2f}..{r['ratio_max']:.2f}",
            "-" if goal is None else f">= {goal}",
        )
    console = report_console()
    console.print(t)
    console.print(
        "ratio: the median over the pairs of loop Hz / raw Hz, each pair a framework run and "
        "then its raw ping-pong (blocking for asyncio, both ends spinning for busy-poll); "
        "min..max: the spread of the pairs' ratios. The goals are for the null row (the "
        "framework's own cost): asyncio >= 0.8, busy-poll >= 0.5."
    )
