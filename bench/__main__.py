"""``python -m bench NAME``: run one benchmark. Each benchmark module exposes
``add_arguments(parser)`` and ``run(args) -> int``; they print ratios measured side by side in
one run, never absolute speed thresholds (the sweep's and the soak's checks compare figures of
the same run).

Bad arguments are refused before anything is measured, with one line on stderr and exit
status 2; exit status 1 means the box or the link failed during a benchmark, a check of the
sweep or the soak failed, or the closed loop missed a goal it states (one line says which).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from runtime.exits import exit_status
from runtime.options import OneLineParser

#: subcommand -> (module, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "codec": ("bench.codec", "ns per pack/unpack of the wire layouts beside a bare struct call"),
    "kinematics": ("bench.kinematics", "us per FK, Jacobian and torque map for every device"),
    "cycle": ("bench.cycle", "us per cycle of the host's pure core, no sockets (informative)"),
    "emulator": ("bench.emulator", "us per handled command beside a bare socket echo"),
    "loop": ("bench.loop", "the whole closed loop beside a raw ping-pong"),
    "sweep": ("bench.sweep", "SPBS paper's sizes: period = the 2010 box's hold + own cycle"),
    "jitter": ("bench.jitter", "fixed-rate servo period error with and without the dashboard"),
    "soak": ("bench.soak", "the full-rate loop for minutes: memory slope and counters"),
    "loss": ("bench.loss", "loop rate at each kernel packet-loss level, in network namespaces"),
    "hiphad-gravity": ("bench.hiphad_gravity", "HIPHAD paper Figs 8-13: PID torques vs eq. (15)"),
    "teleop": (
        "bench.teleop",
        "planar-environment paper Figs 8-9: two- and four-channel teleoperation tracking",
    ),
    "planar3-control": (
        "bench.planar3_control",
        "planar-robot report's velocity PID and goto errors beside the report's",
    ),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = OneLineParser(prog="python -m bench", description=__doc__)
    sub = parser.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    modules = {}
    for name, (module_name, help_text) in BENCHMARKS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # not built yet
        modules[name] = module
        p = sub.add_parser(name, help=help_text, description=module.__doc__)
        module.add_arguments(p)
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    return exit_status(lambda: modules[args.benchmark].run(args))


if __name__ == "__main__":
    sys.exit(main())
