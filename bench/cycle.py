"""The host's own cost per cycle, without sockets: microseconds per cycle of the pure core
(``host.link.LockStepCore.on_sample``: bytes -> ``Sample`` -> ``Controller.cycle`` ->
``Command`` -> bytes, docs/design.md "One cycle, three stages") for the null device with the
null scene and for SPBS with the wall, at the base sizes, the collector off as in a run
(``runtime.realtime.quiet_gc``), beside a bare ``struct`` unpack + pack of the same packets
measured in the same run as the unit. The figure is informative: no goal.

``--cycles N`` runs exactly N cycles of one row once, without timing, for an instruction
counter: ``valgrind --tool=callgrind python -m bench cycle --device null --cycles N`` for two
N, and the difference of the totals over the difference of N is the instructions per cycle,
whatever else the machine is doing (docs/benchmarks.md, "The host's cycle").
"""

from __future__ import annotations

import argparse
import gc
import json
import struct
import time
from collections.abc import Callable

from rich.table import Table

from bench.options import add_json_argument, positive_int
from bench.timing import report_console
from devices import load_device
from host.controller import Controller
from host.link import LockStepCore
from host.rendering.scene import as_scene
from protocol.errors import ConfigurationError
from protocol.layouts import EncoderSample, control_layout, sample_layout

#: device -> the scene of its row
ROWS = {"null": "null", "spbs": "wall"}
#: distinct packets cycled through (counts moving by a few counts, as a hand would)
PACKETS = 64


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--device",
        choices=tuple(ROWS),
        action="append",
        help="only this row (repeatable; default both: null and spbs)",
    )
    parser.add_argument(
        "--number", type=positive_int, default=20000, help="cycles per timing (default 20000)"
    )
    parser.add_argument(
        "--repeat", type=positive_int, default=5, help="timings per row, best kept (default 5)"
    )
    parser.add_argument(
        "--cycles",
        type=positive_int,
        default=None,
        metavar="N",
        help="run N cycles of the (one) row once, untimed, for an instruction counter",
    )
    add_json_argument(parser)


def make_core(device: str) -> tuple[LockStepCore, list[bytes]]:
    """A lock-step core at the base sizes over ``device``'s row, started, and its packets."""
    model = load_device(device)
    scene = as_scene([] if ROWS[device] == "null" else ROWS[device], model.scene_dim)
    rx, tx = sample_layout(8), control_layout(16)
    core = LockStepCore(Controller(model, scene), rx, tx)
    c0, c1, c2, c3 = (*model.joints_to_counts(model.home()), 0, 0, 0, 0)[:4]
    packets = [
        rx.encode(EncoderSample((c0 + k % 7, c1 + k % 7, c2 + k % 7, c3 + k % 7)))
        for k in range(PACKETS)
    ]
    core.start(0.0)
    return core, packets


def run_cycles(core: LockStepCore, packets: list[bytes], n: int, t0: float = 0.0) -> float:
    """``n`` cycles at 10 kHz of sample time from ``t0``; returns the time reached."""
    on_sample = core.on_sample
    t = t0
    for k in range(n):
        t += 1e-4
        on_sample(packets[k % PACKETS], t)
    return t


def _best_us(fn: Callable[[], object], number: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best / number * 1e6


def measure(devices: list[str], number: int, repeat: int) -> list[dict]:
    """One row per device: us per cycle of the core, and of the bare struct round."""
    unpack, pack = struct.Struct(">4h").unpack, struct.Struct(">4f").pack
    rows = []
    for device in devices:
        core, packets = make_core(device)
        clock = [run_cycles(core, packets, 100)]  # warm up

        def cycles(core=core, packets=packets, clock=clock) -> None:
            clock[0] = run_cycles(core, packets, number, clock[0])

        def bare(packets=packets) -> None:
            for k in range(number):
                pack(*unpack(packets[k % PACKETS]))

        gc.collect()
        gc.disable()
        try:
            core_us = _best_us(cycles, number, repeat)
            bare_us = _best_us(bare, number, repeat)
        finally:
            gc.enable()
        rows.append(
            {
                "device": device,
                "scene": ROWS[device],
                "cycle_us": core_us,
                "bare_struct_us": bare_us,
                "per_bare": core_us / bare_us,
            }
        )
    return rows


def run(args: argparse.Namespace) -> int:
    devices = args.device or list(ROWS)
    if args.cycles is not None:
        if len(devices) != 1:
            raise ConfigurationError("--cycles counts one row: give one --device")
        core, packets = make_core(devices[0])
        gc.collect()
        gc.freeze()
        gc.disable()
        run_cycles(core, packets, args.cycles)
        return 0
    rows = measure(devices, args.number, args.repeat)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    table = Table(title="the host's pure core per cycle (no sockets), best of the timings")
    for column in ("device", "scene", "us / cycle", "bare struct us", "cycle / bare"):
        table.add_column(column)
    for r in rows:
        table.add_row(
            r["device"],
            r["scene"],
            f"{r['cycle_us']:.2f}",
            f"{r['bare_struct_us']:.3f}",
            f"{r['per_bare']:.0f}x",
        )
    report_console().print(table)
    return 0
