"""Codec cost: nanoseconds per pack and unpack of the base and extended real-time layouts,
each beside a bare ``struct.Struct`` call of the same format measured in the same run.

Goal: the layout's flat path within 1.5x of the bare call. The typed path
(``encode``/``decode`` to dataclasses) is shown too; it is for tools, not the hot loop.
"""

from __future__ import annotations

import argparse
import json
import struct

from rich.console import Console
from rich.table import Table

from bench.options import add_json_argument, add_repeat_argument, positive_int
from bench.timing import per_call_ns
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, PacketLayout

GOAL_RATIO = 1.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--number", type=positive_int, default=50_000, help="calls per timing run (>= 1)"
    )
    add_repeat_argument(parser, 7, "timing runs, the best is kept (>= 1)", metavar=None)
    add_json_argument(parser)


def _cases(layout: PacketLayout):
    bare = struct.Struct(layout.struct.format)  # an independent struct of the same format
    raw = bytes(layout.size)
    values = layout.unpack(raw)
    obj = layout.decode(raw)
    name = f"{layout.kind} {layout.size} B"
    return [
        (f"{name} unpack", lambda: layout.unpack(raw), lambda: bare.unpack(raw)),
        (f"{name} pack", lambda: layout.pack(*values), lambda: bare.pack(*values)),
        (f"{name} decode (typed)", lambda: layout.decode(raw), lambda: bare.unpack(raw)),
        (f"{name} encode (typed)", lambda: layout.encode(obj), lambda: bare.pack(*values)),
    ]


def measure(number: int, repeat: int) -> list[dict]:
    rows = []
    for layout in (SAMPLE_LAYOUTS[8], CONTROL_LAYOUTS[16], SAMPLE_LAYOUTS[24], CONTROL_LAYOUTS[24]):
        for name, ours, bare in _cases(layout):
            # interleave the two so that drift of the machine hits both alike
            t_ours, t_bare = [], []
            for _ in range(3):
                t_bare.append(per_call_ns(bare, number=number, repeat=repeat))
                t_ours.append(per_call_ns(ours, number=number, repeat=repeat))
            o, b = min(t_ours), min(t_bare)
            rows.append({"case": name, "ns": o, "bare_ns": b, "ratio": o / b})
    return rows


def run(args: argparse.Namespace) -> int:
    rows = measure(args.number, args.repeat)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    table = Table(title="protocol codec: ns per call (best of runs), beside bare struct.Struct")
    for col in ("case", "layout ns", "bare struct ns", "ratio"):
        table.add_column(col, justify="left" if col == "case" else "right")
    for r in rows:
        typed = "typed" in r["case"]
        ok = typed or r["ratio"] <= GOAL_RATIO
        ratio = f"{r['ratio']:.2f}x"
        table.add_row(
            r["case"],
            f"{r['ns']:.0f}",
            f"{r['bare_ns']:.0f}",
            ratio if typed else f"[{'green' if ok else 'red'}]{ratio}[/]",
        )
    console = Console()
    console.print(table)
    console.print(f"goal: flat pack/unpack within {GOAL_RATIO}x of the bare call")
    return 0
