"""The whole closed loop: this process runs the host against an emulator subprocess, beside a
raw ping-pong of the same packet sizes between two plain Python processes, measured in the
same run, row by row.

Two drivers: the asyncio host beside a blocking-socket ping-pong (goal: at least 0.8 of its
rate), and the busy-poll host (against the emulator's ``--busy-poll`` UDP path; its TCP stays
on the event loop) beside a ping-pong whose two ends both spin (goal: at least 0.5).

Two devices: SPBS with the wall scene (the emulator's multibody plant, the operator's hand
pushing into the wall), and the null device (identity kinematics, ``devices/null.py``) with
the null scene (no effect: free space) against the emulator's simple plant without a hand,
whose row is the framework's own cost apart from the kinematics, the rendering and the
emulated physics: the goals are for it.

Like with like (docs/design.md, "Performance"): the host side (this process, and the
ping-pong's client) runs on one CPU and the box side (the emulator, and the ping-pong's echo
server) on another, ``--cpus HOST,BOX`` (default 0,1); each row runs the framework (A) and
its baseline (B) alternately, A B A B ..., ``--repeat`` times, each run ``--duration``
seconds, and reports the median of the pairs' ratios with their spread (min..max over the
pairs).

``--page browser|client``: instead, the cost of the live view (``host.web``): each row runs the
loop once with the view served, and a page connects to it and leaves it in turn; the loop's
rate is counted in windows of ``--duration`` seconds with the page connected (A) and without
it (B), ``--repeat`` pairs in ABBA order, and the report gives the median ratio A/B with its
spread. The page is headless Chromium (``browser``, through Playwright, as in the browser
tests) or a websocket client reading every snapshot (``client``), in a process of its own
on the box's CPU, every thread of it (software GL pins its worker threads to CPUs of its own
choosing: they are moved back once the page has loaded): the host's CPU runs the host alone,
loop and view server, as it would beside a browser on a desktop. The page runs at the lowest
CPU priority, ``--page-priority nice`` (nice 19; ``idle``: SCHED_IDLE; ``normal``: as the loop
and the box), set in the page's process before the browser starts so that all its processes
inherit it: the loop and the box are the real-time part, a viewer is not. The report also
gives the CPU the page's processes took while connected (and while on about:blank).

A stated goal is a check, not a decoration: when a row misses its goal (``goal_met`` false,
in the loop's rows and the page's alike) the table says ``missed`` in its goal column and the
command, after printing the table or the JSON (still one valid document on stdout), exits
with status 1 and one line on stderr naming each row that missed and by how much. The goals
are kept as goals rather than turned into informative rows: they are the project's stated
targets for the framework's own cost (docs/benchmarks.md), a figure that falls short of them
is a finding to act on, and a bench that printed it in red and exited 0 let a script or a
reader take the miss for a pass.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Callable, Iterable

from rich.console import Console
from rich.table import Table

import host
from bench.cases import CASES, box, connect, rows
from bench.options import (
    add_cpus_argument,
    add_driver_argument,
    add_duration_argument,
    add_json_argument,
    add_packet_sizes,
    add_repeat_argument,
    add_transport_argument,
    comma_choices,
    items,
)
from bench.page import measure_pages, print_page_report
from bench.pingpong import EchoServer, ping
from bench.pingpong import measure as ping_measure
from bench.placement import PRIORITIES, Placement, host_placed
from bench.timing import paired_ratios, progress_bar, report_console
from host.testing import EmulatorProcess
from protocol.errors import ConfigurationError, HapticError
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS
from runtime.aio import run as run_async
from runtime.exits import EXIT_FAILED, EXIT_OK

GOALS = {"asyncio": 0.8, "busy-poll": 0.5}
#: the row the goals are for: the framework's own cost
GOAL_CASE = "null"


def row_name(row: dict) -> str:
    """``device transport driver`` of a row, as the progress bar names it."""
    return f"{row['device']} {row['transport']} {row['driver']}"


def missed_goals(rows: Iterable[dict]) -> list[str]:
    """One phrase per row that missed its stated goal: which row, its ratio, the goal and
    how far short; empty when every goal was met (rows without a goal are not judged)."""
    missed = []
    for r in rows:
        goal = r.get("goal")
        if goal is None or r.get("goal_met") is not False:
            continue
        missed.append(
            f"{row_name(r)} ratio {r['ratio']:.2f} against >= {goal:g} "
            f"({goal - r['ratio']:.2f} short)"
        )
    return missed


def goal_status(rows: list[dict]) -> int:
    """The exit status of a run whose rows are ``rows``: 1, with one ``error:`` line on
    stderr naming the rows and the shortfalls, when a stated goal was missed, else 0."""
    missed = missed_goals(rows)
    if not missed:
        return EXIT_OK
    which = "a goal" if len(missed) == 1 else f"{len(missed)} goals"
    print(f"error: {which} missed: " + "; ".join(missed), file=sys.stderr)
    return EXIT_FAILED


def goal_cell(row: dict) -> str:
    """The goal column: ``-`` without a goal, else the goal and whether it was met, in words
    (the colour of the ratio is lost without a terminal)."""
    goal = row["goal"]
    if goal is None:
        return "-"
    return f">= {goal:g} {'met' if row['goal_met'] else 'missed'}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_duration_argument(parser, 2.0, "seconds per run, framework and baseline alike")
    add_repeat_argument(parser, 3, "framework/baseline pairs per row, run alternately")
    add_transport_argument(parser, several=True)
    add_driver_argument(
        parser,
        several=True,
        default=",".join(GOALS),
        help="asyncio, busy-poll or asyncio,busy-poll (default)",
    )
    parser.add_argument(
        "--device",
        type=comma_choices(*CASES),
        default="spbs,null",
        help="spbs (with the wall), null (identity kinematics, no force) or spbs,null (default)",
    )
    parser.add_argument(
        "--split",
        action="store_true",
        help="also, in every pair of each asyncio row, three more baselines that tell where "
        "the gap to the raw ping-pong is: the ping-pong with both ends on the event loop "
        "(uvloop), the host alone (against the raw echo server, as a box without a "
        "management channel) and the box alone (the emulator against the raw blocking "
        "client); with the packet sizes without sequence numbers only (8/16, the default)",
    )
    add_cpus_argument(parser)
    add_packet_sizes(parser)
    parser.add_argument(
        "--page",
        choices=("none", "browser", "client"),
        default="none",
        help="measure the live view instead: each row with a page open and connected against "
        "the same loop without it, alternately (browser: headless Chromium; client: a "
        "websocket reader); default none",
    )
    parser.add_argument(
        "--page-priority",
        choices=tuple(PRIORITIES),
        default="nice",
        help="the CPU priority of the page's processes (--page): nice (nice 19, default), idle "
        "(SCHED_IDLE) or normal (as the loop and the box); a viewer is not the real-time part",
    )
    add_json_argument(parser)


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
    case = CASES[device]
    with box(device, transport, driver, placement) as emu:
        return run_loop(
            emu, transport, driver, rx, tx, duration_s, device=case.model, scene=case.scene
        )


def run_loop(
    emu: EmulatorProcess | None,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    *,
    device: str = "spbs",
    scene: object = "wall",
    das: str | None = None,
) -> host.RunResult:
    """One closed-loop run of ``device`` over ``scene``, through the public API: against the
    emulator ``emu``, or (``emu`` None) against the box without a management channel at
    ``das`` (``raw=True``)."""

    async def go() -> host.RunResult:
        async with connect(emu, transport, driver, rx, tx, device=device, das=das) as dev:
            return await dev.run(scene, duration_s=duration_s, stability="warn")

    return run_async(go())


def run_wall(
    emu: EmulatorProcess, transport: str, driver: str, rx: int, tx: int, duration_s: float
) -> host.RunResult:
    """One closed-loop run of SPBS against the wall, through the public API."""
    return run_loop(emu, transport, driver, rx, tx, duration_s)


def host_alone(
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    device: str,
    placement: Placement | None,
) -> float:
    """The host's loop rate against the raw echo server (a box that answers at once, as a box
    without a management channel, ``raw=True``), the server on the box's CPU: the host's
    share of the cycle without the emulator's."""
    case = CASES[device]
    box_cpu = None if placement is None else placement.box
    with EchoServer(transport, False, tx, rx, box_cpu) as server:
        result = run_loop(
            None, transport, driver, rx, tx, duration_s, device=case.model, scene=case.scene,
            das=f"127.0.0.1:{server.port}",
        )  # fmt: skip
    if not result.ok:
        raise HapticError(f"the host against the raw echo server: {result.error}")
    return result.rate_hz


def box_alone(
    transport: str, rx: int, tx: int, duration_s: float, device: str, placement: Placement | None
) -> float:
    """The raw blocking client's round trips a second against the emulator (as the row runs
    it, on the box's CPU; the asyncio row's box, which does not spin): the box's share of the
    cycle without the host's."""
    with box(device, transport, "asyncio", placement) as emu:
        return ping(transport, emu.data_port, rx, tx, duration_s).rate_hz


#: the ``--split`` baselines: JSON key -> what the report calls it
SPLITS = {
    "event_loop": "both ends on the event loop",
    "host_alone": "host alone (raw echo)",
    "box_alone": "box alone (raw client)",
}


def check_split(rx: int, tx: int) -> None:
    """``--split`` needs packets without sequence numbers: the raw echo answers with zeros,
    and the raw client echoes none."""
    if SAMPLE_LAYOUTS[rx].has("seq") or CONTROL_LAYOUTS[tx].has("echo_seq"):
        raise ConfigurationError(
            f"--split needs packet sizes without sequence numbers (8/16), not {rx}/{tx}: the "
            "raw echo server and the raw client carry none"
        )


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
    split: bool = False,
) -> dict:
    """``repeat`` framework (A) and baseline (B) runs, A B A B ...; ``step(what)`` is told
    what runs next. ``split`` (asyncio rows): each pair also runs the ``SPLITS`` baselines."""
    busy = driver == "busy-poll"
    split = split and not busy
    runs, raws = [], []
    splits: dict[str, list[float]] = {key: [] for key in SPLITS} if split else {}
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
        if split:
            if step is not None:
                step(f"{device} {transport} {driver}: split baselines {k + 1}/{repeat}")
            splits["event_loop"].append(
                ping_measure(transport, rx, tx, duration_s, False, placement, True).rate_hz
            )
            splits["host_alone"].append(
                host_alone(transport, driver, rx, tx, duration_s, device, placement)
            )
            splits["box_alone"].append(box_alone(transport, rx, tx, duration_s, device, placement))
    rates = [r.rate_hz for r in runs]
    ratios = paired_ratios(list(zip(rates, raws, strict=True)))
    split_figures = {}
    for key, values in splits.items():
        per_raw = paired_ratios(list(zip(values, raws, strict=True)))
        split_figures[key] = {
            "rate_hz": statistics.median(values),
            "rates_hz": values,
            "per_raw": per_raw["ratio"],
            "per_raw_min": per_raw["ratio_min"],
            "per_raw_max": per_raw["ratio_max"],
        }
    goal = GOALS[driver] if device == GOAL_CASE else None
    return {
        "device": device,
        "scene": CASES[device].label,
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
        "split": split_figures or None,
    }


def measure(
    transports: Iterable[str],
    drivers: Iterable[str],
    rx: int,
    tx: int,
    duration_s: float,
    *,
    devices: Iterable[str] = ("spbs", "null"),
    repeat: int = 3,
    placement: Placement | None = None,
    step: Callable[[str], None] | None = None,
    split: bool = False,
) -> list[dict]:
    """Every (device, transport, driver) row, this process on the host's CPU throughout."""
    if split:
        check_split(rx, tx)
    measured = []
    with host_placed(placement):
        for device, transport, driver in rows(devices, transports, drivers):
            row = measure_row(
                device, transport, driver, rx, tx, duration_s, repeat, placement, step, split
            )
            measured.append(row)
    return measured


def run(args: argparse.Namespace) -> int:
    transports, drivers, devices = items(args.transport), items(args.driver), items(args.device)
    page, split = args.page, args.split
    if split:
        if page != "none":
            raise ConfigurationError(
                "--split measures the loop, not the live view: not with --page"
            )
        check_split(args.rx_bytes, args.tx_bytes)  # before anything is started
    per_row = args.repeat * (2 + (3 if split else 0))
    total = len(transports) * len(drivers) * len(devices) * (1 if page != "none" else per_row)
    # on stderr, refreshed twice a second: it shares the host's CPU with what it measures
    console = Console(stderr=True)
    with progress_bar(console, transient=True, refresh_per_second=2) as progress:
        task = progress.add_task("loop", total=total)
        started = [False]

        def step(what: str) -> None:
            if started[0]:
                progress.advance(task)
            started[0] = True
            progress.update(task, description=what)

        if page != "none":
            measured = measure_pages(
                transports, drivers, args.rx_bytes, args.tx_bytes, args.duration,
                devices=devices, pairs=args.repeat, placement=args.cpus, page=page, step=step,
                page_priority=args.page_priority,
            )  # fmt: skip
        else:
            measured = measure(
                transports, drivers, args.rx_bytes, args.tx_bytes, args.duration,
                devices=devices, repeat=args.repeat, placement=args.cpus, step=step, split=split,
            )  # fmt: skip
    if args.json:
        print(json.dumps(measured, indent=2))
    else:
        (print_report if page == "none" else print_page_report)(measured, args)
    return goal_status(measured)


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
            goal_cell(r),
        )
    console = report_console()
    console.print(t)
    console.print(
        "ratio: the median over the pairs of loop Hz / raw Hz, each pair a framework run and "
        "then its raw ping-pong (blocking for asyncio, both ends spinning for busy-poll); "
        "min..max: the spread of the pairs' ratios. The goals are for the null row (the "
        "framework's own cost): asyncio >= 0.8, busy-poll >= 0.5; a missed goal exits with "
        "status 1."
    )
    split_rows = [r for r in rows if r.get("split")]
    if not split_rows:
        return
    t = Table(title="--split: where the gap is, each baseline / the blocking raw ping-pong")
    for col in ("device, scene", "transport", "loop / raw", *SPLITS.values()):
        t.add_column(col, justify="right")
    for r in split_rows:
        cells = [
            f"{r['split'][key]['per_raw']:.2f} ({r['split'][key]['per_raw_min']:.2f}.."
            f"{r['split'][key]['per_raw_max']:.2f})"
            for key in SPLITS
        ]
        t.add_row(f"{r['device']}, {r['scene']}", r["transport"], f"{r['ratio']:.2f}", *cells)
    console.print(t)
    console.print(
        "Each cell: the median over the pairs of that baseline's rate / the blocking raw "
        "ping-pong's rate in the same pair (min..max). Both ends on the event loop: the floor "
        "of any loop run by event loops on both sides; host alone: the framework's host "
        "against a box that answers at once; box alone: the emulator against a client that "
        "sends at once."
    )
